"""The kitti-bev converter's output (shared/data/kitti-bev/to_generic.py) read by the generic
reader, and damaged: its poses.csv and .npy scans read correctly or name the file."""

from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest

from lcpr_jax.data.generic import read_generic_sequence
from lcpr_jax.errors import DataError
from tests.conftest import SHARED_DATA
from tests.data.fuzz.damage import BUDGETS, damaged_bytes, damaged_text, read_or_named_error, run
from tests.data.fuzz.test_fuzz_scans import _check_points
from tests.data.fuzz.test_fuzz_text import _check_sequence

CONVERTER = SHARED_DATA / "kitti-bev" / "to_generic.py"
EVERY = 250  # sequence 06 has 1101 frames: 5 of them


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    """OUT/06 as the converter writes it, and a copy with an image column added (the
    generic reader needs images until LiDAR-only sequences are supported)."""
    if not CONVERTER.is_file():
        pytest.skip("../shared/data/kitti-bev (converter, BEV images) is not beside this checkout")
    out = tmp_path_factory.mktemp("bev")
    subprocess.run(
        [sys.executable, str(CONVERTER), "06", str(out / "raw"), "--every", str(EVERY)],
        check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    with_images = out / "with_images"
    seq = with_images / "06"
    seq.mkdir(parents=True)
    (seq / "scans").symlink_to(out / "raw" / "06" / "scans")
    (seq / "images").mkdir()
    lines = (out / "raw" / "06" / "poses.csv").read_text().splitlines()
    rows = [lines[0] + ",image"]
    for i, line in enumerate(lines[1:]):
        cv2.imwrite(str(seq / "images" / f"{i}.png"), np.zeros((4, 6, 3), np.uint8))
        rows.append(f"{line},images/{i}.png")
    (seq / "poses.csv").write_text("\n".join(rows) + "\n")
    return out


def test_converter_output_reads(converted):
    poses = np.loadtxt(SHARED_DATA / "kitti-bev" / "06" / "pose.txt").reshape(-1, 3, 4)
    with pytest.raises(DataError, match=r"poses.csv: header lacks \['image'\]"):
        read_generic_sequence(converted / "raw", "06")  # LiDAR-only: a later issue
    seq = read_generic_sequence(converted / "with_images", "06")
    _check_sequence(seq, len(range(0, len(poses), EVERY)))
    np.testing.assert_allclose(seq.positions, poses[::EVERY, :, 3], atol=1e-6)
    for frame in seq.frames:
        points = seq.read_scan(frame.scan_path)
        _check_points(points, 3)
        assert (np.abs(points[:, :2]) <= 30.2).all()  # +-25 m of BEV cells (0.4 m), 75 px


@pytest.mark.parametrize("budget", BUDGETS)
def test_damaged_converter_poses(converted, tmp_path, budget):
    source = converted / "with_images" / "06"
    seq = tmp_path / "06"
    seq.mkdir()
    for name in ("scans", "images"):
        (seq / name).symlink_to(source / name)
    path = seq / "poses.csv"
    original = (source / "poses.csv").read_text()

    def check(raw):
        path.write_bytes(raw)
        got = read_or_named_error(lambda: read_generic_sequence(tmp_path, "06"), path)
        if got is not None:
            _check_sequence(got, len(got))

    run(budget, damaged_text(original, sep=","), check)


@pytest.mark.parametrize("budget", BUDGETS)
def test_damaged_converter_scan(converted, tmp_path, budget):
    source = next((converted / "raw" / "06" / "scans").glob("*.npy"))
    path = tmp_path / source.name
    original = source.read_bytes()
    read = read_generic_sequence(converted / "with_images", "06").read_scan

    def check(raw):
        path.write_bytes(raw)
        points = read_or_named_error(lambda: read(path), path)
        if points is not None:
            _check_points(points, 3)

    run(budget, damaged_bytes(original), check)
