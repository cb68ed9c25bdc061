"""bench/kitti_bev_checks.py on a tiny LiDAR-only run folder as training leaves it: each
command reads what training writes, `checkpoints` and `mistakes` score a checkpoint alike,
and `point-branch` keeps exactly the point branch of a fused run."""

import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lcpr_jax.models import build_model
from lcpr_jax.retrieval import metrics
from lcpr_jax.runs.checkpoints import Checkpoints, load_variables
from lcpr_jax.runs.config_store import write_config
from lcpr_jax.train.state import create_train_state, init_variables, make_optimizer
from tests.data.test_lidar_only import lidar_config, write_lidar_only_sequence

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import kitti_bev_checks  # noqa: E402

# Validation max F1 written for each saved step: step 2 is the one validation prefers.
VALIDATION = {1: 0.4, 2: 0.7}


def _random_like(shapes, rng):
    """Random variables of the given shapes (BatchNorm variances positive): faster than
    running the model's init, which these checks do not need."""

    def fill(path, s):
        if path[-1].key == "var":
            return jnp.asarray(rng.uniform(0.5, 2.0, s.shape), s.dtype)
        return jnp.asarray(rng.normal(0.0, 0.2, s.shape), s.dtype)

    return jax.tree_util.tree_map_with_path(fill, shapes)


def _save_steps(workdir: Path, config, steps) -> None:
    """config.json, metrics.jsonl and a latest checkpoint at each step, each with other
    random weights (so the steps score differently)."""
    write_config(workdir, config)
    model = build_model(config.model)
    ckpts = Checkpoints(workdir, config)
    shapes = jax.eval_shape(
        lambda: init_variables(
            model, jax.random.PRNGKey(0), config.data.image_size, config.data.num_points
        )
    )
    for step in steps:
        variables = _random_like(shapes, np.random.default_rng(step))
        state = create_train_state(model, variables, make_optimizer(config.train, 10))
        ckpts.save(step, state.replace(step=jnp.int32(step)), {"data": {"epoch": 0}}, best=True)
    ckpts.close()
    rows = [{"step": s, "val_max_f1": VALIDATION[s]} for s in steps]
    (workdir / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


@pytest.fixture(scope="module")
def lidar_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitti_bev_checks")
    write_lidar_only_sequence(root / "data", "00", num_frames=36)
    config = lidar_config(root / "data")
    config.train.keep_checkpoints = 5
    _save_steps(root / "run", config, VALIDATION)
    return root / "run"


@pytest.fixture(scope="module")
def checkpoint_report(lidar_run):
    kitti_bev_checks.main(["checkpoints", "--workdir", str(lidar_run), "--sequences", "00"])
    return json.loads((lidar_run / "checkpoints_check.json").read_text())


def test_checkpoints_scores_every_step_and_names_validations_pick(checkpoint_report):
    report = checkpoint_report
    assert [r["step"] for r in report["rows"]] == [1, 2]
    assert [r["val_max_f1"] for r in report["rows"]] == [0.4, 0.7]
    for row in report["rows"]:
        scores = row["00"]
        assert 0.0 <= scores["max_f1"] <= 1.0 and 0.0 <= scores["r_at_1"] <= 1.0
    assert report["agreement"]["00"]["best_by_val"] == 2


def test_mistakes_agrees_with_the_checkpoint_scores(lidar_run, checkpoint_report):
    scored = checkpoint_report["rows"][1]["00"]
    kitti_bev_checks.main(
        ["mistakes", "--workdir", str(lidar_run), "--sequence", "00", "--checkpoint", "2"]
    )
    found = json.loads((lidar_run / "mistakes.json").read_text())
    # Two code paths (embedding + loop protocol) score the same checkpoint.
    assert found["max_f1"] == scored["max_f1"]
    positions = np.loadtxt(
        lidar_run.parent / "data" / "00" / "poses.csv", delimiter=",", skiprows=1, usecols=(1, 2)
    )
    assert found["revisits"] == int(metrics.loop_revisits(positions, 5.0, 3).sum())
    assert found["revisits_matched_first"] == round(scored["r_at_1"] * found["revisits"])
    assert len(found["false_positives_m"]) <= found["accepted"] <= found["queries"]
    assert all(d > 5.0 for d in found["false_positives_m"])


def test_postprocess_scores_raw_whitened_and_the_ensemble(lidar_run, checkpoint_report):
    kitti_bev_checks.main(
        ["postprocess", "--workdir", str(lidar_run), "--checkpoint", "1", "2"]
        + ["--train-sequence", "00", "--sequences", "00", "--dims", "0", "4"]
    )
    rows = json.loads((lidar_run / "postprocess.json").read_text())["rows"]
    assert list(rows) == ["1", "2", "ensemble 1+2", "weight average 1+2"]
    for step, scored in zip(["1", "2"], checkpoint_report["rows"], strict=True):
        # The raw descriptors score as the checkpoint check scores the same step.
        assert rows[step]["00"]["raw"]["max_f1"] == scored["00"]["max_f1"]
    variants = ["raw"] + [f"power {p} dims {d}" for p in (-0.5, -0.25) for d in ("all", 4)]
    assert all(list(r) == ["00"] and list(r["00"]) == variants for r in rows.values())
    assert all(0.0 <= v["max_f1"] <= 1.0 for r in rows.values() for v in r["00"].values())


def test_point_branch_keeps_only_the_point_modules(tmp_path):
    config = lidar_config(tmp_path / "data", variant="default")  # image, points, fusion
    fused = tmp_path / "fused"
    _save_steps(fused, config, [2])
    out = tmp_path / "points_only"
    kitti_bev_checks.main(["point-branch", "--demo", str(fused), "--out", str(out)])
    branch_config, variables = load_variables(out, "best")
    _, fused_variables = load_variables(fused, "best")
    assert tuple(branch_config.model.branches) == ("points",)
    assert sorted(variables["params"]) == sorted(kitti_bev_checks.POINT_MODULES)
    for module in kitti_bev_checks.POINT_MODULES:
        jax.tree.map(
            np.testing.assert_array_equal,
            variables["params"][module],
            fused_variables["params"][module],
        )
    # The network's inputs stay as trained; the rest of the data section is the recipe's.
    assert branch_config.data.num_points == config.data.num_points
    assert branch_config.data.format == "generic"
