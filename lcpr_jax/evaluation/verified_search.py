"""Verified search: each query's top-k candidates registered (evaluation/verify.py), accepted
ones reranked by their verified distance, and the relative pose error of the accepted true
loops.

The verified distance of a candidate is 1 - fitness + translation_weight * |registered
translation| (verify.loop_distance); a query's is that of its best accepted candidate; a
query with no accepted candidate has distance inf and is a loop at no threshold, so the PR
curve runs over what a pose-graph back end would receive.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from lcpr_jax.evaluation import verify
from lcpr_jax.retrieval.metrics import PRResult
from lcpr_jax.retrieval.search import Neighbours


@dataclass
class VerifiedResult(PRResult):
    """A PRResult with the pose error of accepted true loops and the verification time.

    pose_error: {"num_loops", "translation_m": {"median", "p95"}, "yaw_deg": {...}}, empty
      when the data has no ground-truth poses.
    verify_ms: mean milliseconds a query: {"registration", "reading", "preparing"} (reading
      the cached scans; preparing: clouds and Scan Context, once per frame, verify.prepare),
      wall time, and "cpu": the process CPU time of all three (all threads).
    """

    pose_error: dict = field(default_factory=dict)
    verify_ms: dict = field(default_factory=dict)

    def to_dict(self, curves: bool = False) -> dict:
        out = super().to_dict(curves)
        out["pose_error"] = self.pose_error
        out["verify_ms"] = self.verify_ms
        return out

    @classmethod
    def extend(cls, base: PRResult, pose_error: dict, verify_ms: dict) -> VerifiedResult:
        fields = {k: getattr(base, k) for k in base.__dataclass_fields__}
        return cls(**fields, pose_error=pose_error, verify_ms=verify_ms)


class ScanIndex:
    """Rows of a concatenation of sequences -> their downsampled scans and poses.

    parts: VerifyScans (data/verify_cache.py) of each sequence, in concatenation order.
    """

    def __init__(self, parts):
        self.parts = list(parts)
        sizes = [len(p) for p in self.parts]
        self._starts = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self.poses = np.concatenate([p.poses for p in self.parts]) if self.parts else None

    def __len__(self) -> int:
        return int(self._starts[-1])

    def scan(self, row: int) -> np.ndarray:
        part = int(np.searchsorted(self._starts, row, side="right") - 1)
        return self.parts[part].scan(int(row - self._starts[part]))


@dataclass
class Verified:
    """verify_neighbours' answer for Q queries.

    neighbours: the search reranked: accepted candidates first, by verified distance
      (verify.loop_distance), then the others in their order (distance inf).
    transforms: float64 `[Q, 4, 4]` T_match_query of the new top-1, NaN when not accepted.
    fitness, inlier_rmse: float64 `[Q]` of the new top-1 (NaN when not registered).
    information: float64 `[Q, 6, 6]` of the new top-1 (Open3D order).
    """

    neighbours: Neighbours
    transforms: np.ndarray
    fitness: np.ndarray
    inlier_rmse: np.ndarray
    information: np.ndarray
    verify_ms: dict


class PreparedFrames:
    """PreparedScans (verify.prepare) of a ScanIndex's rows, made on first use, so each frame
    is read and prepared once however many pairs it is in. `uses` ({row: count}, when the
    caller knows its pairs in advance) drops a frame after its last planned use; otherwise,
    and beyond `size` frames kept (about 1 MB a frame at the 0.6 m voxel), the least recently
    used goes. `reading_s` / `prepare_s` add up the time spent reading and preparing."""

    def __init__(self, index, voxel: float, size: int = 512, uses: dict | None = None):
        from collections import OrderedDict

        self.index, self.voxel, self.size = index, float(voxel), int(size)
        self.uses = None if uses is None else dict(uses)
        self._kept = OrderedDict()
        self.reading_s = self.prepare_s = 0.0

    def __getitem__(self, row: int) -> verify.PreparedScan:
        row = int(row)
        prepared = self._kept.pop(row, None)
        if prepared is None:
            t0 = time.perf_counter()
            points = self.index.scan(row)
            t1 = time.perf_counter()
            prepared = verify.prepare(points, self.voxel)
            self.prepare_s += time.perf_counter() - t1
            self.reading_s += t1 - t0
        left = None
        if self.uses is not None and row in self.uses:
            left = self.uses[row] = self.uses[row] - 1
        if left is None or left > 0:
            self._kept[row] = prepared  # most recently used last
            if len(self._kept) > self.size:
                self._kept.popitem(last=False)
        return prepared


def register_candidates(
    query: verify.PreparedScan,
    candidates: list,
    min_fitness: float,
    stop_fitness: float | None = verify.DEFAULT_STOP_FITNESS,
    max_sc_distance: float | None = None,
    min_constraint: float | None = verify.DEFAULT_MIN_CONSTRAINT,
) -> list:
    """Registrations of `query` to each PreparedScan of `candidates` in order (information
    matrices left NaN), stopping after the first whose fitness reaches `stop_fitness` (None:
    register all): the ones after it are None."""
    results = [None] * len(candidates)
    for i, cand in enumerate(candidates):
        results[i] = verify.register(
            query,
            cand,
            voxel=query.voxel,
            min_fitness=min_fitness,
            max_sc_distance=max_sc_distance,
            information=False,
            min_constraint=min_constraint,
        )
        if stop_fitness is not None and results[i].fitness >= stop_fitness:
            break
    return results


def accepted_distances(results, min_fitness: float, translation_weight: float) -> dict:
    """{position in `results`: verify.loop_distance} of the registrations (register_candidates'
    results, None where not registered) that pass `min_fitness`, in the candidates' order."""
    return {
        i: verify.loop_distance(r.fitness, r.T_candidate_query, translation_weight)
        for i, r in enumerate(results)
        if r is not None and r.fitness >= min_fitness
    }


def verify_neighbours(
    neighbours: Neighbours,
    queries: ScanIndex,
    database: ScanIndex,
    top_k: int,
    min_fitness: float,
    voxel: float = verify.DEFAULT_VOXEL,
    stop_fitness: float | None = verify.DEFAULT_STOP_FITNESS,
    max_sc_distance: float | None = None,
    translation_weight: float = verify.DEFAULT_TRANSLATION_WEIGHT,
    min_constraint: float | None = verify.DEFAULT_MIN_CONSTRAINT,
) -> Verified:
    """Registers each query to its first `top_k` candidates (see module docstring), in the
    descriptor's order until one reaches `stop_fitness` (register_candidates), and ranks the
    accepted ones by verify.loop_distance with `translation_weight`; `min_constraint`
    rejects degenerate registrations (verify.register)."""
    q_num, k_all = neighbours.indices.shape
    idx = neighbours.indices.copy()
    dist = np.full(idx.shape, np.inf)
    transforms = np.full((q_num, 4, 4), np.nan)
    fitness = np.full(q_num, np.nan)
    rmse = np.full(q_num, np.nan)
    info = np.full((q_num, 6, 6), np.nan)
    reg_s = 0.0
    cpu0 = time.process_time()
    # Each frame is kept until its last planned use (as query or candidate).
    cand_rows = [
        [int(c) for c in neighbours.indices[q, :top_k] if c >= 0]
        if neighbours.db_sizes[q] > 0
        else []
        for q in range(q_num)
    ]
    db_uses = Counter(c for row in cand_rows for c in row)
    if database is queries:  # one sequence against itself (the loop protocol): one store
        db_uses.update(q for q in range(q_num) if cand_rows[q])
        q_frames = db_frames = PreparedFrames(queries, voxel, uses=db_uses)
    else:
        q_frames = PreparedFrames(queries, voxel, uses={q: 1 for q in range(q_num)})
        db_frames = PreparedFrames(database, voxel, uses=db_uses)
    for q in range(q_num):
        cands = cand_rows[q]
        if not cands:
            continue
        query = q_frames[q]
        scans = [db_frames[c] for c in cands]
        t1 = time.perf_counter()
        results = register_candidates(
            query, scans, min_fitness, stop_fitness, max_sc_distance, min_constraint
        )
        scores = accepted_distances(results, min_fitness, translation_weight)
        # Stable: equal distances keep the descriptor's order.
        accepted = sorted(scores, key=scores.__getitem__)
        rest = [i for i in range(len(cands)) if i not in scores]
        new = [cands[i] for i in accepted + rest]
        idx[q, : len(new)] = new
        dist[q, : len(accepted)] = [scores[i] for i in accepted]
        best = results[(accepted + rest)[0]]
        fitness[q], rmse[q] = best.fitness, best.inlier_rmse
        if accepted:
            transforms[q] = best.T_candidate_query
            info[q] = verify.information_matrix(query, scans[accepted[0]], best.T_candidate_query)
        reg_s += time.perf_counter() - t1
    done = max(int(np.sum(np.isfinite(fitness))), 1)
    read_s = q_frames.reading_s + (0.0 if db_frames is q_frames else db_frames.reading_s)
    prep_s = q_frames.prepare_s + (0.0 if db_frames is q_frames else db_frames.prepare_s)
    timing = {
        "registration": 1e3 * reg_s / done,
        "reading": 1e3 * read_s / done,
        "preparing": 1e3 * prep_s / done,
        # Process CPU time, all threads: what a busy shared machine inflates far less.
        "cpu": 1e3 * (time.process_time() - cpu0) / done,
    }
    return Verified(
        Neighbours(idx, dist, neighbours.db_sizes), transforms, fitness, rmse, info, timing
    )


def pose_errors(verified: Verified, queries: ScanIndex, database: ScanIndex, correct) -> dict:
    """Relative pose error of the accepted true loops (`correct`: bool `[Q]`, the new top-1
    lies within d_pos) against the ground truth inv(P_match) @ P_query; {} without poses."""
    if queries.poses is None or database.poses is None:
        return {}
    accepted = np.isfinite(verified.neighbours.distances[:, 0]) & np.asarray(correct, bool)
    t_err, yaw_err = [], []
    for q in np.flatnonzero(accepted):
        match = int(verified.neighbours.indices[q, 0])
        truth = np.linalg.inv(database.poses[match]) @ queries.poses[q]
        if not np.isfinite(truth).all():
            return {}
        t, y = verify.pose_error(verified.transforms[q], truth)
        t_err.append(t)
        yaw_err.append(y)

    def stats(values):
        if not values:
            return {"median": None, "p95": None}
        return {"median": float(np.median(values)), "p95": float(np.percentile(values, 95))}

    return {"num_loops": len(t_err), "translation_m": stats(t_err), "yaw_deg": stats(yaw_err)}
