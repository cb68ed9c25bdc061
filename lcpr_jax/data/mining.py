"""Hard-negative mining (PointNetVLAD, MinkLoc): each query's hardest negatives by descriptor.

Given descriptors of every training frame (embedded with the current weights in eval mode),
a query's pool is its `pool_size` nearest frames in descriptor space among those of its
mining group farther than `d_neg` metres; optionally its hardest positive is the one of its
positives farthest in descriptor space. `TupleBatches.set_mined` then draws from the pool.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lcpr_jax.errors import ConfigError, DataError

MINING = ("random", "hard")


@dataclass
class MinedTuples:
    """negatives: int64 `[Q, K]` global frame ids of each query's pool, nearest first, -1 where
    the query has fewer than K negatives; positives: int64 `[Q]` hardest positive (or None)."""

    negatives: np.ndarray
    positives: np.ndarray | None = None

    def to_json(self) -> dict:
        out = {"negatives": self.negatives.tolist()}
        if self.positives is not None:
            out["positives"] = self.positives.tolist()
        return out

    @classmethod
    def from_json(cls, data: dict) -> MinedTuples:
        neg = np.asarray(data["negatives"], np.int64)
        pos = data.get("positives")
        return cls(neg, None if pos is None else np.asarray(pos, np.int64))


def check_mining(data_config) -> str:
    """`data.mining` after checking it and its settings (ConfigError naming the value)."""
    mining = str(data_config.get("mining", "random"))
    if mining not in MINING:
        raise ConfigError(f"data.mining={mining!r}: expected one of {list(MINING)}")
    pool = int(data_config.get("hard_negative_pool", 10))
    if mining == "hard" and pool < 1:
        raise ConfigError(f"data.hard_negative_pool={pool}: expected at least 1 frame")
    frac = float(data_config.get("random_negative_fraction", 0.25))
    if not 0.0 <= frac <= 1.0:
        raise ConfigError(f"data.random_negative_fraction={frac}: expected a value in [0, 1]")
    return mining


def mine_hard(
    index, descriptors: np.ndarray, pool_size: int, hard_positives: bool = False, chunk: int = 512
) -> MinedTuples:
    """Each query's `pool_size` hardest negatives (and hardest positive) of a `TupleIndex`.

    Args:
      index: `lcpr_jax.data.tuples.TupleIndex` (queries, groups, positions, d_neg).
      descriptors: float `[N, D]`, one row per global frame id.
      pool_size: K.
      hard_positives: also pick each query's positive farthest in descriptor space.
      chunk: queries per distance block (memory: chunk x group size).
    Returns:
      MinedTuples; ties in distance go to the smaller frame id (deterministic).
    """
    desc = np.asarray(descriptors, np.float64)
    if desc.ndim != 2 or len(desc) != len(index.positions):
        raise DataError(
            f"descriptors of shape {desc.shape}: expected one row per training frame "
            f"({len(index.positions)})"
        )
    q_total = len(index.queries)
    negatives = np.full((q_total, pool_size), -1, np.int64)
    d2_neg = index.d_neg * index.d_neg
    # Squared distances as |a|^2 + |b|^2 - 2 a.b: one matrix product, where the difference
    # of every pair (`[chunk, group, D]` float64, gigabytes at D = 256) took minutes a refresh.
    squared_norms = np.einsum("ij,ij->i", desc, desc)
    for lo in range(0, q_total, chunk):
        rows = np.arange(lo, min(lo + chunk, q_total))
        # Queries of a chunk may span groups: handle each group's queries together.
        spans = zip(index.group_start[rows], index.group_stop[rows], strict=True)
        for start, stop in sorted(set(spans)):
            sub = rows[(index.group_start[rows] == start) & (index.group_stop[rows] == stop)]
            q = index.queries[sub]
            cand = np.arange(start, stop)
            geo = np.sum(np.square(index.positions[q][:, None] - index.positions[cand][None]), -1)
            dist = (
                squared_norms[q][:, None]
                + squared_norms[cand][None]
                - 2.0 * (desc[q] @ desc[cand].T)
            )
            dist = np.where(geo > d2_neg, dist, np.inf)
            # Stable sort by distance: equal distances keep frame order.
            order = np.argsort(dist, axis=1, kind="stable")[:, :pool_size]
            picked = cand[order]
            far = np.take_along_axis(np.isfinite(dist), order, axis=1)
            negatives[sub, : picked.shape[1]] = np.where(far, picked, -1)
    positives = None
    if hard_positives:
        positives = np.empty(q_total, np.int64)
        for k, q in enumerate(index.queries):
            pos = index.positives[k]
            positives[k] = pos[int(np.argmax(np.sum(np.square(desc[pos] - desc[q]), -1)))]
    return MinedTuples(negatives, positives)
