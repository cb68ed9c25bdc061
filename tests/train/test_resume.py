"""The tiny config trains (loss falls), validates, and a killed run resumes to the same params."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from lcpr_jax.runs.checkpoints import load_variables
from lcpr_jax.train.metrics_log import read_metrics
from tests.train.tiny_data import resume_config, write_tiny_cache

SCRIPT = Path(__file__).resolve().parent / "tiny_run.py"


def _train(workdir, cache_dir, env, kill_at=None):
    args = [sys.executable, str(SCRIPT), str(workdir), str(cache_dir)]
    args += [str(kill_at)] if kill_at else []
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)


def test_train_loss_falls_and_killed_run_resumes_exactly(tmp_path):
    config = resume_config()
    cache_dir = tmp_path / "cache"
    write_tiny_cache(cache_dir, "00", config, seed=0)
    write_tiny_cache(cache_dir, "01", config, seed=1)
    # The three runs compile the same programs: share them through JAX's disk cache.
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "jax_cache")}
    env.pop("XLA_FLAGS", None)

    full = _train(tmp_path / "full", cache_dir, env)
    assert full.returncode == 0, full.stderr[-3000:]
    records = read_metrics(tmp_path / "full")
    losses = [r["loss"] for r in records if "loss" in r]
    assert len(losses) == 24
    assert np.mean(losses[-6:]) < 0.7 * np.mean(losses[:6]), losses
    vals = [r for r in records if "val_max_f1" in r]
    assert [r["step"] for r in vals] == [8, 16, 24]
    assert all(0.0 <= r["val_max_f1"] <= 1.0 and "val_recall@1" in r for r in vals)
    assert (tmp_path / "full" / "config.json").is_file()
    assert sorted(os.listdir(tmp_path / "full" / "checkpoints")) == ["20", "24"]
    assert len(os.listdir(tmp_path / "full" / "best")) == 1

    killed = _train(tmp_path / "resumed", cache_dir, env, kill_at=10)
    assert killed.returncode == -9, killed.stderr[-3000:]
    assert sorted(os.listdir(tmp_path / "resumed" / "checkpoints")) == ["4", "8"]
    resumed = _train(tmp_path / "resumed", cache_dir, env)
    assert resumed.returncode == 0, resumed.stderr[-3000:]

    _, want = load_variables(tmp_path / "full", "latest")
    _, got = load_variables(tmp_path / "resumed", "latest")
    for a, b in zip(jax_leaves(want), jax_leaves(got), strict=True):
        np.testing.assert_array_equal(a, b)
    steps = [r["step"] for r in read_metrics(tmp_path / "resumed") if "loss" in r]
    assert steps == list(range(1, 25))  # steps 9-10 of the killed run were dropped, redone

    # A non-finite loss at step 7 stops the run with one sentence; the checkpoint of
    # step 4 stays the newest and finite.
    nan = _train(tmp_path / "nan", cache_dir, env, kill_at="nan:7")
    assert nan.returncode != 0
    assert "TrainingError: step 7: loss" in nan.stderr, nan.stderr[-3000:]
    assert "is not finite" in nan.stderr
    assert sorted(os.listdir(tmp_path / "nan" / "checkpoints")) == ["4"]
    _, variables = load_variables(tmp_path / "nan", "latest")
    assert all(np.isfinite(x).all() for x in jax_leaves(variables))


def jax_leaves(tree):
    import jax

    return [np.asarray(x) for x in jax.tree.leaves(tree)]
