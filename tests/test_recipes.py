"""Each dataset recipe (configs/{kitti,nclt,usvinland,campus}.py) end to end at the tiny size:
prepare, train.py and evaluate.py on tiny stand-ins written in that dataset's layout.
KITTI and USVInland run in `make test`; NCLT and campus are marked slow (test budget)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from lcpr_jax.data import prepare
from tests.conftest import REPO_ROOT
from tests.data.fixtures import loop_positions, write_kitti_sequence, write_nclt_session

KITTI_SEQS = ("00", "02", "03", "04", "05", "06", "07", "08", "09", "10")
NCLT_DATES = ("2012-01-08", "2012-01-15", "2012-02-05", "2012-06-15", "2012-12-01", "2013-02-23")
TINY = ["--image-size", "48", "128", "--num-points", "1024", "--quiet"]
# 30-frame stand-ins revisit each place after 15 frames, so min_gap drops from 50 to 10.
SHORT = ["--config.eval.min_gap=10", "--config.data.prefetch=1"]


def _run(script: str, *args: str, env: dict) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [sys.executable, script, *args],
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, f"{script} {' '.join(args)}\n{proc.stdout}\n{proc.stderr[-3000:]}"
    return proc


def _train(config: str, workdir: Path, root: Path, env: dict) -> None:
    _run(
        "train.py",
        f"--config={config}",
        f"--workdir={workdir}",
        f"--config.data.root={root}",
        "--config.train.max_steps=1",
        *SHORT,
        env=env,
    )


def _results(path: Path) -> dict:
    assert path.is_file(), f"{path} was not written"
    return json.loads(path.read_text())


def _assert_finite_lcpr(results: dict, sequences) -> None:
    assert results["sequences"] == list(sequences)
    for seq in sequences:
        f1 = results["methods"]["LCPR"][seq]["max_f1"]
        assert math.isfinite(f1) and 0.0 <= f1 <= 1.0, (seq, f1)


def _write_nclt_loop(root: Path, date: str, num_frames: int = 30) -> None:
    """An NCLT session whose ground truth drives a 30 m circle twice (revisits)."""
    write_nclt_session(root, date, num_frames=num_frames)
    gt_path = root / date / f"groundtruth_{date}.csv"
    lines = gt_path.read_text().splitlines()
    rows = [lines[0]]
    t0 = 1326652795280148
    lap_s = num_frames * 0.2 / 2
    for line in lines[1:]:
        utime, *_ = line.split(",")
        a = 2 * np.pi * (int(utime) - t0) * 1e-6 / lap_s
        rows.append(f"{utime},{30 * np.cos(a):.6f},{30 * np.sin(a):.6f},0,0,0,0.1")
    gt_path.write_text("\n".join(rows) + "\n")


def _write_generic_loop(root: Path, sequence: str, num_frames: int = 30, seed: int = 0) -> None:
    """The generic folder format (.npy scans, .png images) on a circle driven twice."""
    rng = np.random.default_rng(seed)
    seq = root / sequence
    (seq / "scans").mkdir(parents=True, exist_ok=True)
    (seq / "images").mkdir(parents=True, exist_ok=True)
    rows = ["timestamp,x,y,z,qx,qy,qz,qw,scan,image"]
    for i, (x, y, z) in enumerate(loop_positions(num_frames)):
        scan, image = f"scans/{i:06d}.npy", f"images/{i:06d}.png"
        np.save(seq / scan, rng.uniform(-30, 30, (200, 3)).astype(np.float32))
        cv2.imwrite(str(seq / image), rng.integers(0, 256, (20, 40, 3), np.uint8))
        rows.append(f"{10.0 + i},{x:.4f},{y:.4f},{z:.4f},0,0,0,1,{scan},{image}")
    (seq / "poses.csv").write_text("\n".join(rows) + "\n")


def _prepare(fmt: str, root: Path, sequences) -> None:
    assert prepare.main(["--format", fmt, "--root", str(root), "--sequences", *sequences,
                         "--out", str(root / "cache"), *TINY]) in (0, None)  # fmt: skip


@pytest.fixture(scope="module")
def env(tmp_path_factory) -> dict:
    # One persistent compilation cache: the same tiny network compiles once for all runs.
    out = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(REPO_ROOT))
    out["JAX_COMPILATION_CACHE_DIR"] = str(tmp_path_factory.mktemp("jax_cache"))
    out["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    return out


@pytest.fixture(scope="module")
def kitti_run(tmp_path_factory, env) -> Path:
    """configs/kitti.py:tiny trained one step on a KITTI-layout stand-in, then evaluated."""
    root = tmp_path_factory.mktemp("kitti")
    for i, seq in enumerate(KITTI_SEQS):
        write_kitti_sequence(root, seq, num_frames=30, image_hw=(24, 64), seed=i)
    _prepare("kitti", root, KITTI_SEQS)
    workdir = tmp_path_factory.mktemp("runs") / "kitti"
    _train("configs/kitti.py:tiny", workdir, root, env)
    _run("evaluate.py", f"--workdir={workdir}", "--checkpoint=best", "--no-scan-context", env=env)
    return workdir


def test_kitti_recipe_trains_and_evaluates_the_loop_protocol(kitti_run):
    results = _results(kitti_run / "eval" / "results.json")
    assert results["protocol"] == "loop"
    _assert_finite_lcpr(results, ("00", "02", "05", "06", "08"))
    saved = json.loads((kitti_run / "config.json").read_text())
    assert saved["data"]["format"] == "kitti"
    assert saved["data"]["train_sequences"] == ["03", "04", "07", "09", "10"]


@pytest.mark.slow  # a second train.py + evaluate.py pair (~30 s); the KITTI pair stays fast
def test_nclt_recipe_trains_and_evaluates_the_split_protocol(tmp_path, env):
    root = tmp_path / "nclt"
    for date in NCLT_DATES:
        _write_nclt_loop(root, date)
    _prepare("nclt", root, NCLT_DATES)
    workdir = tmp_path / "run"
    _train("configs/nclt.py:tiny", workdir, root, env)
    _run("evaluate.py", f"--workdir={workdir}", "--checkpoint=best", "--no-scan-context", env=env)
    results = _results(workdir / "eval" / "results.json")
    assert results["protocol"] == "split"
    _assert_finite_lcpr(results, NCLT_DATES[2:])
    assert results["database"]["2012-06-15"] == list(NCLT_DATES[:2])


@pytest.mark.parametrize(
    "recipe, sequences, protocol",
    [
        ("usvinland", ("H05_9_115_700", "N03_2_80_536"), "loop"),
        # Slow only for the test budget: the split protocol is also covered by the NCLT test.
        pytest.param("campus", ("00", "01", "02"), "split", marks=pytest.mark.slow),
    ],
)
def test_generic_recipe_evaluates_the_kitti_run_on_other_data(
    kitti_run, tmp_path, env, recipe, sequences, protocol
):
    root = tmp_path / recipe
    for i, seq in enumerate(sequences):
        _write_generic_loop(root, seq, seed=i)
    _prepare("generic", root, sequences)
    out = tmp_path / f"eval_{recipe}"
    args = [f"--workdir={kitti_run}", "--checkpoint=best", f"--out={out}", "--no-scan-context"]
    _run(
        "evaluate.py", *args, "--config", f"configs/{recipe}.py:tiny",
        f"--config.data.root={root}", "--config.eval.min_gap=10", env=env,
    )  # fmt: skip
    results = _results(out / "results.json")
    assert results["protocol"] == protocol
    columns = sequences if protocol == "loop" else sequences[1:]
    _assert_finite_lcpr(results, columns)
    # The KITTI results beside the run are left as they were.
    kitti = _results(kitti_run / "eval" / "results.json")
    assert kitti["sequences"] == ["00", "02", "05", "06", "08"]


def test_explicit_config_supplies_data_but_keeps_trained_inputs(kitti_run):
    from configs import usvinland
    from lcpr_jax.evaluation.plan import resolve_config

    cli = usvinland.get_config("")  # the paper size: its inputs must not win
    cli.data.root = "/somewhere/usv"
    config = resolve_config(cli, kitti_run, file_given=True)
    assert config.data.format == "generic" and config.data.root == "/somewhere/usv"
    assert tuple(config.eval.sequences) == ("H05_9_115_700", "N03_2_80_536")
    assert tuple(config.data.image_size) == (48, 128) and config.data.num_points == 1024
    assert config.model.token_dim == 64  # the model is the trained run's
    # Eval-only overrides (no config file) keep the trained data section.
    kept = resolve_config(cli, kitti_run, overrides=["eval.point_draws"])
    assert kept.data.format == "kitti"
