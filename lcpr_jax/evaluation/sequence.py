"""Sequence consistency (SeqSLAM style): a candidate's distance is the mean over an L-frame
diagonal of the query-database distance matrix, in both directions so that a place revisited
driving the other way still matches.

The window starts at the query and runs L - 1 frames ahead, so an online detector answers
L - 1 frames later. Terms that fall outside the matrix (the last L - 1 queries, the ends of
the database) are left out of the mean.
"""

from __future__ import annotations

import numpy as np

from lcpr_jax.retrieval.search import Neighbours, pairwise_distances


def diagonal_mean(dist, length: int) -> np.ndarray:
    """float64 `[Q, M]`: min over the two directions of the diagonal means of `dist`.

    forward[i, j] = mean_k dist[i + k, j + k] and reverse[i, j] = mean_k dist[i + k, j - k],
    k = 0 .. length - 1, over the terms inside `dist` (float `[Q, M]`, query rows in time
    order, database columns in time order). length 1 returns `dist`.
    """
    d = np.asarray(dist, np.float64)
    length = int(length)
    if length <= 1:
        return d.copy()
    q, m = d.shape
    fwd_sum, rev_sum = np.zeros_like(d), np.zeros_like(d)
    fwd_num, rev_num = np.zeros_like(d), np.zeros_like(d)
    for k in range(min(length, q, m)):
        fwd_sum[: q - k, : m - k] += d[k:, k:]
        fwd_num[: q - k, : m - k] += 1
        rev_sum[: q - k, k:] += d[k:, : m - k]
        rev_num[: q - k, k:] += 1
    forward = fwd_sum / np.maximum(fwd_num, 1)
    reverse = rev_sum / np.maximum(rev_num, 1)
    return np.minimum(forward, reverse)


def matrix_neighbours(dist, k: int, min_gap: int | None = None) -> Neighbours:
    """The k smallest entries of each row of float `[Q, M]`, best first (lower index on ties).

    min_gap set: the loop protocol (Q = M = N), row i searches columns j <= i - min_gap.
    """
    d = np.array(dist, np.float64)
    q, m = d.shape
    if min_gap is None:
        sizes = np.full(q, m, np.int64)
    else:
        rows = np.arange(q)[:, None]
        d[np.arange(m)[None, :] > rows - min_gap] = np.inf
        sizes = np.clip(np.arange(q) - min_gap + 1, 0, m).astype(np.int64)
    order = np.argsort(d, axis=1, kind="stable")[:, :k]
    dd = np.take_along_axis(d, order, axis=1)
    idx = np.where(np.isfinite(dd), order, -1).astype(np.int64)
    if order.shape[1] < k:
        pad = k - order.shape[1]
        idx = np.pad(idx, ((0, 0), (0, pad)), constant_values=-1)
        dd = np.pad(dd, ((0, 0), (0, pad)), constant_values=np.inf)
    return Neighbours(idx, dd, sizes)


def descriptor_matrix(queries, database) -> np.ndarray:
    """Euclidean float64 `[Q, M]` between descriptors `[Q, D]` and `[M, D]`."""
    return pairwise_distances(np.asarray(queries), np.asarray(database))


def scan_context_matrix(queries, database) -> np.ndarray:
    """Scan Context distance (min over column shifts) float64 `[Q, M]` between `[Q, R, S]` and
    `[M, R, S]`, in query blocks that keep the FFT workspace near 100 MB."""
    from lcpr_jax.handcrafted import scan_context as sc

    queries, database = np.asarray(queries), np.asarray(database)
    out = np.empty((len(queries), len(database)))
    block = max(1, 20000 // max(len(database), 1))
    for start in range(0, len(queries), block):
        q = queries[start : start + block]
        out[start : start + len(q)] = sc.shift_distances(q, database).min(axis=-1)
    return out
