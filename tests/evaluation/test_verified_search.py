"""Verified search: accepted candidates reranked by verified distance, rejected queries never loops,
the pose error of accepted true loops, and the PR numbers over the verified score."""

import numpy as np

from lcpr_jax.data.verify_cache import VerifyScans, downsample_with_normals
from lcpr_jax.evaluation import verify
from lcpr_jax.evaluation.verified_search import (
    PreparedFrames,
    ScanIndex,
    pose_errors,
    register_candidates,
    verify_neighbours,
)
from lcpr_jax.retrieval import metrics
from lcpr_jax.retrieval.search import Neighbours
from tests.evaluation.scenes import seen_from, street_scene


def _scans(clouds, poses) -> VerifyScans:
    parts = [downsample_with_normals(c, verify.DEFAULT_VOXEL) for c in clouds]
    offsets = np.concatenate([[0], np.cumsum([len(p) for p in parts])]).astype(np.int64)
    return VerifyScans(np.concatenate(parts), offsets, np.asarray(poses), verify.DEFAULT_VOXEL)


def test_verify_neighbours_reranks_rejects_and_measures_pose_error():
    T_query = verify.yaw_matrix(np.radians(30.0))
    T_query[:2, 3] = 2.0, -1.0
    eye = np.eye(4)
    far = np.eye(4)
    far[0, 3] = 500.0
    # Database: streets 0, 1, 2 (sensor at the origin of each, 100 m apart in the world).
    db_poses = []
    for i in range(3):
        p = np.eye(4)
        p[0, 3] = 100.0 * i
        db_poses.append(p)
    database = _scans([seen_from(street_scene(i), eye, 10 + i) for i in range(3)], db_poses)
    # Query 0 revisits street 0 from T_query; query 1 is a street never seen.
    queries = _scans(
        [seen_from(street_scene(0), T_query, 20), seen_from(street_scene(9), eye, 21)],
        [T_query, far],
    )
    # The descriptor ranked a wrong street first for query 0.
    nb = Neighbours(
        np.array([[1, 0, 2], [0, 1, 2]]), np.array([[0.1, 0.2, 0.3]] * 2), np.array([3, 3])
    )
    out = verify_neighbours(nb, ScanIndex([queries]), ScanIndex([database]), 3, 0.4)
    assert list(out.neighbours.indices[0]) == [0, 1, 2]
    assert 0.0 <= out.neighbours.distances[0, 0] < 0.6 and np.isinf(out.neighbours.distances[0, 1])
    assert np.isinf(out.neighbours.distances[1]).all()  # nothing accepted
    assert list(out.neighbours.indices[1]) == [0, 1, 2]  # order kept
    assert np.isnan(out.transforms[1]).all()
    assert set(out.verify_ms) == {"registration", "reading", "preparing", "cpu"}
    assert np.isfinite(out.information[0]).all() and np.isnan(out.information[1]).all()

    errors = pose_errors(out, ScanIndex([queries]), ScanIndex([database]), np.array([True, False]))
    assert errors["num_loops"] == 1
    assert errors["translation_m"]["median"] < 0.1 and errors["yaw_deg"]["median"] < 0.5

    q_pos = np.array([T_query[:3, 3], far[:3, 3]])
    db_pos = np.array([p[:3, 3] for p in db_poses])
    res = metrics.split_pr(None, db_pos, None, q_pos, 5.0, neighbours=out.neighbours)
    assert res.recall_at_100_precision == 1.0 and res.recall_at["1"] == 1.0
    assert np.isfinite(res.thresholds).all()
    # Without verification the wrong street is the top-1: Recall@1 0.
    assert metrics.split_pr(None, db_pos, None, q_pos, 5.0, neighbours=nb).recall_at["1"] == 0.0


def test_infinite_distance_is_a_loop_at_no_threshold():
    p, r, t, tp, fp = metrics.pr_curve([0.2, np.inf, 0.5], [True, False, True], [True, True, True])
    assert list(t) == [0.2, 0.5]
    assert list(tp) == [1, 2] and list(fp) == [0, 0]
    np.testing.assert_allclose(r, [1 / 3, 2 / 3])


def test_candidates_after_a_confident_one_are_not_registered():
    T_query = verify.yaw_matrix(np.radians(-20.0))
    T_query[:2, 3] = 1.0, 0.5
    eye = np.eye(4)
    db = _scans([seen_from(street_scene(i), eye, 30 + i) for i in (4, 0, 0)], [eye] * 3)
    query = verify.prepare(
        downsample_with_normals(seen_from(street_scene(0), T_query, 40), verify.DEFAULT_VOXEL)
    )
    frames = PreparedFrames(ScanIndex([db]), verify.DEFAULT_VOXEL)
    cands = [frames[i] for i in range(3)]
    stopped = register_candidates(query, cands, verify.DEFAULT_FITNESS, 0.5)
    assert stopped[0].fitness < verify.DEFAULT_FITNESS  # the wrong street, rejected
    assert stopped[1].fitness >= 0.5 and stopped[2] is None
    every = register_candidates(query, cands, verify.DEFAULT_FITNESS, None)
    assert all(r is not None for r in every) and every[2].fitness >= 0.5
    # Frames are read and prepared once: a second look is the same object.
    assert frames[1] is cands[1] and frames.prepare_s > 0.0
    # A frame with a planned number of uses is dropped after the last one.
    planned = PreparedFrames(ScanIndex([db]), verify.DEFAULT_VOXEL, uses={0: 2})
    first = planned[0]
    assert planned[0] is first and planned[0] is not first


def test_scan_context_distance_rejects_before_icp():
    eye = np.eye(4)
    a = verify.prepare(
        downsample_with_normals(seen_from(street_scene(0), eye, 1), verify.DEFAULT_VOXEL)
    )
    b = verify.prepare(
        downsample_with_normals(seen_from(street_scene(7), eye, 2), verify.DEFAULT_VOXEL)
    )
    d = verify.scan_context_distance(a, b)
    cut = verify.register(a, b, max_sc_distance=d - 1e-6)
    assert cut.fitness == 0.0 and np.isnan(cut.information).all()
    kept = verify.register(a, b, max_sc_distance=d + 1e-6)
    assert kept.fitness == verify.register(a, b).fitness
