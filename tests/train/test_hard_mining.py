"""Hard mining in the training loop: refreshes when due, logs its time, resumes exactly."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lcpr_jax.runs.checkpoints import load_variables
from lcpr_jax.train.metrics_log import read_metrics
from tests.train.tiny_data import hard_mining_config, write_tiny_cache

SCRIPT = Path(__file__).resolve().parent / "tiny_run.py"


def _train(workdir, cache_dir, env, kill_at=None):
    args = [sys.executable, str(SCRIPT), str(workdir), str(cache_dir)]
    args += [str(kill_at)] if kill_at else []
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=900)


@pytest.mark.slow  # three tiny trainings in subprocesses: minutes on a loaded CPU
def test_hard_mining_refreshes_logs_and_a_killed_run_resumes_exactly(tmp_path):
    config = hard_mining_config()
    cache_dir = tmp_path / "cache"
    write_tiny_cache(cache_dir, "00", config, seed=0)
    write_tiny_cache(cache_dir, "01", config, seed=1)
    env = {
        **os.environ,
        "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "jax_cache"),
        "TINY_RUN_MINING": "hard",
    }
    env.pop("XLA_FLAGS", None)

    full = _train(tmp_path / "full", cache_dir, env)
    assert full.returncode == 0, full.stderr[-3000:]
    records = read_metrics(tmp_path / "full")
    mined = [r for r in records if "mining_s" in r]
    assert [r["step"] for r in mined] == [6, 12, 18]  # the first 6 steps random, none at the end
    assert all(r["mining_s"] > 0 and r["mined_neg_dist"] >= 0 for r in mined)
    rows = [r for r in records if "loss" in r]
    assert all(0 <= r["active"] <= 1 and r["pos_dist"] >= 0 and r["neg_dist"] >= 0 for r in rows)
    vals = [r for r in records if "val_max_f1" in r]
    for branch in config.model.branches:  # the fused descriptor and each branch validated
        assert all(0 <= r[f"val_max_f1_{branch}"] <= 1 for r in vals)

    # Killed at step 10: its checkpoint of step 8 must carry the pool mined at step 6.
    killed = _train(tmp_path / "resumed", cache_dir, env, kill_at=10)
    assert killed.returncode == -9, killed.stderr[-3000:]
    resumed = _train(tmp_path / "resumed", cache_dir, env)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    _, want = load_variables(tmp_path / "full", "latest")
    _, got = load_variables(tmp_path / "resumed", "latest")
    import jax

    for a, b in zip(jax.tree.leaves(want), jax.tree.leaves(got), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    again = [r["step"] for r in read_metrics(tmp_path / "resumed") if "mining_s" in r]
    assert again == [6, 12, 18]
