"""The verification cache: built once from the full scans, reopened, rebuilt for another voxel."""

import numpy as np
import pytest

from lcpr_jax.data.cache import write_sequence_cache
from lcpr_jax.data.frames import Frame, Sequence
from lcpr_jax.data.scans import read_scan
from lcpr_jax.data.verify_cache import META_FILE, ensure_verify_scans
from lcpr_jax.errors import DataError
from tests.evaluation.scenes import seen_from, street_scene


def _sequence(tmp_path, n=3, poses=True):
    frames = []
    for i in range(n):
        path = tmp_path / "scans" / f"{i:06d}.npy"
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, seen_from(street_scene(i), np.eye(4), seed=i))
        frames.append(Frame(i, path, path, float(i), np.array([10.0 * i, 0, 0])))
    extra = {}
    if poses:
        extra["lidar_poses"] = np.stack([np.eye(4)] * n)
        extra["lidar_poses"][:, 0, 3] = 10.0 * np.arange(n)
    seq = Sequence("00", tmp_path, "generic", frames, read_scan, extra)
    cache = write_sequence_cache(
        tmp_path / "cache" / "00",
        np.zeros((n, 4, 4, 3), np.uint8),
        np.zeros((n, 8, 3), np.float32),
        seq.positions,
        seq.timestamps,
        {"sequence": "00"},
    )
    return seq, cache


def test_built_once_reopened_and_rebuilt_for_another_voxel(tmp_path):
    seq, cache = _sequence(tmp_path)
    scans = ensure_verify_scans(cache, seq, 0.6, progress=False)
    assert len(scans) == 3 and scans.has_poses
    first = scans.scan(1)
    assert first.shape[1] == 6 and first.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(first[:, 3:], axis=1), 1.0, atol=1e-5)
    # Downsampled: voxel centroids, far fewer than the raw points, each near raw points.
    from scipy.spatial import cKDTree

    raw = np.load(seq.frames[1].scan_path)
    assert len(first) < len(raw) / 2
    dist, _ = cKDTree(raw).query(first[:, :3])
    assert dist.max() < 0.6 * np.sqrt(3)
    stamp = (cache.path / META_FILE).stat().st_mtime_ns
    again = ensure_verify_scans(cache, seq, 0.6, progress=False)
    assert (cache.path / META_FILE).stat().st_mtime_ns == stamp  # reopened, not rebuilt
    np.testing.assert_array_equal(again.scan(2), scans.scan(2))
    coarse = ensure_verify_scans(cache, seq, 1.2, progress=False)
    assert len(coarse.scan(1)) < len(first)


def test_missing_poses_are_nan_and_a_wrong_listing_is_one_sentence(tmp_path):
    seq, cache = _sequence(tmp_path, poses=False)
    assert not ensure_verify_scans(cache, seq, 0.6, progress=False).has_poses
    seq.frames = seq.frames[:2]
    with pytest.raises(DataError, match="prepare the cache again"):
        ensure_verify_scans(cache, seq, 0.9, progress=False)
