"""The evaluate rows "+ verification" (eval.verify_top_k > 0) and "+ sequence"
(eval.sequence_length > 1) for the fused descriptor and for Scan Context."""

from __future__ import annotations

import sys

import numpy as np

from lcpr_jax.errors import ConfigError
from lcpr_jax.evaluation import sequence, verify
from lcpr_jax.evaluation.row_names import SCAN_CONTEXT, SEQUENCE, VERIFICATION
from lcpr_jax.evaluation.verified_search import (
    ScanIndex,
    VerifiedResult,
    pose_errors,
    verify_neighbours,
)
from lcpr_jax.retrieval import metrics
from lcpr_jax.retrieval.search import Neighbours, loop_top_k, top_k


def _concat(per_seq: dict, names) -> np.ndarray:
    return np.concatenate([np.asarray(per_seq[n]) for n in names])


def _positions(caches, names) -> np.ndarray:
    return np.concatenate([np.asarray(caches[n].positions, np.float64) for n in names])


def _descriptor_search(descs: dict, s, protocol: str, e) -> Neighbours:
    q = _concat(descs, s.queries)
    if protocol == "loop":
        return loop_top_k(q, metrics._num_neighbours(len(q)), int(e.min_gap))
    db = _concat(descs, s.database)
    return top_k(db, q, metrics._num_neighbours(len(db)), backend="auto")


def _scan_context_search(sc_descs: dict, s, protocol: str, e) -> Neighbours:
    from lcpr_jax.handcrafted import scan_context as sc

    q = _concat(sc_descs, s.queries)
    if protocol == "loop":
        return sc.loop_neighbours(q, int(e.min_gap))
    return sc.split_neighbours(_concat(sc_descs, s.database), q)


def _score(neighbours: Neighbours, caches, s, protocol: str, e):
    q_pos = _positions(caches, s.queries)
    if protocol == "loop":
        return metrics.loop_closure_pr(None, q_pos, e.d_pos, e.min_gap, neighbours=neighbours)
    db_pos = _positions(caches, s.database)
    return metrics.split_pr(None, db_pos, None, q_pos, e.d_pos, neighbours=neighbours)


def _verified(neighbours: Neighbours, caches, scans: dict, s, protocol: str, e) -> VerifiedResult:
    db_names = s.queries if protocol == "loop" else s.database
    queries = ScanIndex([scans[n] for n in s.queries])
    # The loop protocol: one index, so each frame is prepared once (as query and candidate).
    database = queries if protocol == "loop" else ScanIndex([scans[n] for n in db_names])
    out = verify_neighbours(
        neighbours,
        queries,
        database,
        int(e.verify_top_k),
        float(e.verify_fitness),
        float(e.verify_voxel),
        **verify_options(e),
    )
    q_pos, db_pos = _positions(caches, s.queries), _positions(caches, db_names)
    top1 = np.where(out.neighbours.indices[:, 0] >= 0, out.neighbours.indices[:, 0], 0)
    near = np.linalg.norm(db_pos[top1] - q_pos, axis=1) <= e.d_pos
    correct = near & (out.neighbours.indices[:, 0] >= 0)
    has_poses = all(p.has_poses for p in (*queries.parts, *database.parts))
    errors = pose_errors(out, queries, database, correct) if has_poses else {}
    return VerifiedResult.extend(
        _score(out.neighbours, caches, s, protocol, e), errors, out.verify_ms
    )


def verify_options(e) -> dict:
    """stop_fitness, max_sc_distance, translation_weight and min_constraint of
    verify_neighbours from an eval section: a missing key (a run saved before they existed)
    takes verify.py's default; 0 turns stop_fitness, max_sc_distance and min_constraint off
    and ranks by fitness alone."""
    stop = float(e.get("verify_stop_fitness", verify.DEFAULT_STOP_FITNESS) or 0.0)
    max_sc = float(e.get("verify_max_sc_distance", verify.DEFAULT_MAX_SC_DISTANCE or 0.0) or 0.0)
    weight = float(e.get("verify_translation_weight", verify.DEFAULT_TRANSLATION_WEIGHT) or 0.0)
    if weight < 0:
        raise ConfigError(
            f"eval.verify_translation_weight={weight}: expected a weight per metre >= 0"
        )
    min_constraint = float(
        e.get("verify_min_constraint", verify.DEFAULT_MIN_CONSTRAINT or 0.0) or 0.0
    )
    return {
        "min_constraint": min_constraint or None,
        "stop_fitness": stop if stop > 0 else None,
        "max_sc_distance": max_sc or None,
        "translation_weight": weight,
    }


def _sequence(matrix_of, caches, s, protocol: str, e):
    """Scores the search over the diagonal means of matrix_of(query names, database names)."""
    db_names = s.queries if protocol == "loop" else s.database
    dist = sequence.diagonal_mean(matrix_of(s.queries, db_names), int(e.sequence_length))
    k = metrics._num_neighbours(dist.shape[1])
    gap = int(e.min_gap) if protocol == "loop" else None
    return _score(sequence.matrix_neighbours(dist, k, gap), caches, s, protocol, e)


def add_rows(
    scores: dict,
    config,
    caches: dict,
    sets,
    protocol: str,
    descs: dict,
    primary: str,
    scan_context: bool,
    progress: bool = True,
) -> None:
    """Adds "<primary> + verification" / "+ sequence" (and Scan Context's) to `scores`
    ({method: {set name: PRResult}}), per the eval section of `config`.

    descs: {sequence: float32 `[N, D]`} the primary method's descriptors.
    """
    e = config.eval
    verify_k = int(e.get("verify_top_k", 0))
    seq_len = int(e.get("sequence_length", 0))
    sc_descs = None
    if scan_context and (verify_k > 0 or seq_len > 1):
        from lcpr_jax.handcrafted import scan_context as sc

        sc_descs = {n: sc.describe_many(np.asarray(c.points)) for n, c in caches.items()}
    if verify_k > 0:
        from lcpr_jax.data.verify_cache import open_verify_scans

        _say("verification: downsampled scans", progress)
        scans = open_verify_scans(config.data, caches, float(e.verify_voxel), progress)
        _say(f"{primary}{VERIFICATION} (top {verify_k})", progress)
        scores[primary + VERIFICATION] = {
            s.name: _verified(
                _descriptor_search(descs, s, protocol, e), caches, scans, s, protocol, e
            )
            for s in sets
        }
        if sc_descs is not None:
            _say(f"{SCAN_CONTEXT}{VERIFICATION}", progress)
            scores[SCAN_CONTEXT + VERIFICATION] = {
                s.name: _verified(
                    _scan_context_search(sc_descs, s, protocol, e), caches, scans, s, protocol, e
                )
                for s in sets
            }
    if seq_len > 1:

        def descriptor_matrix(q_names, db_names):
            return sequence.descriptor_matrix(_concat(descs, q_names), _concat(descs, db_names))

        scores[primary + SEQUENCE] = {
            s.name: _sequence(descriptor_matrix, caches, s, protocol, e) for s in sets
        }
        if sc_descs is not None:

            def sc_matrix(q_names, db_names):
                return sequence.scan_context_matrix(
                    _concat(sc_descs, q_names), _concat(sc_descs, db_names)
                )

            scores[SCAN_CONTEXT + SEQUENCE] = {
                s.name: _sequence(sc_matrix, caches, s, protocol, e) for s in sets
            }


def _say(message: str, progress: bool) -> None:
    if progress:
        print(message, file=sys.stderr, flush=True)
