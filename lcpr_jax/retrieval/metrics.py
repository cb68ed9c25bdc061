"""Place-recognition metrics of the `loop` and `split` protocols (DESIGN.md section 3).

Counting, shared by every method (the network, one branch, Scan Context):
the top-1 match of a query is accepted when its distance is at most a
threshold; accepted is a true positive when the match lies within `d_pos` of
the query, else a false positive; rejected is a false negative when some
database frame lies within `d_pos`, else a true negative. The thresholds are
every distinct top-1 distance. Methods with their own distance pass
precomputed `Neighbours` (top-K indices and distances per query).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lcpr_jax.retrieval.search import Neighbours, loop_top_k, top_k

RECALL_KS = (1, 5, 10)


@dataclass
class PRResult:
    """Precision-recall curve and summary numbers of one method on one sequence.

    precision, recall, thresholds: float64 `[T]`, by ascending threshold.
    recall_at: {"1": .., "5": .., "10": .., "1%": ..}, fractions of revisit queries.
    """

    precision: np.ndarray
    recall: np.ndarray
    thresholds: np.ndarray
    max_f1: float
    recall_at_100_precision: float
    recall_at: dict = field(default_factory=dict)
    num_queries: int = 0
    num_revisits: int = 0

    @property
    def threshold_at_max_f1(self) -> float | None:
        """The distance threshold reaching max F1 (the smallest one on ties); None if no curve."""
        if not len(self.thresholds):
            return None
        p, r = self.precision, self.recall
        f1 = np.where(p + r > 0, 2 * p * r / np.where(p + r > 0, p + r, 1.0), 0.0)
        return float(self.thresholds[int(np.argmax(f1))])

    def to_dict(self, curves: bool = False) -> dict:
        """JSON-able summary; `curves=True` adds the precision/recall/threshold lists."""
        out = {
            "max_f1": float(self.max_f1),
            "threshold_at_max_f1": self.threshold_at_max_f1,
            "recall_at_100_precision": float(self.recall_at_100_precision),
            "recall_at": {k: float(v) for k, v in self.recall_at.items()},
            "num_queries": int(self.num_queries),
            "num_revisits": int(self.num_revisits),
        }
        if curves:
            out["precision"] = self.precision.tolist()
            out["recall"] = self.recall.tolist()
            out["thresholds"] = self.thresholds.tolist()
        return out


def _positions(positions) -> np.ndarray:
    pos = np.asarray(positions, np.float64)
    if pos.ndim != 2:
        raise ValueError(f"positions: expected [N, 2] or [N, 3], got shape {pos.shape}")
    return pos


def loop_revisits(positions, d_pos: float = 5.0, min_gap: int = 50) -> np.ndarray:
    """bool `[N]`: frame i is a revisit when some frame j with i - j >= min_gap lies within d_pos.

    Args:
      positions: `[N, 2|3]` metres, in time order.
    """
    pos = _positions(positions)
    n = len(pos)
    out = np.zeros(n, bool)
    chunk = 1024
    for start in range(min_gap, n, chunk):
        stop = min(start + chunk, n)
        db = pos[: stop - min_gap]
        diff = pos[start:stop, None, :] - db[None, :, :]
        near = np.einsum("qmd,qmd->qm", diff, diff) <= d_pos * d_pos
        near &= np.arange(len(db))[None, :] <= (np.arange(start, stop) - min_gap)[:, None]
        out[start:stop] = near.any(axis=1)
    return out


def split_positives(db_positions, query_positions, d_pos: float = 5.0) -> np.ndarray:
    """bool `[Q]`: the query has some database frame within d_pos."""
    from scipy.spatial import cKDTree

    db = _positions(db_positions)
    q = _positions(query_positions)
    if len(db) == 0:
        return np.zeros(len(q), bool)
    dist, _ = cKDTree(db).query(q, k=1, distance_upper_bound=d_pos * (1 + 1e-12))
    return np.isfinite(dist) & (dist <= d_pos)


def pr_curve(top1_distance, top1_correct, has_positive):
    """Precision and recall at every distinct top-1 distance used as threshold.

    Args:
      top1_distance: float `[Q]` distance of each query's best match.
      top1_correct: bool `[Q]` the best match lies within d_pos.
      has_positive: bool `[Q]` some database frame lies within d_pos.
    Returns:
      (precision, recall, thresholds, num_tp, num_fp), each `[T]`, by ascending threshold.
    """
    dist = np.asarray(top1_distance, np.float64)
    correct = np.asarray(top1_correct, bool)
    positive = np.asarray(has_positive, bool)
    if len(dist) == 0:
        empty = np.zeros(0)
        return empty, empty, empty, empty.astype(np.int64), empty.astype(np.int64)
    order = np.argsort(dist, kind="stable")
    dist, correct, positive = dist[order], correct[order], positive[order]
    tp = np.cumsum(correct)
    fp = np.cumsum(~correct)
    accepted_positives = np.cumsum(positive)
    # The last index of each distinct distance: everything up to it is accepted. An infinite
    # distance (a candidate that geometric verification rejected) is accepted at no threshold.
    last = np.flatnonzero(np.r_[dist[1:] != dist[:-1], True])
    last = last[np.isfinite(dist[last])]
    tp, fp, accepted_positives = tp[last], fp[last], accepted_positives[last]
    fn = positive.sum() - accepted_positives
    precision = tp / np.maximum(tp + fp, 1)
    recall = np.where(tp + fn > 0, tp / np.maximum(tp + fn, 1), 0.0)
    return precision.astype(np.float64), recall.astype(np.float64), dist[last], tp, fp


def _recall_at(correct: np.ndarray, has_positive: np.ndarray, db_sizes: np.ndarray) -> dict:
    """Recall@K over revisit queries: some of the top-K matches lies within d_pos."""
    out = {}
    num = int(has_positive.sum())
    hits_cum = np.cumsum(correct, axis=1) > 0  # [Q, K]: a hit among the first k+1
    width = correct.shape[1]
    for k in RECALL_KS:
        hit = hits_cum[:, min(k, width) - 1]
        out[str(k)] = float(hit[has_positive].sum() / num) if num else 0.0
    # 1 % of each query's database, at least one frame (PointNetVLAD's convention).
    k1 = np.clip(np.round(db_sizes / 100.0).astype(np.int64), 1, width)
    hit = hits_cum[np.arange(len(k1)), k1 - 1]
    out["1%"] = float(hit[has_positive].sum() / num) if num else 0.0
    return out


def summarise(neighbours: Neighbours, correct: np.ndarray, has_positive: np.ndarray) -> PRResult:
    """PRResult from a search result and its ground truth.

    Args:
      neighbours: top-K per query (queries with db_size 0 are skipped).
      correct: bool `[Q, K]` match k of query q lies within d_pos (False for padding).
      has_positive: bool `[Q]` some database frame lies within d_pos.
    """
    valid = neighbours.db_sizes > 0
    correct = np.asarray(correct, bool)[valid]
    positive = np.asarray(has_positive, bool)[valid]
    dist = neighbours.distances[valid, 0]
    precision, recall, thresholds, tp, fp = pr_curve(dist, correct[:, 0], positive)
    total = precision + recall
    f1 = np.where(total > 0, 2 * precision * recall / np.where(total > 0, total, 1.0), 0.0)
    clean = (fp == 0) & (tp > 0)
    return PRResult(
        precision=precision,
        recall=recall,
        thresholds=thresholds,
        max_f1=float(f1.max()) if len(f1) else 0.0,
        recall_at_100_precision=float(recall[clean].max()) if clean.any() else 0.0,
        recall_at=_recall_at(correct, positive, neighbours.db_sizes[valid]),
        num_queries=int(valid.sum()),
        num_revisits=int(positive.sum()),
    )


def _match_correct(neighbours: Neighbours, db_pos: np.ndarray, q_pos: np.ndarray, d_pos: float):
    idx = neighbours.indices
    if len(db_pos) == 0:
        return np.zeros(idx.shape, bool)
    safe = np.where(idx >= 0, idx, 0)
    diff = db_pos[safe] - q_pos[:, None, :]
    return (idx >= 0) & (np.einsum("qkd,qkd->qk", diff, diff) <= d_pos * d_pos)


def _num_neighbours(db_size: int) -> int:
    return max(max(RECALL_KS), math.ceil(db_size / 100.0) + 1)


def loop_closure_pr(
    descriptors,
    positions,
    d_pos: float = 5.0,
    min_gap: int = 50,
    neighbours: Neighbours | None = None,
) -> PRResult:
    """`loop` protocol on one sequence.

    Args:
      descriptors: `[N, D]` in time order (Euclidean distance); may be None when
        `neighbours` (e.g. from Scan Context) is given.
      positions: `[N, 2|3]` metres.
      neighbours: precomputed top-K search with Q = N (see search.loop_top_k).
    """
    pos = _positions(positions)
    if neighbours is None:
        neighbours = loop_top_k(descriptors, _num_neighbours(len(pos)), min_gap)
    if len(neighbours) != len(pos):
        raise ValueError(f"loop protocol: {len(neighbours)} search rows for {len(pos)} positions")
    correct = _match_correct(neighbours, pos, pos, d_pos)
    return summarise(neighbours, correct, loop_revisits(pos, d_pos, min_gap))


def split_pr(
    db_desc,
    db_pos,
    q_desc,
    q_pos,
    d_pos: float = 5.0,
    neighbours: Neighbours | None = None,
    backend: str = "numpy",
) -> PRResult:
    """`split` protocol: every query searched against the fixed database.

    Args:
      db_desc, q_desc: `[M, D]`, `[Q, D]` (may be None when `neighbours` is given).
      db_pos, q_pos: `[M, 2|3]`, `[Q, 2|3]` metres.
      neighbours: precomputed top-K search of the queries in the database.
      backend: search backend for search.top_k ("numpy", "faiss", "auto").
    """
    db_pos = _positions(db_pos)
    q_pos = _positions(q_pos)
    if neighbours is None:
        neighbours = top_k(db_desc, q_desc, _num_neighbours(len(db_pos)), backend)
    if len(neighbours) != len(q_pos):
        raise ValueError(f"split protocol: {len(neighbours)} search rows for {len(q_pos)} queries")
    correct = _match_correct(neighbours, db_pos, q_pos, d_pos)
    return summarise(neighbours, correct, split_positives(db_pos, q_pos, d_pos))
