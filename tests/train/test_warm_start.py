"""`train.init_from`: a run's modules of the same shapes start another run's weights."""

from __future__ import annotations

import functools

import jax
import numpy as np
import pytest

from configs import default
from lcpr_jax.errors import ConfigError
from lcpr_jax.models import build_model
from lcpr_jax.train import loop, warm_start
from lcpr_jax.train.preflight import check_before_data
from lcpr_jax.train.state import init_variables
from tests.test_cli_errors import _save_run
from tests.train.tiny_data import tiny_config, write_tiny_cache

IMAGE_MODULES = ["image_embed", "image_encoder", "image_vlad"]


@functools.cache  # an initialisation compiles the model: once a variant for the module
def _variables(variant: str, seed: int):
    config = default.get_config(variant)
    model = build_model(config.model)
    return init_variables(
        model, jax.random.PRNGKey(seed), config.data.image_size, config.data.num_points
    )


def _equal(a, b) -> bool:
    return all(jax.tree.leaves(jax.tree.map(lambda x, y: bool(np.array_equal(x, y)), a, b)))


def test_matching_modules_are_copied_and_the_rest_kept():
    lcpr, image_only = _variables("tiny", 0), _variables("tiny+image_only", 1)
    out, copied = warm_start.warm_start(lcpr, image_only, "runs/image")
    assert copied == IMAGE_MODULES
    for collection in ("params", "batch_stats"):
        for name, tree in out[collection].items():
            source = image_only if name in IMAGE_MODULES else lcpr
            assert _equal(tree, source[collection][name]), (collection, name)
    assert not _equal(out["params"]["image_embed"], lcpr["params"]["image_embed"])


def test_other_sizes_or_no_shared_module_are_one_sentence():
    lcpr = _variables("tiny", 0)
    # Another width of the image branch: every array of its embedding one wider.
    wider = jax.tree.map(lambda a: np.zeros((*a.shape[:-1], a.shape[-1] + 1)), lcpr)
    paper_size = {"params": {"image_embed": wider["params"]["image_embed"]}}
    with pytest.raises(ConfigError, match="'image_embed' has other shapes than this model's"):
        warm_start.warm_start(lcpr, paper_size, "runs/big")
    with pytest.raises(ConfigError, match="shares no module with this model"):
        warm_start.warm_start(lcpr, {"params": {"dense": {}}}, "runs/toy")


def test_a_missing_folder_is_refused_before_the_data():
    config = tiny_config()
    config.train.init_from = "runs/no_such_run"
    with pytest.raises(ConfigError, match="train.init_from=runs/no_such_run: no such folder"):
        check_before_data(config)


def test_training_starts_from_the_runs_weights_at_its_scales(tmp_path, monkeypatch, capsys):
    """train_and_evaluate hands the optimiser the other run's image modules (its saved
    weights are zeros, where a fresh initialisation is not), and an optimiser with
    `train.lr_scales` for the model's own modules (the frozen image branch's update is
    zero, the others' not); the recipe of an image branch trained first, then frozen."""
    source_config = tiny_config()
    source_config.model = default.get_config("tiny+image_only").model
    _save_run(tmp_path / "image_run", source_config)
    config = tiny_config(max_steps=1)
    config.train.init_from = str(tmp_path / "image_run")
    config.train.lr_scales = "image_*:0"
    caches = [write_tiny_cache(tmp_path / "cache", n, config, seed=i) for i, n in enumerate("ab")]

    class Captured(Exception):
        pass

    seen = {}

    def capture(model, variables, tx):
        seen.update(variables)
        params = variables["params"]
        ones = jax.tree.map(np.ones_like, params)
        updates, _ = tx.update(ones, tx.init(params), params)
        seen["moved"] = [n for n in params if any(np.any(u) for u in jax.tree.leaves(updates[n]))]
        raise Captured

    monkeypatch.setattr(loop, "create_train_state", capture)
    with pytest.raises(Captured):
        loop.train_and_evaluate(
            config, tmp_path / "run", train_caches=caches[:1], val_caches=caches[1:]
        )
    for name in IMAGE_MODULES:
        assert all(not np.any(leaf) for leaf in jax.tree.leaves(seen["params"][name])), name
    assert any(np.any(leaf) for leaf in jax.tree.leaves(seen["params"]["point_embed"]))
    note = capsys.readouterr().err
    assert "copied image_embed, image_encoder, image_vlad; freshly initialised: fusion" in note
    assert seen["moved"] == sorted(set(seen["params"]) - set(IMAGE_MODULES))
    assert "learning rate image_embed x0, image_encoder x0, image_vlad x0" in note
