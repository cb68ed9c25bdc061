"""prepare: cache layout, resuming after an interrupt, a second run doing nothing, the CLI."""

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

from lcpr_jax.data.cache import SequenceCache
from lcpr_jax.data.prepare import PROGRESS, main, prepare_sequence
from lcpr_jax.data.readers import read_sequence
from tests.conftest import REPO_ROOT
from tests.data.fixtures import write_kitti_sequence

N = 12


@pytest.fixture
def seq(tmp_path):
    write_kitti_sequence(tmp_path, "00", num_frames=N, num_points=300)
    return read_sequence("kitti", tmp_path, "00")


def test_layout_and_values(seq, tmp_path):
    cache = prepare_sequence(seq, tmp_path / "cache", (12, 16), 500, progress=False)
    assert cache.path == tmp_path / "cache" / "00_12x16_500p"
    assert cache.images.shape == (N, 12, 16, 3) and cache.images.dtype == np.uint8
    # 300 points -> 500 with replacement: every cached point is one of the scan's.
    assert cache.points.shape == (N, 500, 3) and cache.points.dtype == np.float32
    raw = seq.read_scan(seq.frames[2].scan_path)[:, :3]
    assert np.isin(cache.points[2, :, 0], raw[:, 0]).all()
    np.testing.assert_array_equal(cache.positions, seq.positions)
    np.testing.assert_array_equal(cache.timestamps, seq.timestamps)
    meta = json.loads((cache.path / "meta.json").read_text())
    assert meta["complete"] and meta["num_frames"] == N and meta["source_image_size"] == [24, 32]


def test_second_run_does_nothing(seq, tmp_path):
    first = prepare_sequence(seq, tmp_path / "cache", (12, 16), 64, progress=False)
    stamps = {f.name: f.stat().st_mtime_ns for f in first.path.iterdir()}
    seq.read_scan = lambda path: pytest.fail(f"read {path} again")
    second = prepare_sequence(seq, tmp_path / "cache", (12, 16), 64, progress=False)
    assert {f.name: f.stat().st_mtime_ns for f in second.path.iterdir()} == stamps


def test_interrupt_resumes_with_identical_result(seq, tmp_path):
    # Also: the result does not depend on the number of reading threads (2, 1, then 3).
    clean = prepare_sequence(seq, tmp_path / "clean", (12, 16), 64, progress=False)
    inner, calls = seq.read_scan, []

    def interrupted(path):
        calls.append(path.name)
        if len(calls) == 8:
            raise KeyboardInterrupt
        return inner(path)

    seq.read_scan = interrupted
    with pytest.raises(KeyboardInterrupt):  # one worker: the 8th read is frame 7's
        prepare_sequence(seq, tmp_path / "cache", (12, 16), 64, progress=False, workers=1)
    out = tmp_path / "cache" / clean.path.name
    assert json.loads((out / PROGRESS).read_text())["done"] == 7
    calls.clear()
    seq.read_scan = lambda path: calls.append(path.name) or inner(path)
    resumed = prepare_sequence(seq, tmp_path / "cache", (12, 16), 64, progress=False, workers=3)
    assert sorted(calls) == [f"{i:06d}.bin" for i in range(7, N)]
    np.testing.assert_array_equal(resumed.points, clean.points)
    np.testing.assert_array_equal(resumed.images, clean.images)


def test_changed_input_rebuilds(seq, tmp_path):
    prepare_sequence(seq, tmp_path / "cache", (12, 16), 64, progress=False)
    scan = seq.frames[3].scan_path
    np.tile(np.float32([1, 2, 3, 0]), (40, 1)).tofile(scan)
    with pytest.warns(UserWarning, match="inputs or settings changed, rebuilding"):
        cache = prepare_sequence(seq, tmp_path / "cache", (12, 16), 64, progress=False)
    np.testing.assert_array_equal(cache.points[3], np.tile(np.float32([1, 2, 3]), (64, 1)))


def test_other_settings_get_their_own_folder(seq, tmp_path):
    # Two runs side by side that differ in the resampling seed (or range, ground) must not
    # rebuild each other's cache: each setting has its own folder, the defaults the plain one.
    plain = prepare_sequence(seq, tmp_path, (12, 16), 64, progress=False)
    other = prepare_sequence(seq, tmp_path, (12, 16), 64, seed=1, progress=False)
    ranged = prepare_sequence(
        seq, tmp_path, (12, 16), 64, max_range=30.0, ground_normalise=True, progress=False
    )
    assert plain.path.name == "00_12x16_64p"
    assert other.path.name == "00_12x16_64p_seed1"
    assert ranged.path.name == "00_12x16_64p_range30_ground"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a rebuild warns: none may happen
        again = prepare_sequence(seq, tmp_path, (12, 16), 64, progress=False)
    np.testing.assert_array_equal(again.points, plain.points)


def test_a_second_process_waits_for_the_first(seq, tmp_path):
    # While one process holds the folder's lock (it is writing the cache), another one
    # waits instead of rewriting the arrays; it then opens the finished cache.
    from lcpr_jax.data.prepare import _one_process_at_a_time

    out = tmp_path / "cache" / "00_12x16_64p"
    code = (
        "import sys; from lcpr_jax.data.readers import read_sequence; "
        "from lcpr_jax.data.prepare import prepare_sequence; "
        f"c = prepare_sequence(read_sequence('kitti', {str(tmp_path)!r}, '00'), "
        f"{str(tmp_path / 'cache')!r}, (12, 16), 64, progress=False); print(len(c))"
    )
    with _one_process_at_a_time(out):
        child = subprocess.Popen(
            [sys.executable, "-c", code],
            cwd=REPO_ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            child.wait(timeout=5)
            pytest.fail("the second process did not wait for the lock")
        except subprocess.TimeoutExpired:
            pass
        assert not (out / "meta.json").exists()
    stdout, stderr = child.communicate(timeout=120)
    assert child.returncode == 0, stderr
    assert stdout.strip() == str(N)
    assert "waiting for another process preparing" in stderr


def test_seed_range_crop_and_ground(seq, tmp_path):
    a = prepare_sequence(seq, tmp_path / "a", (12, 16), 64, seed=0, progress=False)
    b = prepare_sequence(seq, tmp_path / "b", (12, 16), 64, seed=1, progress=False)
    assert not np.array_equal(a.points, b.points)
    c = prepare_sequence(
        seq, tmp_path / "c", (12, 16), 64, max_range=30.0, ground_normalise=True, progress=False
    )
    r = np.linalg.norm(c.points, axis=-1)
    assert r.max() <= 30.0 + 40.0  # ground shift moves z only
    assert np.linalg.norm(c.points[..., :2], axis=-1).max() <= 30.0
    np.testing.assert_allclose(np.percentile(c.points[..., 2], 5, axis=1), 0.0, atol=1e-4)


def test_cli(tmp_path, capsys):
    write_kitti_sequence(tmp_path, "00", num_frames=4)
    write_kitti_sequence(tmp_path, "02", num_frames=5)
    out = tmp_path / "out"
    argv = ["--format", "kitti", "--root", str(tmp_path), "--sequences", "00", "02"]
    argv += ["--out", str(out), "--image-size", "8", "12", "--num-points", "32", "--quiet"]
    assert main(argv) == 0
    assert "02: 5 frames" in capsys.readouterr().out
    assert len(SequenceCache.open(out / "02_8x12_32p")) == 5
    os.remove(tmp_path / "sequences" / "00" / "image_2" / "000001.png")
    assert main(argv) == 2
    assert "000001.png: file not found" in capsys.readouterr().err


@pytest.mark.parametrize("factor", ["-1", "nan"])
def test_cli_refuses_a_negative_or_nan_max_gap_factor(tmp_path, capsys, factor):
    write_kitti_sequence(tmp_path, "00", num_frames=4)
    out = tmp_path / "out"
    argv = ["--format", "kitti", "--root", str(tmp_path), "--sequences", "00", "--out", str(out)]
    argv += ["--image-size", "8", "12", "--num-points", "32", "--quiet"]
    assert main([*argv, "--max-gap-factor", factor]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"error: --max-gap-factor {factor}: expected a number of median frame periods > 0 "
        "(0 turns the gap check off)\n"
    )
    assert not out.exists()
    assert main([*argv, "--max-gap-factor", "0"]) == 0


def test_runs_as_a_module(tmp_path):
    write_kitti_sequence(tmp_path, "00", num_frames=3)
    cmd = [sys.executable, "-W", "error::RuntimeWarning", "-m", "lcpr_jax.data.prepare"]
    cmd += ["--format", "kitti", "--root", str(tmp_path), "--sequences", "00", "--quiet"]
    cmd += ["--image-size", "8", "12", "--num-points", "16"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=REPO_ROOT)
    assert done.returncode == 0, done.stderr
    assert len(SequenceCache.open(tmp_path / "cache" / "00_8x12_16p")) == 3
