"""Damaged scans (KITTI and NCLT .bin, .npy, .pcd, .ply) and images: each reads correctly
or ends in one DataError naming the file; no point read has NaN, inf or an absurd value."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from lcpr_jax.data.images import read_image
from lcpr_jax.data.scans import (
    KITTI_RECORD,
    MAX_POINT_RANGE,
    read_kitti_bin,
    read_nclt_bin,
    read_npy,
    read_scan,
)
from tests.data.fixtures import write_ascii_pcd, write_ascii_ply, write_nclt_session
from tests.data.fuzz.damage import BUDGETS, damaged_bytes, damaged_text, read_or_named_error, run

RNG = np.random.default_rng(0)
CLOUD = RNG.uniform(-30, 30, (12, 4)).astype(np.float32)


def _check_points(points, min_columns=3):
    assert points.dtype == np.float32 and points.ndim == 2 and points.shape[1] >= min_columns
    assert len(points) >= 1
    assert np.isfinite(points[:, :3]).all() and (np.abs(points[:, :3]) <= MAX_POINT_RANGE).all()


def _valid_rows(points):
    xyz = points[:, :3]
    with np.errstate(invalid="ignore"):
        return points[np.isfinite(xyz).all(1) & (np.abs(xyz) <= MAX_POINT_RANGE).all(1)]


# Float32 values of every kind a damaged scan holds.
SCAN_VALUES = st.sampled_from([np.nan, np.inf, -np.inf, 1e38, -3e5, 1e-45, 0.0]) | st.floats(
    width=32
)


@st.composite
def kitti_scan_bytes(draw):
    """A valid scan with some values replaced (NaN, inf, absurd), then maybe byte damage."""
    points = CLOUD.copy()
    for _ in range(draw(st.integers(0, 6))):
        i, j = draw(st.integers(0, len(points) - 1)), draw(st.integers(0, 3))
        points[i, j] = draw(SCAN_VALUES)
    raw = points.tobytes()
    return draw(damaged_bytes(raw)) if draw(st.booleans()) else raw


@pytest.mark.parametrize("budget", BUDGETS)
def test_kitti_bin(tmp_path, budget):
    path = tmp_path / "000000.bin"

    def check(raw):
        path.write_bytes(raw)
        points = read_or_named_error(lambda: read_kitti_bin(path), path)
        if points is not None:
            _check_points(points, 4)
            whole = np.frombuffer(raw, KITTI_RECORD).reshape(-1, 4)
            np.testing.assert_array_equal(points, _valid_rows(whole))

    run(budget, kitti_scan_bytes(), check)


@pytest.mark.parametrize("budget", BUDGETS)
def test_nclt_packed_bin(tmp_path, budget):
    write_nclt_session(tmp_path, num_frames=1)
    path = next((tmp_path / "2012-01-15" / "velodyne_sync").glob("*.bin"))
    original = path.read_bytes()

    def check(raw):
        path.write_bytes(raw)
        points = read_or_named_error(lambda: read_nclt_bin(path), path)
        if points is not None:
            _check_points(points, 4)
            assert len(points) == len(raw) // 8
            assert (points[:, :3] >= -100).all() and (points[:, :3] <= 228).all()

    run(budget, damaged_bytes(original), check)


NPY_DTYPES = st.sampled_from(
    ["<f4", "<f4", ">f4", "<f8", "<f8", "<f2", "<i4", "|u1", "|b1", "<c8", "<U2", "<M8[s]", "<i8"]
)


@st.composite
def npy_bytes(draw, path):
    """An array of any small shape and dtype (NaN, inf, absurd values included), saved as
    .npy, then maybe byte damage (truncated headers and data included)."""
    dtype = np.dtype(draw(NPY_DTYPES))
    # Half of them the right rank ([n, 3..5]), so the values, not only the shape, are tried.
    good_shape = st.tuples(st.integers(1, 8), st.integers(3, 5))
    shape = draw(good_shape | hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=6))
    if dtype.kind == "f":
        elements = st.floats(width=min(64, 8 * dtype.itemsize), allow_subnormal=False)
        arr = draw(hnp.arrays(dtype, shape, elements=elements))
    else:
        arr = draw(hnp.arrays(dtype, shape))
    np.save(path, arr)
    raw = path.read_bytes()
    damaged = draw(damaged_bytes(raw)) if draw(st.booleans()) else raw
    return arr, damaged, damaged == raw


@pytest.mark.parametrize("budget", BUDGETS)
def test_npy(tmp_path, budget):
    path = tmp_path / "0000.npy"

    def check(example):
        arr, raw, intact = example
        path.write_bytes(raw)
        points = read_or_named_error(lambda: read_npy(path), path)
        valid = arr.ndim == 2 and arr.shape[1] >= 3 and arr.dtype.kind in "biuf"
        if intact and valid:
            with np.errstate(over="ignore"):
                want = _valid_rows(arr.astype(np.float32))
            if len(want):  # an intact array with a point must read, and exactly
                assert points is not None
                np.testing.assert_array_equal(points, want)
        if points is not None:
            _check_points(points, 3)

    run(budget, npy_bytes(path), check)


def _text_scan(suffix, write):
    def test(tmp_path, budget):
        path = tmp_path / f"0000.{suffix}"
        write(path, CLOUD[:, :3])
        original = path.read_text()

        def check(raw):
            path.write_bytes(raw)
            points = read_or_named_error(lambda: read_scan(path), path)
            if points is not None:
                _check_points(points, 3)
                assert points.shape[1] == 3

        run(budget, damaged_text(original), check)

    return pytest.mark.parametrize("budget", BUDGETS)(test)


test_pcd = _text_scan("pcd", write_ascii_pcd)
test_ply = _text_scan("ply", write_ascii_ply)


@pytest.mark.parametrize("budget", BUDGETS)
def test_generic_bin_through_read_scan(tmp_path, budget):
    path = tmp_path / "0000.bin"

    def check(raw):
        path.write_bytes(raw)
        points = read_or_named_error(lambda: read_scan(path), path)
        if points is not None:
            _check_points(points, 4)

    run(budget, kitti_scan_bytes(), check)


IMAGE_KINDS = st.sampled_from(
    [
        (".png", "u1", 3),
        (".png", "u1", 1),
        (".png", "u1", 4),
        (".png", "<u2", 3),
        (".jpg", "u1", 3),
        (".tiff", "u1", 3),
        (".tiff", "<u2", 1),
        (".tiff", "<f4", 3),
        (".tiff", "<f8", 1),
    ]  # fmt: skip
)


@st.composite
def image_bytes(draw):
    """An encoded image of some format, depth and channel count, then maybe damage."""
    suffix, dtype, channels = draw(IMAGE_KINDS)
    height, width = draw(st.integers(1, 9)), draw(st.integers(1, 9))
    shape = (height, width) if channels == 1 else (height, width, channels)
    pixels = draw(hnp.arrays(np.dtype(dtype), shape))
    ok, buf = cv2.imencode(suffix, pixels)
    assert ok
    raw = buf.tobytes()
    expected = draw(st.sampled_from([None, (height, width), (5, 7)]))
    return suffix, expected, (draw(damaged_bytes(raw)) if draw(st.booleans()) else raw)


@pytest.mark.parametrize("budget", BUDGETS)
def test_images(tmp_path, budget):
    def check(example):
        suffix, expected, raw = example
        path = tmp_path / f"000000{suffix}"
        path.write_bytes(raw)
        image = read_or_named_error(lambda: read_image(path, expected), path)
        if image is not None:
            assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
            assert expected is None or image.shape[:2] == expected

    run(budget, image_bytes(), check)
