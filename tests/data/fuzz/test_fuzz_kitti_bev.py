"""The kitti-bev converter's output (shared/data/kitti-bev/to_generic.py) read by the generic
reader as the LiDAR-only sequence it is, and damaged: its poses.csv and .npy scans read
correctly or name the file."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from lcpr_jax.data.generic import read_generic_sequence
from tests.conftest import SHARED_DATA
from tests.data.fuzz.damage import BUDGETS, damaged_bytes, damaged_text, read_or_named_error, run
from tests.data.fuzz.test_fuzz_scans import _check_points
from tests.data.fuzz.test_fuzz_text import _check_sequence

CONVERTER = SHARED_DATA / "kitti-bev" / "to_generic.py"
EVERY = 250  # sequence 06 has 1101 frames: 5 of them


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    """OUT/06 as the converter writes it: LiDAR-only (no image column)."""
    if not CONVERTER.is_file():
        pytest.skip("../shared/data/kitti-bev (converter, BEV images) is not beside this checkout")
    out = tmp_path_factory.mktemp("bev")
    subprocess.run(
        [sys.executable, str(CONVERTER), "06", str(out / "raw"), "--every", str(EVERY)],
        check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    return out


def test_converter_output_reads(converted):
    poses = np.loadtxt(SHARED_DATA / "kitti-bev" / "06" / "pose.txt").reshape(-1, 3, 4)
    seq = read_generic_sequence(converted / "raw", "06")
    _check_sequence(seq, len(range(0, len(poses), EVERY)))
    assert not seq.has_images and all(f.image_path is None for f in seq.frames)
    np.testing.assert_allclose(seq.positions, poses[::EVERY, :, 3], atol=1e-6)
    for frame in seq.frames:
        points = seq.read_scan(frame.scan_path)
        _check_points(points, 3)
        assert (np.abs(points[:, :2]) <= 30.2).all()  # +-25 m of BEV cells (0.4 m), 75 px


@pytest.mark.parametrize("budget", BUDGETS)
def test_damaged_converter_poses(converted, tmp_path, budget):
    source = converted / "raw" / "06"
    seq = tmp_path / "06"
    seq.mkdir()
    (seq / "scans").symlink_to(source / "scans")
    path = seq / "poses.csv"
    original = (source / "poses.csv").read_text()

    def check(raw):
        path.write_bytes(raw)
        got = read_or_named_error(lambda: read_generic_sequence(tmp_path, "06"), path)
        if got is not None:
            _check_sequence(got, len(got))
            assert not got.has_images or all(f.image_path.is_file() for f in got.frames)

    run(budget, damaged_text(original, sep=","), check)


@pytest.mark.parametrize("budget", BUDGETS)
def test_damaged_converter_scan(converted, tmp_path, budget):
    source = next((converted / "raw" / "06" / "scans").glob("*.npy"))
    path = tmp_path / source.name
    original = source.read_bytes()
    read = read_generic_sequence(converted / "raw", "06").read_scan

    def check(raw):
        path.write_bytes(raw)
        points = read_or_named_error(lambda: read(path), path)
        if points is not None:
            _check_points(points, 3)

    run(budget, damaged_bytes(original), check)
