"""`train.lr_scales`: some top-level modules train at a multiple of the learning rate."""

from __future__ import annotations

import json

import jax
import numpy as np
import optax
import pytest

from lcpr_jax.errors import CheckpointError, ConfigError
from lcpr_jax.runs.checkpoints import Checkpoints
from lcpr_jax.runs.config_store import write_config
from lcpr_jax.train.module_lr import module_scales, with_module_scales
from lcpr_jax.train.preflight import check_before_data
from lcpr_jax.train.state import make_optimizer
from tests.runs.test_checkpoints import _saved_run
from tests.train.test_warm_start import _equal
from tests.train.tiny_data import tiny_config

# A model's top-level modules as the optimiser sees them (names of LCPR's).
PARAMS = {
    "image_embed": {"kernel": np.ones((3, 4)), "bias": np.zeros(4)},
    "image_vlad": {"centers": np.full((2, 4), 0.5)},
    "point_vlad": {"centers": np.full((2, 4), -0.5)},
    "fusion": {"kernel": np.ones((4, 2))},
}
FROZEN = ("image_embed", "image_vlad")


def test_frozen_modules_stay_and_scaled_ones_take_a_fraction_of_each_step():
    """adamw with weight decay, so a frozen module would move even with zero gradients."""
    config = tiny_config(optimizer="adamw", weight_decay=0.1, learning_rate=0.01)
    base = make_optimizer(config.train, 10)
    scaled = with_module_scales(base, module_scales("image_*:0, point_vlad:0.5", PARAMS))
    rng = np.random.default_rng(0)
    grads = jax.tree.map(lambda p: rng.normal(size=p.shape), PARAMS)
    p, base_state, scaled_state = PARAMS, base.init(PARAMS), scaled.init(PARAMS)
    for _ in range(3):
        want, base_state = base.update(grads, base_state, p)
        got, scaled_state = scaled.update(grads, scaled_state, p)
        for name in PARAMS:
            factor = {"point_vlad": 0.5}.get(name, 0.0 if name in FROZEN else 1.0)
            for g, w in zip(jax.tree.leaves(got[name]), jax.tree.leaves(want[name]), strict=True):
                np.testing.assert_allclose(g, factor * np.asarray(w), rtol=1e-6, err_msg=name)
        p = optax.apply_updates(p, got)
    for name in PARAMS:
        assert _equal(p[name], PARAMS[name]) == (name in FROZEN), name


def test_no_scale_but_one_leaves_the_optimiser_as_it_was():
    base = make_optimizer(tiny_config().train, 10)
    assert with_module_scales(base, module_scales("", PARAMS)) is base
    assert with_module_scales(base, module_scales("point_*:1", PARAMS)) is base


def test_the_last_matching_pattern_wins():
    names = ["image_embed", "image_vlad", "point_vlad"]
    assert module_scales("*_vlad:0.1, image_*:0", names) == {
        "image_embed": 0.0,
        "image_vlad": 0.0,
        "point_vlad": 0.1,
    }


@pytest.mark.parametrize("spec", ["image_*", "image_*:-1", "image_*:nan", ":0.1", "image_*:x"])
def test_a_malformed_value_is_one_sentence_before_the_data(spec):
    config = tiny_config(lr_scales=spec)
    with pytest.raises(ConfigError, match=r"train.lr_scales=.* is not valid, expected"):
        check_before_data(config)


def test_a_pattern_naming_no_module_lists_the_models_modules():
    with pytest.raises(ConfigError, match=r"'imgae_\*' names no module .*fusion, image_embed"):
        module_scales("imgae_*:0", PARAMS.keys())


def test_resuming_with_other_scales_is_refused(tmp_path):
    """Other scales train another recipe (and, from none to some, another optimiser-state
    layout); a run saved before the key existed resumes as trained without scales."""
    saved = tiny_config(lr_scales="image_*:0")
    write_config(tmp_path, saved)
    _saved_run(tmp_path, saved)
    with pytest.raises(CheckpointError, match=r"train.lr_scales='image_\*:0' but this config"):
        Checkpoints(tmp_path, tiny_config()).check_compatible()
    # The same scales typed another way are the same recipe.
    assert Checkpoints(tmp_path, tiny_config(lr_scales=" image_*: 0.0 ")).check_compatible()
    old = tiny_config()
    del old.train["lr_scales"]  # as runs of earlier releases saved their config
    _saved_run(tmp_path / "old", old)
    assert Checkpoints(tmp_path / "old", tiny_config()).check_compatible()["step"] == 3


def test_a_hand_edited_saved_value_names_the_checkpoint(tmp_path):
    """The saved scales are parsed to compare them; a malformed one (a hand edit of the
    meta) is the checkpoint's fault, not the config's, and the sentence says which."""
    config = tiny_config(lr_scales="image_*:0")
    _saved_run(tmp_path, config)
    meta_file = tmp_path / "checkpoints" / "3" / "meta" / "metadata"
    meta = json.loads(meta_file.read_text())
    meta["fingerprint"]["train.lr_scales"] = "image_*:zero"
    meta_file.write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match=r"checkpoint .*checkpoints/3 has a config finger"):
        Checkpoints(tmp_path, config).check_compatible()
