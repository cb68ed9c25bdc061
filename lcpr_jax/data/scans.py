"""Reading LiDAR scans (KITTI .bin, NCLT packed .bin, .npy, .pcd, .ply) with validation."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from lcpr_jax.data.cloud_header import check_cloud_header
from lcpr_jax.data.npy import open_npy
from lcpr_jax.errors import DataError
from lcpr_jax.open3d_import import import_open3d

KITTI_RECORD = np.dtype("<f4")  # x, y, z, reflectance: 4 of them a point
NCLT_RECORD = np.dtype(
    [("x", "<u2"), ("y", "<u2"), ("z", "<u2"), ("intensity", "u1"), ("laser", "u1")]
)
NCLT_SCALE = 0.005
NCLT_OFFSET = -100.0
SCAN_SUFFIXES = (".bin", ".npy", ".pcd", ".ply")
# A LiDAR sees a few hundred metres; a point beyond this is a damaged value (whose square
# would overflow float32 in the network's distance computations), not a measurement.
MAX_POINT_RANGE = 1e5  # metres


class ScanPointsDroppedWarning(UserWarning):
    """Points with NaN, inf or an absurd coordinate were dropped from a scan."""


def _read_bytes(path: Path) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as err:
        raise DataError(f"scan {path}: cannot be read ({err.strerror or err})") from err


def _check_points(path: Path, points: np.ndarray) -> np.ndarray:
    """Drops (with a warning) points whose x, y, z are not finite or beyond MAX_POINT_RANGE;
    rejects empty scans and scans with no point left."""
    if points.shape[0] == 0:
        raise DataError(f"scan {path}: empty (0 points), expected at least one point")
    xyz = points[:, :3]
    with np.errstate(invalid="ignore"):
        keep = np.isfinite(xyz).all(axis=1) & (np.abs(xyz) <= MAX_POINT_RANGE).all(axis=1)
    if not keep.any():
        raise DataError(
            f"scan {path}: all {points.shape[0]} points are NaN, inf or beyond "
            f"{MAX_POINT_RANGE:g} m, expected LiDAR points"
        )
    if not keep.all():
        warnings.warn(
            f"scan {path}: {int((~keep).sum())} of {points.shape[0]} points are NaN, inf or "
            f"beyond {MAX_POINT_RANGE:g} m, dropped",
            ScanPointsDroppedWarning,
            stacklevel=3,
        )
        points = points[keep]
    return points


def read_kitti_bin(path: str | os.PathLike) -> np.ndarray:
    """KITTI Velodyne file -> float32 `[n, 4]` (x, y, z, reflectance)."""
    path = Path(path)
    raw = _read_bytes(path)
    record = 4 * KITTI_RECORD.itemsize
    if len(raw) % record:
        raise DataError(
            f"scan {path}: {len(raw)} bytes is not a multiple of {record} "
            "(KITTI float32 x, y, z, reflectance)"
        )
    points = np.frombuffer(raw, KITTI_RECORD).reshape(-1, 4)
    return _check_points(path, points)


def read_nclt_bin(path: str | os.PathLike) -> np.ndarray:
    """NCLT `velodyne_sync` packed file -> float32 `[n, 4]` (x, y, z metres, intensity)."""
    path = Path(path)
    raw = _read_bytes(path)
    if len(raw) % NCLT_RECORD.itemsize:
        raise DataError(
            f"scan {path}: {len(raw)} bytes is not a multiple of {NCLT_RECORD.itemsize} "
            "(NCLT packed uint16 x, y, z, uint8 intensity, uint8 laser id)"
        )
    rec = np.frombuffer(raw, NCLT_RECORD)
    points = np.empty((rec.shape[0], 4), np.float32)
    for col, name in enumerate(("x", "y", "z")):
        points[:, col] = rec[name].astype(np.float32) * NCLT_SCALE + NCLT_OFFSET
    points[:, 3] = rec["intensity"]
    return _check_points(path, points)


def read_npy(path: str | os.PathLike) -> np.ndarray:
    """`.npy` array `[n, C >= 3]` of numbers (x, y, z first) -> float32 `[n, C]`."""
    path = Path(path)
    arr = open_npy(path, "scan")
    if arr.dtype.kind not in "biuf":
        raise DataError(f"scan {path}: array of dtype {arr.dtype}, expected numbers")
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise DataError(f"scan {path}: array of shape {arr.shape}, expected [n, 3 or more]")
    try:
        with np.errstate(over="ignore"):  # float64 beyond float32's range becomes inf, dropped
            points = np.array(arr, np.float32)
    except (OSError, ValueError) as err:  # e.g. the file shrank while mapped
        raise DataError(f"scan {path}: not a readable .npy array ({err})") from None
    return _check_points(path, points)


def read_open3d(path: str | os.PathLike) -> np.ndarray:
    """`.pcd` / `.ply` point cloud (via Open3D) -> float32 `[n, 3]`."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"scan {path}: file not found")
    check_cloud_header(path)  # Open3D fills a body shorter than its header with garbage
    o3d = import_open3d(f"scan {path}: reading .pcd/.ply")  # lazily: only this format needs it

    # Open3D prints a warning and returns an empty cloud on unreadable files; the
    # emptiness check below turns that into a DataError.
    cloud = o3d.io.read_point_cloud(str(path))
    with np.errstate(over="ignore"):  # beyond float32's range becomes inf, dropped
        points = np.asarray(cloud.points, np.float32).reshape(-1, 3)
    if points.shape[0] == 0:
        raise DataError(f"scan {path}: empty or unreadable point cloud, expected points")
    return _check_points(path, points)


def read_scan(path: str | os.PathLike) -> np.ndarray:
    """Any supported scan by suffix (.bin = KITTI float32 x, y, z, r) -> float32 `[n, C]`."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".bin":
        return read_kitti_bin(path)
    if suffix == ".npy":
        return read_npy(path)
    if suffix in (".pcd", ".ply"):
        return read_open3d(path)
    raise DataError(f"scan {path}: unknown suffix {suffix!r}, expected one of {SCAN_SUFFIXES}")
