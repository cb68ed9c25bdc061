"""Geometric verification of one loop candidate: register the query scan to the candidate's.

Coarse: the yaw of Scan Context's best column shift (the descriptor's own alignment, no
features to compute). Fine: two rounds of point-to-plane ICP (Open3D) on voxel-downsampled
scans, a wide correspondence distance that pulls in lane offsets of a few metres, then a
tight one. The fitness is the share of query points within `fitness_distance` of the
candidate's after alignment; a wrong place keeps ground and a few walls only (KITTI 00:
0.13-0.19 against 0.59-0.86 for true pairs, see tests/evaluation/test_verify.py).
Open3D is imported inside the functions: the network and training run without it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lcpr_jax.baselines import scan_context as sc

# Accept a candidate when at least this share of query points lies within
# FITNESS_DISTANCE of the candidate scan after ICP. Measured on KITTI 00 at a 0.6 m voxel:
# true pairs 0.59-0.73, places 13 m and more apart 0.13-0.19; 0.4 sits between them.
DEFAULT_FITNESS = 0.4
DEFAULT_VOXEL = 0.6  # metres, the verification cache's grid
FITNESS_DISTANCE = 0.3  # metres
COARSE_DISTANCE = 2.0  # metres: first ICP round (lane offsets, the 6-degree yaw steps)
FINE_DISTANCE = 0.6  # metres: second round
ICP_ITERATIONS = 15


@dataclass(frozen=True)
class Registration:
    """Result of registering a query scan to a candidate scan.

    T_candidate_query: float64 `[4, 4]`, maps query-frame points into the candidate frame.
    fitness: share of query points with a candidate point within FITNESS_DISTANCE.
    inlier_rmse: metres, over those points.
    information: float64 `[6, 6]` (Open3D order: rotation x, y, z then translation x, y, z),
      from the inlier correspondences; what a pose-graph edge weighs the loop with.
    """

    T_candidate_query: np.ndarray
    fitness: float
    inlier_rmse: float
    information: np.ndarray


def yaw_matrix(yaw: float) -> np.ndarray:
    """float64 `[4, 4]` rotation about z by `yaw` radians."""
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.eye(4)
    out[:2, :2] = [[c, -s], [s, c]]
    return out


def initial_yaw(query_xyz, candidate_xyz) -> float:
    """Radians: Scan Context's best column shift, a query azimuth theta being seen at
    theta + yaw in the candidate (the rotation of T_candidate_query)."""
    shift = sc.yaw_shift(sc.describe(query_xyz), sc.describe(candidate_xyz))
    return float(shift * 2.0 * np.pi / sc.NUM_SECTORS)


def _cloud(points, with_normals: bool, voxel: float):
    import open3d as o3d

    pts = np.asarray(points, np.float64)
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(pts[:, :3])
    if with_normals:
        if pts.shape[1] >= 6:
            cloud.normals = o3d.utility.Vector3dVector(pts[:, 3:6])
        else:
            cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(3.0 * voxel, 20))
    return cloud


def register(
    query,
    candidate,
    init: np.ndarray | None = None,
    voxel: float = DEFAULT_VOXEL,
    fitness_distance: float = FITNESS_DISTANCE,
    iterations: int = ICP_ITERATIONS,
) -> Registration:
    """Registers `query` to `candidate`.

    Args:
      query, candidate: `[n, 3]` x, y, z or `[n, 6]` with normals (data/verify_cache.py
        stores them so), metres, sensor frame, already voxel-downsampled at `voxel`.
      init: `[4, 4]` initial T_candidate_query; default the Scan Context yaw.
    """
    import open3d as o3d

    reg = o3d.pipelines.registration
    if init is None:
        init = yaw_matrix(initial_yaw(np.asarray(query)[:, :3], np.asarray(candidate)[:, :3]))
    src = _cloud(query, False, voxel)
    tgt = _cloud(candidate, True, voxel)
    plane = reg.TransformationEstimationPointToPlane()
    stop = reg.ICPConvergenceCriteria(max_iteration=int(iterations))
    T = np.asarray(init, np.float64)
    for distance in (COARSE_DISTANCE, FINE_DISTANCE):
        T = reg.registration_icp(src, tgt, distance, T, plane, stop).transformation
    result = reg.evaluate_registration(src, tgt, fitness_distance, T)
    info = reg.get_information_matrix_from_point_clouds(src, tgt, fitness_distance, T)
    return Registration(
        T_candidate_query=np.array(T, np.float64),
        fitness=float(result.fitness),
        inlier_rmse=float(result.inlier_rmse),
        information=np.array(info, np.float64),
    )


def pose_error(T_estimate, T_truth) -> tuple[float, float]:
    """(translation metres, |yaw| degrees) of `inv(T_truth) @ T_estimate`, both `[4, 4]`."""
    err = np.linalg.inv(np.asarray(T_truth, np.float64)) @ np.asarray(T_estimate, np.float64)
    return float(np.linalg.norm(err[:3, 3])), float(
        abs(np.degrees(np.arctan2(err[1, 0], err[0, 0])))
    )
