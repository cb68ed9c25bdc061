"""The loop detector's answer for its newest frames: the best earlier candidate by descriptor
distance (the sequence mean when sequence_length > 1), then, when verifying, the registered
candidate of lowest verified distance (verify.loop_distance: fitness and registered
translation; candidates registered in the descriptor's order until one reaches the
detector's stop_fitness)."""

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
    query = query_index = len(detector) - detector.sequence_length
    if query - detector.min_gap < 0:
        return None
    scores = candidate_distances(detector, query)
    if detector.verify_top_k <= 0:
        best = int(np.argmin(scores))
        if detector.threshold is not None and scores[best] > detector.threshold:
            return None
        return Loop(query, best, float(scores[best]))
    from lcpr_jax.evaluation import verify
    from lcpr_jax.evaluation.verified_search import (
        PreparedFrames,
        accepted_distances,
        register_candidates,
    )

    if detector._prepared is None:
        # Each frame prepared once (verify.prepare) while it stays among the last 64 used.
        detector._prepared = PreparedFrames(_ScanList(detector._scans), detector.voxel, 64)
    frames = detector._prepared
    cands = [int(c) for c in np.argsort(scores, kind="stable")[: detector.verify_top_k]]
    query = frames[query]
    results = register_candidates(
        query,
        [frames[c] for c in cands],
        detector.min_fitness,
        detector.stop_fitness,
        detector.max_sc_distance,
        detector.min_constraint,
    )
    accepted = accepted_distances(results, detector.min_fitness, detector.translation_weight)
    if not accepted:
        return None
    best = min(accepted, key=accepted.__getitem__)  # ties: the descriptor's order
    match, result = cands[best], results[best]
    info = verify.information_matrix(query, frames[match], result.T_candidate_query)
    return Loop(
        query_index,
        match,
        float(scores[match]),
        result.fitness,
        result.T_candidate_query,
        info,
    )


class _ScanList:
    """The detector's downsampled scans as PreparedFrames' index (rows: frames)."""

    def __init__(self, scans: list):
        self.scans = scans

    def scan(self, row: int) -> np.ndarray:
        return self.scans[row]
