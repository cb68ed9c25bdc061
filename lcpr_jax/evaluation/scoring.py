"""Precision-recall of per-sequence descriptors on evaluation sets, by either protocol."""

from __future__ import annotations

import numpy as np

from lcpr_jax.evaluation.plan import EvalSet
from lcpr_jax.retrieval import metrics


def score_sets(descs: dict, caches: dict, sets: list[EvalSet], protocol: str, e) -> dict:
    """{set name: PRResult} for per-sequence descriptors `descs[seq]` (Euclidean)."""
    out = {}
    for s in sets:
        q = np.concatenate([descs[n] for n in s.queries])
        q_pos = np.concatenate([np.asarray(caches[n].positions) for n in s.queries])
        if protocol == "loop":
            out[s.name] = metrics.loop_closure_pr(q, q_pos, e.d_pos, e.min_gap)
        else:
            db = np.concatenate([descs[n] for n in s.database])
            db_pos = np.concatenate([np.asarray(caches[n].positions) for n in s.database])
            out[s.name] = metrics.split_pr(db, db_pos, q, q_pos, e.d_pos, backend="auto")
    return out
