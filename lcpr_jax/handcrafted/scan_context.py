"""Scan Context (Kim and Kim, IROS 2018): a training-free LiDAR place descriptor and its search.

A scan becomes a ring x sector matrix holding the highest point of each polar
bin; two matrices are compared by the best column shift (yaw) of the mean
column cosine distance. Candidates come from the rotation-invariant ring key
(row means), the top 10 by Euclidean distance, then the full distance ranks them.
Everything is vectorised with NumPy: column shifts by FFT cross-correlation.
"""

from __future__ import annotations

import numpy as np

from lcpr_jax.retrieval.search import Neighbours, loop_top_k

NUM_RINGS = 20
NUM_SECTORS = 60
MAX_RADIUS = 80.0  # metres
LIDAR_HEIGHT = 2.0  # metres added to z so the ground is about 0 and empty bins read 0
NUM_CANDIDATES = 10


def describe(
    points,
    num_rings: int = NUM_RINGS,
    num_sectors: int = NUM_SECTORS,
    max_radius: float = MAX_RADIUS,
    lidar_height: float = LIDAR_HEIGHT,
) -> np.ndarray:
    """Scan Context of one scan.

    Args:
      points: `[N, >=3]` x, y, z metres, sensor at the origin.
    Returns:
      float32 `[num_rings, num_sectors]` max height (z + lidar_height, at least 0) per bin;
      ring 0 is nearest the sensor, sector 0 starts at azimuth 0 (the +x axis), counter-clockwise.
    """
    xyz = np.asarray(points, np.float64)[:, :3]
    xyz = xyz[np.isfinite(xyz).all(axis=1)]
    radius = np.hypot(xyz[:, 0], xyz[:, 1])
    keep = radius < max_radius
    xyz, radius = xyz[keep], radius[keep]
    azimuth = np.mod(np.arctan2(xyz[:, 1], xyz[:, 0]), 2 * np.pi)
    ring = np.minimum((radius / (max_radius / num_rings)).astype(np.int64), num_rings - 1)
    sector = np.minimum((azimuth / (2 * np.pi / num_sectors)).astype(np.int64), num_sectors - 1)
    # Starting from zeros makes empty bins (and points below the assumed ground) read 0,
    # as the authors' Python implementation does.
    desc = np.zeros(num_rings * num_sectors)
    np.maximum.at(desc, ring * num_sectors + sector, xyz[:, 2] + lidar_height)
    return desc.reshape(num_rings, num_sectors).astype(np.float32)


def describe_many(points, **kwargs) -> np.ndarray:
    """float32 `[F, R, S]` Scan Contexts of `[F, N, 3]` scans (or a list of `[N_f, 3]`)."""
    return np.stack([describe(p, **kwargs) for p in points])


def ring_key(desc) -> np.ndarray:
    """Rotation-invariant key: mean of each ring, `[..., R, S]` -> `[..., R]`."""
    return np.asarray(desc, np.float64).mean(axis=-1)


def _unit_columns(desc: np.ndarray):
    """Columns scaled to unit L2 norm (all-zero columns stay zero) and their masks."""
    desc = np.asarray(desc, np.float64)
    norm = np.linalg.norm(desc, axis=-2, keepdims=True)
    mask = norm > 0
    return np.where(mask, desc / np.where(mask, norm, 1.0), 0.0), mask[..., 0, :].astype(np.float64)


def _circular_correlation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """c[..., s] = sum_j a[..., j] * b[..., (j + s) % S], by FFT over the last axis."""
    n = a.shape[-1]
    return np.fft.irfft(np.conj(np.fft.rfft(a, axis=-1)) * np.fft.rfft(b, axis=-1), n=n, axis=-1)


def shift_distances(query, candidates) -> np.ndarray:
    """Distance of `query` to every candidate under every column shift.

    Args:
      query: `[..., R, S]`.
      candidates: `[..., C, R, S]` (leading dims broadcast with the query's).
    Returns:
      float64 `[..., C, S]`: 1 - mean cosine similarity over the columns where both
      matrices are non-empty (1 when no column is shared), for shift s of the candidate.
    """
    qa, qm = _unit_columns(query)
    ca, cm = _unit_columns(candidates)
    sims = _circular_correlation(qa[..., None, :, :], ca).sum(axis=-2)
    engaged = np.rint(_circular_correlation(qm[..., None, :], cm))
    mean = np.where(engaged > 0, sims / np.maximum(engaged, 1), 0.0)
    return np.clip(1.0 - mean, 0.0, 1.0)


def distance(a, b) -> float:
    """Scan Context distance in [0, 1] between two `[R, S]` matrices (min over yaw shifts)."""
    return float(shift_distances(a, np.asarray(b)[None])[0].min())


def yaw_shift(a, b) -> int:
    """Sectors s such that `np.roll(b, -s, axis=1)` best matches `a` (times 360/S: degrees)."""
    return int(shift_distances(a, np.asarray(b)[None])[0].argmin())


def _rerank(descs_q: np.ndarray, descs_db: np.ndarray, candidates: Neighbours) -> Neighbours:
    """Full Scan Context distance of each ring-key candidate, candidates sorted by it."""
    idx = candidates.indices
    dist = np.full(idx.shape, np.inf)
    chunk = 256
    for start in range(0, len(idx), chunk):
        rows = idx[start : start + chunk]
        cand = descs_db[np.where(rows >= 0, rows, 0)]
        d = shift_distances(descs_q[start : start + chunk], cand).min(axis=-1)
        dist[start : start + chunk] = np.where(rows >= 0, d, np.inf)
    order = np.lexsort((idx, dist), axis=1)
    return Neighbours(
        np.take_along_axis(idx, order, axis=1),
        np.take_along_axis(dist, order, axis=1),
        candidates.db_sizes,
    )


def loop_neighbours(descs, min_gap: int = 50, num_candidates: int = NUM_CANDIDATES) -> Neighbours:
    """Loop protocol search: ring-key top candidates among frames j <= i - min_gap, reranked.

    The ring-key search is exact brute force (what a kd-tree over the database returns).

    Args:
      descs: `[N, R, S]` Scan Contexts in time order.
    Returns:
      Neighbours with K = num_candidates, ordered by Scan Context distance.
    """
    descs = np.asarray(descs)
    return _rerank(descs, descs, loop_top_k(ring_key(descs), num_candidates, min_gap))


def split_neighbours(db_descs, query_descs, num_candidates: int = NUM_CANDIDATES) -> Neighbours:
    """Split protocol search: ring-key kd-tree over the database, top candidates reranked.

    Args:
      db_descs: `[M, R, S]`; query_descs: `[Q, R, S]`.
    """
    from scipy.spatial import cKDTree

    db_descs = np.asarray(db_descs)
    query_descs = np.asarray(query_descs)
    k = min(num_candidates, len(db_descs))
    dist, idx = cKDTree(ring_key(db_descs)).query(ring_key(query_descs), k=k)
    idx = np.asarray(idx, np.int64).reshape(len(query_descs), k)
    dist = np.asarray(dist, np.float64).reshape(len(query_descs), k)
    if k < num_candidates:
        idx = np.pad(idx, ((0, 0), (0, num_candidates - k)), constant_values=-1)
        dist = np.pad(dist, ((0, 0), (0, num_candidates - k)), constant_values=np.inf)
    sizes = np.full(len(query_descs), len(db_descs), np.int64)
    return _rerank(query_descs, db_descs, Neighbours(idx, dist, sizes))


__all__ = [
    "describe",
    "describe_many",
    "distance",
    "loop_neighbours",
    "ring_key",
    "shift_distances",
    "split_neighbours",
    "yaw_shift",
]
