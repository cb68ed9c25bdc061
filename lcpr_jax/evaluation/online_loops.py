"""The loop detector's answer for its newest frames: the best earlier candidate by descriptor
distance (the sequence mean when sequence_length > 1), then, when verifying, the registered
candidate of highest fitness."""

from __future__ import annotations

import numpy as np

from lcpr_jax.evaluation.pose_graph import Loop
from lcpr_jax.evaluation.sequence import diagonal_mean


def candidate_distances(detector, query: int) -> np.ndarray:
    """float64 `[query - min_gap + 1]`: distance of frame `query` to every frame at least
    min_gap older, over the window query .. len(detector) - 1 (one frame when L = 1)."""
    n = len(detector)
    db = detector._db[:n]
    rows = db[query:n]
    # einsum, not `@` (see LoopDetector.search: OpenBLAS thread spinning on a busy machine).
    sq = detector._sq_norms[None, :n] - 2.0 * np.einsum("md,kd->km", db, rows)
    sq += np.einsum("kd,kd->k", rows, rows)[:, None]
    dist = np.sqrt(np.maximum(sq.astype(np.float64), 0.0))
    return diagonal_mean(dist, len(rows))[0, : query - detector.min_gap + 1]


def closure(detector) -> Loop | None:
    """The loop of frame len(detector) - sequence_length, or None (too early, above the
    threshold, or no candidate passing verification)."""
    query = len(detector) - detector.sequence_length
    if query - detector.min_gap < 0:
        return None
    scores = candidate_distances(detector, query)
    if detector.verify_top_k <= 0:
        best = int(np.argmin(scores))
        if detector.threshold is not None and scores[best] > detector.threshold:
            return None
        return Loop(query, best, float(scores[best]))
    from lcpr_jax.evaluation import verify

    best = None
    for cand in np.argsort(scores, kind="stable")[: detector.verify_top_k]:
        result = verify.register(
            detector._scans[query],
            detector._scans[int(cand)],
            voxel=detector.voxel,
            min_fitness=detector.min_fitness,
        )
        if result.fitness >= detector.min_fitness and (
            best is None or result.fitness > best[1].fitness
        ):
            best = (int(cand), result)
    if best is None:
        return None
    match, result = best
    return Loop(
        query,
        match,
        float(scores[match]),
        result.fitness,
        result.T_candidate_query,
        result.information,
    )
