"""Exact k-nearest-neighbour search over descriptors: NumPy brute force, or faiss when installed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Query rows per block of the distance matrix: bounds memory at about 8 MB a block per 1000 frames.
_CHUNK = 1024


@dataclass
class Neighbours:
    """The k best database frames of each query, best first.

    indices:   int64 `[Q, K]`, -1 where the query's database has fewer than K frames.
    distances: float64 `[Q, K]`, ascending, inf where padded.
    db_sizes:  int64 `[Q]`, how many database frames the query was searched against
               (0: the query has no database and is skipped by the protocols).
    """

    indices: np.ndarray
    distances: np.ndarray
    db_sizes: np.ndarray

    def __len__(self) -> int:
        return int(self.indices.shape[0])


def faiss_available() -> bool:
    try:
        import faiss  # noqa: F401
    except ImportError:
        return False
    return True


def pairwise_distances(queries: np.ndarray, database: np.ndarray) -> np.ndarray:
    """Euclidean distances float64 `[Q, M]` between `[Q, D]` and `[M, D]`.

    Computed in float64 by the expanded form; for descriptors of norm about 1 the
    cancellation error is about 1e-8, far below any meaningful threshold.
    """
    q = np.asarray(queries, np.float64)
    d = np.asarray(database, np.float64)
    sq = np.einsum("ij,ij->i", q, q)[:, None] + np.einsum("ij,ij->i", d, d)[None, :]
    sq -= 2.0 * (q @ d.T)
    np.maximum(sq, 0.0, out=sq)
    return np.sqrt(sq, out=sq)


def _smallest_k(dist: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Row-wise k smallest of float64 `[Q, M]`, ordered by (distance, index)."""
    q, m = dist.shape
    kk = min(k, m)
    if kk == 0:
        return np.full((q, k), -1, np.int64), np.full((q, k), np.inf)
    if kk < m:
        part = np.argpartition(dist, kk - 1, axis=1)[:, :kk]
    else:
        part = np.broadcast_to(np.arange(m), (q, m)).copy()
    pd = np.take_along_axis(dist, part, axis=1)
    # lexsort's last key is primary: distance first, then the lower index on ties.
    order = np.lexsort((part, pd), axis=1)
    idx = np.take_along_axis(part, order, axis=1).astype(np.int64)
    dd = np.take_along_axis(pd, order, axis=1)
    idx[~np.isfinite(dd)] = -1
    if kk < k:
        idx = np.pad(idx, ((0, 0), (0, k - kk)), constant_values=-1)
        dd = np.pad(dd, ((0, 0), (0, k - kk)), constant_values=np.inf)
    return idx, dd


def top_k(database: np.ndarray, queries: np.ndarray, k: int, backend: str = "numpy") -> Neighbours:
    """The k nearest database rows of every query (split protocol, loop detector).

    Args:
      database: `[M, D]` descriptors.
      queries: `[Q, D]` descriptors.
      k: neighbours per query.
      backend: "numpy" (exact brute force), "faiss" (exact IndexFlatL2), or "auto"
        (faiss when importable).
    """
    database = np.asarray(database)
    queries = np.asarray(queries)
    if backend == "auto":
        backend = "faiss" if faiss_available() else "numpy"
    if backend == "faiss":
        return _faiss_top_k(database, queries, k)
    if backend != "numpy":
        raise ValueError(f"search backend {backend!r}: expected 'numpy', 'faiss' or 'auto'")
    idx = np.empty((len(queries), k), np.int64)
    dist = np.empty((len(queries), k))
    for start in range(0, len(queries), _CHUNK):
        stop = start + _CHUNK
        idx[start:stop], dist[start:stop] = _smallest_k(
            pairwise_distances(queries[start:stop], database), k
        )
    return Neighbours(idx, dist, np.full(len(queries), len(database), np.int64))


def _faiss_top_k(database: np.ndarray, queries: np.ndarray, k: int) -> Neighbours:
    import faiss

    index = faiss.IndexFlatL2(database.shape[1])
    index.add(np.ascontiguousarray(database, np.float32))
    sq, idx = index.search(np.ascontiguousarray(queries, np.float32), k)
    dist = np.sqrt(np.maximum(sq.astype(np.float64), 0.0))
    idx = idx.astype(np.int64)
    dist[idx < 0] = np.inf
    return Neighbours(idx, dist, np.full(len(queries), len(database), np.int64))


def loop_top_k(descriptors: np.ndarray, k: int, min_gap: int = 50) -> Neighbours:
    """Loop protocol search: for frame i the database is every frame j with i - j >= min_gap.

    Args:
      descriptors: `[N, D]`, in time order.
    Returns:
      Neighbours with Q = N; rows i < min_gap have db_size 0 and only padding.
    """
    desc = np.asarray(descriptors)
    n = len(desc)
    idx = np.full((n, k), -1, np.int64)
    dist = np.full((n, k), np.inf)
    db_sizes = np.clip(np.arange(n) - min_gap + 1, 0, None).astype(np.int64)
    for start in range(min_gap, n, _CHUNK):
        stop = min(start + _CHUNK, n)
        db_stop = stop - min_gap  # frames 0 .. stop-1-min_gap are in some query's database
        d = pairwise_distances(desc[start:stop], desc[:db_stop])
        rows = np.arange(start, stop)[:, None]
        d[np.arange(db_stop)[None, :] > rows - min_gap] = np.inf
        idx[start:stop], dist[start:stop] = _smallest_k(d, k)
    return Neighbours(idx, dist, db_sizes)
