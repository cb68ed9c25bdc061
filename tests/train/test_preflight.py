"""Config mistakes that only the first training step would meet fail before any data exists:
one sentence naming the key, in under a second instead of after generating the world."""

from __future__ import annotations

import sys

import pytest

from lcpr_jax.errors import ConfigError
from lcpr_jax.models import build_model
from lcpr_jax.models.input_fit import check_inputs_fit
from lcpr_jax.train.preflight import check_before_data
from tests.train.test_cli import _train_py
from tests.train.tiny_data import REPO, tiny_config

# (section, key, value, words the sentence must hold); each used to run into the data step,
# a traceback from the first forward pass, or training on nonsense.
BAD = [
    ("model", "patch_size", 7, ["model.patch_size=7", "24x64", "[1, 2, 4, 8]"]),
    ("model", "patch_size", 64, ["model.patch_size=64", "feature map"]),
    ("model", "num_centres", (4096, 32), ["model.num_centres=(4096, 32)", "1024 points"]),
    ("model", "num_centres", (32, 64), ["stage 2 samples 64", "model.num_centres[0]"]),
    ("model", "num_neighbours", 80, ["model.num_neighbours=80", "among 64 points"]),
    ("model", "fps_start_index", 5000, ["model.fps_start_index=5000"]),
    ("data", "num_points", 0, ["data.num_points=0"]),
    ("data", "d_pos", -1.0, ["data.d_pos=-1.0"]),
    ("data", "d_neg", 2.0, ["data.d_neg=2.0", "data.d_pos=5.0"]),
    ("data", "num_negatives", 0, ["data.num_negatives=0"]),
    ("data", "time_exclusion_s", -3.0, ["data.time_exclusion_s=-3.0"]),
    ("data", "point_scale", 0.0, ["data.point_scale=0.0"]),
    ("data", "prefetch", -1, ["data.prefetch=-1"]),
    ("data", "augment_point_dropout", 1.5, ["data.augment_point_dropout=1.5", "[0, 1)"]),
    ("data", "augment_crop", 1.0, ["data.augment_crop=1.0", "[0, 1)"]),
    ("data", "augment_color_jitter", 3.0, ["data.augment_color_jitter=3.0", "[0, 1]"]),
    ("data", "augment_yaw_deg", -10.0, ["data.augment_yaw_deg=-10.0", "0 (off) or more"]),
    ("model", "vlad_clusters", 0, ["model.vlad_clusters=0: expected 1 or more"]),
    ("model", "mlp_ratio", 0, ["model.mlp_ratio=0"]),
    ("model", "depth", -1, ["model.depth=-1"]),
    ("model", "dropout", 1.5, ["model.dropout=1.5", "[0, 1)"]),
    ("model", "point_mlp_dims", (16, 0), ["model.point_mlp_dims=(16, 0)"]),
    ("eval", "min_gap", -5, ["eval.min_gap=-5"]),
    ("eval", "branches", ("point",), ["eval.branches=('point',)", "model.branches"]),
    ("train", "learning_rate", 0.0, ["train.learning_rate=0.0"]),
    ("train", "learning_rate", float("nan"), ["train.learning_rate=nan"]),
    ("train", "weight_decay", -1e-4, ["train.weight_decay=-0.0001"]),
    ("train", "margin", -0.5, ["train.margin=-0.5"]),
    ("train", "warmup_steps", -1, ["train.warmup_steps=-1"]),
    ("train", "optimizer", "lamb", ["train.optimizer='lamb'"]),
    ("train", "loss", "hinge", ["train.loss='hinge'"]),
    ("train", "driver", "tpu", ["train.driver='tpu'"]),
    ("train", "mining_every", -2, ["train.mining_every=-2"]),
    ("train", "eval_every", -1, ["train.eval_every=-1"]),
    ("train", "checkpoint_every", -1, ["train.checkpoint_every=-1"]),
    ("train", "keep_checkpoints", 0, ["train.keep_checkpoints=0", "resumes"]),
    ("train", "batch_size", 0, ["train.batch_size=0"]),
]


@pytest.mark.parametrize(
    "section, key, value, words", BAD, ids=[f"{s}.{k}={v}" for s, k, v, _ in BAD]
)
def test_a_bad_value_is_named_before_any_data(section, key, value, words):
    config = tiny_config()
    config[section][key] = value
    with pytest.raises(ConfigError) as caught:
        check_before_data(config)
    message = str(caught.value)
    assert "\n" not in message
    for word in words:
        assert word in message, message


def test_the_recipes_pass():
    for variant in ("tiny", "", "paper", "lidar_only"):
        sys.path.insert(0, str(REPO / "configs"))
        try:
            from default import get_config
        finally:
            sys.path.pop(0)
        assert check_before_data(get_config(variant)) in ("random", "hard")


def test_an_odd_image_size_is_judged_by_the_stem_it_gets():
    """The stride-2 stem makes ceil(H / 2): a 49x50 image gives a 25x25 map, which patches
    of 5 tile (the network runs), and 7 does not."""
    config = tiny_config()
    config.data.image_size = (49, 50)
    config.model.patch_size = 5
    check_before_data(config)
    config.model.patch_size = 7
    with pytest.raises(ConfigError, match=r"does not tile the 25x25 feature map"):
        check_before_data(config)


def test_a_shape_no_rule_knows_is_one_sentence():
    """The traced initialisation catches what the LCPR rules do not cover (here the
    late_fusion baseline's point stages), naming the model, the data's sizes and the op."""
    config = tiny_config()
    config.model.name = "late_fusion"
    config.data.num_points = 2
    model = build_model(config.model)
    with pytest.raises(ConfigError) as caught:
        check_inputs_fit(model, config.model, config.data)
    message = str(caught.value)
    assert message.startswith("model.name='late_fusion' cannot run on data.image_size")
    assert "data.num_points=2" in message and "farthest_point_sample" in message


def test_train_py_fails_before_generating_the_world(tmp_path):
    """The synthetic world for a fresh data root is not generated, and no workdir is left."""
    workdir, root = tmp_path / "run", tmp_path / "world"
    proc = _train_py(
        f"--workdir={workdir}", f"--config.data.root={root}", "--config.model.patch_size=5"
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "model.patch_size=5" in errors[0], proc.stderr[-2000:]
    assert not root.exists() and not workdir.exists()


def test_a_config_the_data_refuses_leaves_no_workdir(tmp_path):
    """eval.min_gap is judged against the validation sequence's length, so only once the data
    is open; the run stops there, before config.json or a checkpoint folder is written."""
    from lcpr_jax.train.loop import train_and_evaluate
    from tests.train.tiny_data import write_tiny_cache

    config = tiny_config()
    train = write_tiny_cache(tmp_path / "cache", "00", config, seed=0)
    val = write_tiny_cache(tmp_path / "cache", "01", config, seed=1)
    config.eval.min_gap = len(val)
    workdir = tmp_path / "run"
    with pytest.raises(ConfigError, match="eval.min_gap"):
        train_and_evaluate(config, workdir, train_caches=[train], val_caches=[val])
    assert not workdir.exists()
