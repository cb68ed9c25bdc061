"""Voxel-downsampled full scans (with normals) and LiDAR poses beside a sequence's cache, for
geometric verification of loop candidates (lcpr_jax/evaluation/verify.py).

Made once (by `prepare --verify-voxel`, or on first use by evaluation), so verifying a
candidate reads a few thousand points instead of reading and downsampling a raw scan.
Layout, inside the sequence's cache folder:
  verify_points.npy   float32 [T, 6]   x, y, z, normal x, y, z of every frame, concatenated
  verify_offsets.npy  int64   [N + 1]  frame i is rows offsets[i] : offsets[i + 1]
  verify_poses.npy    float64 [N, 4, 4] LiDAR pose in the world (NaN when the reader has none)
  verify_scans.json   the voxel size; `complete: true` is written last
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from lcpr_jax.data.cache import SequenceCache
from lcpr_jax.errors import DataError
from lcpr_jax.open3d_import import import_open3d

POINTS_FILE = "verify_points.npy"
OFFSETS_FILE = "verify_offsets.npy"
POSES_FILE = "verify_poses.npy"
META_FILE = "verify_scans.json"


@dataclass
class VerifyScans:
    """Memory-mapped downsampled scans of one sequence."""

    points: np.ndarray  # float32 [T, 6]
    offsets: np.ndarray  # int64 [N + 1]
    poses: np.ndarray  # float64 [N, 4, 4]
    voxel: float

    def __len__(self) -> int:
        return len(self.offsets) - 1

    def scan(self, i: int) -> np.ndarray:
        """float32 `[n_i, 6]` points and normals of frame `i`."""
        return np.asarray(self.points[self.offsets[i] : self.offsets[i + 1]])

    @property
    def has_poses(self) -> bool:
        return bool(np.isfinite(self.poses).all())


def downsample_with_normals(scan, voxel: float) -> np.ndarray:
    """float32 `[m, 6]`: the finite points of `[n, >=3]` on a `voxel`-metre grid, with normals
    from their neighbours within 3 voxels."""
    o3d = import_open3d("geometric verification (registration of scans)")

    xyz = np.asarray(scan, np.float64)[:, :3]
    xyz = xyz[np.isfinite(xyz).all(axis=1)]
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(xyz)
    cloud = cloud.voxel_down_sample(float(voxel))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(3.0 * voxel, 20))
    return np.hstack([np.asarray(cloud.points), np.asarray(cloud.normals)]).astype(np.float32)


def lidar_poses(sequence) -> np.ndarray:
    """float64 `[N, 4, 4]` LiDAR poses of a sequence (the KITTI reader, which the synthetic
    world uses, lists them), NaN where the reader gives positions only."""
    poses = sequence.extra.get("lidar_poses")
    if poses is not None and len(poses) == len(sequence):
        return np.asarray(poses, np.float64)
    return np.full((len(sequence), 4, 4), np.nan)


def _read_meta(cache: SequenceCache) -> dict:
    try:
        return json.loads((cache.path / META_FILE).read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def _open(cache: SequenceCache, voxel: float) -> VerifyScans:
    try:
        points = np.load(cache.path / POINTS_FILE, mmap_mode="r")
        offsets = np.load(cache.path / OFFSETS_FILE)
        poses = np.load(cache.path / POSES_FILE)
    except (OSError, ValueError) as err:
        raise DataError(f"verification scans in {cache.path}: unreadable ({err})") from err
    if len(offsets) != len(cache) + 1 or offsets[-1] != len(points) or len(poses) != len(cache):
        raise DataError(
            f"verification scans in {cache.path}: {len(offsets) - 1} frames, expected "
            f"{len(cache)}; delete {META_FILE} to rebuild them"
        )
    return VerifyScans(points, offsets, poses, voxel)


def ensure_verify_scans(
    cache: SequenceCache, sequence, voxel: float, progress: bool = True
) -> VerifyScans:
    """The downsampled scans of `cache`, made from every full scan of `sequence` (the listing
    the cache was prepared from) when missing, unfinished or made at another voxel size."""
    voxel = float(voxel)
    meta = _read_meta(cache)
    if (
        meta.get("complete")
        and meta.get("voxel") == voxel
        and meta.get("cache") == cache.meta.get("fingerprint")
    ):
        return _open(cache, voxel)
    if len(sequence) != len(cache):
        raise DataError(
            f"cache {cache.path}: {len(cache)} frames but its sequence lists {len(sequence)}; "
            "prepare the cache again"
        )
    (cache.path / META_FILE).unlink(missing_ok=True)
    frames = tqdm(
        sequence.frames,
        desc=f"verification scans {cache.name}",
        unit="frame",
        disable=not progress,
        leave=False,
    )
    parts = [downsample_with_normals(sequence.read_scan(f.scan_path), voxel) for f in frames]
    offsets = np.zeros(len(parts) + 1, np.int64)
    offsets[1:] = np.cumsum([len(p) for p in parts])
    np.save(cache.path / POINTS_FILE, np.concatenate(parts).astype(np.float32))
    np.save(cache.path / OFFSETS_FILE, offsets)
    np.save(cache.path / POSES_FILE, lidar_poses(sequence))
    record = {
        "voxel": voxel,
        "cache": cache.meta.get("fingerprint"),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "complete": True,
    }
    tmp = cache.path / (META_FILE + ".tmp")
    tmp.write_text(json.dumps(record, indent=2))
    tmp.replace(cache.path / META_FILE)
    return _open(cache, voxel)


def open_verify_scans(data_config, caches: dict, voxel: float, progress: bool = True) -> dict:
    """{sequence: VerifyScans} for the opened `caches` ({sequence: SequenceCache}), reading
    each sequence with data_config's reader to build what is missing."""
    from lcpr_jax.data.readers import read_configured_sequence

    out = {}
    for name, cache in caches.items():
        seq = read_configured_sequence(data_config, name, read_images=False)  # scans only
        out[name] = ensure_verify_scans(cache, seq, voxel, progress)
    return out
