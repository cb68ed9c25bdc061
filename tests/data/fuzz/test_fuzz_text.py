"""Damaged text files (KITTI poses, times, calib; NCLT ground truth; generic poses.csv):
each reads correctly or ends in one DataError naming the file, never a non-finite value."""

from __future__ import annotations

import numpy as np
import pytest

from lcpr_jax.data.generic import read_generic_sequence
from lcpr_jax.data.kitti import read_kitti_sequence
from lcpr_jax.data.nclt import read_groundtruth, read_nclt_sequence
from lcpr_jax.data.poses import (
    MAX_COORDINATE,
    MAX_SECONDS,
    read_kitti_calib,
    read_kitti_poses,
    read_times,
)
from tests.data.fixtures import write_generic_sequence, write_kitti_sequence, write_nclt_session
from tests.data.fuzz.damage import BUDGETS, damaged_text, read_or_named_error, run

NUM_FRAMES = 6


def _rows(raw: bytes) -> list[list[str]]:
    """The non-blank lines of a file the reader accepted, split on whitespace."""
    return [line.split() for line in raw.decode("utf-8-sig").splitlines() if line.strip()]


def _check_sequence(seq, num_frames: int) -> None:
    assert len(seq) == num_frames
    positions, times = seq.positions, seq.timestamps
    assert np.isfinite(positions).all() and (np.abs(positions) <= MAX_COORDINATE).all()
    assert np.isfinite(times).all() and (np.diff(times) > 0).all()


@pytest.fixture
def kitti(tmp_path):
    write_kitti_sequence(tmp_path, "00", num_frames=NUM_FRAMES, num_points=20, image_hw=(4, 6))
    return tmp_path


def _files(root):
    seq = root / "sequences" / "00"
    return {
        "poses": root / "poses" / "00.txt",
        "times": seq / "times.txt",
        "calib": seq / "calib.txt",
    }


@pytest.mark.parametrize("budget", BUDGETS)
def test_kitti_poses(kitti, budget):
    path = _files(kitti)["poses"]
    original = path.read_text()

    def check(raw):
        path.write_bytes(raw)
        poses = read_or_named_error(lambda: read_kitti_poses(path), path)
        if poses is None:
            return
        rows = _rows(raw)
        assert poses.shape == (len(rows), 4, 4) and np.isfinite(poses).all()
        np.testing.assert_array_equal(poses[:, :3].reshape(len(rows), 12), np.float64(rows))
        np.testing.assert_array_equal(poses[:, 3], np.tile([0.0, 0, 0, 1], (len(rows), 1)))

    run(budget, damaged_text(original), check)


@pytest.mark.parametrize("budget", BUDGETS)
def test_kitti_times(kitti, budget):
    path = _files(kitti)["times"]
    original = path.read_text()

    def check(raw):
        path.write_bytes(raw)
        times = read_or_named_error(lambda: read_times(path), path)
        if times is None:
            return
        want = [float(row[0]) for row in _rows(raw)]
        np.testing.assert_array_equal(times, want)
        assert np.isfinite(times).all() and (np.abs(times) <= MAX_SECONDS).all()

    run(budget, damaged_text(original), check)


@pytest.mark.parametrize("budget", BUDGETS)
def test_kitti_calib(kitti, budget):
    path = _files(kitti)["calib"]
    original = path.read_text()

    def check(raw):
        path.write_bytes(raw)
        calib = read_or_named_error(lambda: read_kitti_calib(path), path)
        if calib is None:
            return
        tr = calib["Tr"]
        assert tr.shape == (4, 4) and np.isfinite(tr).all()
        np.testing.assert_array_equal(tr[3], [0.0, 0, 0, 1])
        assert np.isfinite(np.linalg.inv(tr)).all()
        assert all(np.isfinite(m).all() for m in calib.values())

    run(budget, damaged_text(original), check)


@pytest.mark.parametrize("budget", BUDGETS)
def test_kitti_sequence_with_a_damaged_text_file(kitti, budget):
    from hypothesis import strategies as st

    files = _files(kitti)
    originals = {k: p.read_text() for k, p in files.items()}

    def check(example):
        which, raw = example
        for k, p in files.items():
            p.write_text(originals[k])
        files[which].write_bytes(raw)
        seq = read_or_named_error(lambda: read_kitti_sequence(kitti, "00"), files[which])
        if seq is not None:
            _check_sequence(seq, NUM_FRAMES)

    strategy = st.sampled_from(sorted(files)).flatmap(
        lambda k: st.tuples(st.just(k), damaged_text(originals[k]))
    )
    run(budget, strategy, check)


@pytest.mark.parametrize("budget", BUDGETS)
def test_nclt_ground_truth(tmp_path, budget):
    write_nclt_session(tmp_path, num_frames=4)
    path = tmp_path / "2012-01-15" / "groundtruth_2012-01-15.csv"
    original = path.read_text()

    def check(raw):
        path.write_bytes(raw)
        gt = read_or_named_error(lambda: read_groundtruth(path), path)
        if gt is None:
            return
        assert gt.ndim == 2 and gt.shape[1] == 7 and 1 <= len(gt) <= len(_rows(raw))
        assert np.isfinite(gt).all() and (np.abs(gt[:, 1:4]) <= MAX_COORDINATE).all()
        assert (np.diff(gt[:, 0]) >= 0).all()

    run(budget, damaged_text(original, sep=","), check)


@pytest.mark.parametrize("budget", BUDGETS)
def test_nclt_session_with_damaged_ground_truth(tmp_path, budget):
    write_nclt_session(tmp_path, num_frames=4)
    path = tmp_path / "2012-01-15" / "groundtruth_2012-01-15.csv"
    original = path.read_text()
    velo = tmp_path / "2012-01-15" / "velodyne_sync"

    def check(raw):
        path.write_bytes(raw)
        seq = read_or_named_error(
            lambda: read_nclt_sequence(tmp_path, "2012-01-15"), path, "2012-01-15"
        )
        if seq is not None:
            assert 1 <= len(seq) <= 4
            _check_sequence(seq, len(seq))
            assert all(f.scan_path.parent == velo for f in seq.frames)

    run(budget, damaged_text(original, sep=","), check)


@pytest.mark.parametrize("budget", BUDGETS)
def test_generic_poses_csv(tmp_path, budget):
    write_generic_sequence(tmp_path, "run1", num_frames=4)
    path = tmp_path / "run1" / "poses.csv"
    original = path.read_text()

    def check(raw):
        path.write_bytes(raw)
        seq = read_or_named_error(lambda: read_generic_sequence(tmp_path, "run1"), path)
        if seq is None:
            return
        _check_sequence(seq, len(seq))
        assert all(f.scan_path.is_file() for f in seq.frames)
        # A header whose image column became another name ("nan") lists a LiDAR-only
        # sequence, as the format says; otherwise every listed image exists.
        lidar_only = {f.image_path is None for f in seq.frames}
        assert lidar_only == {True} or all(f.image_path.is_file() for f in seq.frames)
        quats = seq.extra.get("quaternions")
        assert quats is None or np.isfinite(quats).all()

    run(budget, damaged_text(original, sep=","), check)
