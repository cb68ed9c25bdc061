"""Geometric verification of one loop candidate: register the query scan to the candidate's.

Coarse: the yaw of Scan Context's best column shift (the descriptor's own alignment, no
features to compute). Fine: point-to-plane ICP (Open3D), first on a grid twice as coarse
with a wide correspondence distance that pulls in lane offsets of a few metres, then on the
voxel-downsampled scans with a tight one. The fitness counts structure only: the share of
the query's non-horizontal points (walls, poles, trees; normal |z| < 0.8) within
`fitness_distance` of the candidate after alignment, because ground matches ground at any
wrong place (the synthetic town: all points 0.42-0.64 on true pairs, 0.14-0.46 on wrong
ones; structure 0.69-0.77 against 0.02-0.13).
Open3D is imported inside the functions: the network and training run without it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lcpr_jax.handcrafted import scan_context as sc
from lcpr_jax.open3d_import import import_open3d

# Accept a candidate when at least this share of the query's structure points lies within
# FITNESS_DISTANCE of the candidate scan after ICP. Measured at a 0.6 m voxel: true pairs
# under a metre apart 0.64-0.78 (KITTI 00) and ~0.7 (synthetic town), 4-5 m apart down to
# 0.31; places > 20 m apart mostly 0.02-0.2 (one look-alike of the demo town at 0.34).
DEFAULT_FITNESS = 0.3
DEFAULT_VOXEL = 0.6  # metres, the verification cache's grid
FITNESS_DISTANCE = 0.3  # metres
COARSE_DISTANCE = 2.0  # metres: first ICP round (lane offsets, the 6-degree yaw steps)
FINE_DISTANCE = 0.6  # metres: second round
ICP_ITERATIONS = 10
HORIZONTAL_NORMAL_Z = 0.8  # |normal z| above this: ground or roof, left out of the fitness


@dataclass(frozen=True)
class Registration:
    """Result of registering a query scan to a candidate scan.

    T_candidate_query: float64 `[4, 4]`, maps query-frame points into the candidate frame.
    fitness: share of the query's structure points (normal |z| <= HORIZONTAL_NORMAL_Z; all
      points when the query has no normals) with a candidate point within FITNESS_DISTANCE.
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
    o3d = import_open3d("geometric verification (registration of scans)")

    pts = np.asarray(points, np.float64)
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(pts[:, :3])
    if with_normals:
        if pts.shape[1] >= 6:
            cloud.normals = o3d.utility.Vector3dVector(pts[:, 3:6])
        else:
            cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(3.0 * voxel, 20))
    return cloud


def _structure(cloud):
    """The points of `cloud` (with normals) that are not horizontal: what the fitness counts."""
    normals = np.asarray(cloud.normals)
    if not len(normals):
        return cloud
    length = np.maximum(np.linalg.norm(normals, axis=1), 1e-12)  # averaged by voxel grids
    keep = np.flatnonzero(np.abs(normals[:, 2]) <= HORIZONTAL_NORMAL_Z * length)
    return cloud.select_by_index(keep) if len(keep) else cloud


def register(
    query,
    candidate,
    init: np.ndarray | None = None,
    voxel: float = DEFAULT_VOXEL,
    fitness_distance: float = FITNESS_DISTANCE,
    iterations: int = ICP_ITERATIONS,
    min_fitness: float | None = None,
) -> Registration:
    """Registers `query` to `candidate`.

    Args:
      query, candidate: `[n, 3]` x, y, z or `[n, 6]` with normals (data/verify_cache.py
        stores them so), metres, sensor frame, already voxel-downsampled at `voxel`.
      init: `[4, 4]` initial T_candidate_query; default the Scan Context yaw.
      min_fitness: when set, a candidate whose structure fitness after the coarse round
        (within one coarse voxel, looser than the final test: true pairs score 0.77-0.88
        there, wrong ones 0.03-0.20 in the synthetic town) is already below it is returned
        without the fine round, with that fitness; and the information matrix (NaN) is
        computed only for accepted candidates. Most candidates are wrong, so this is what
        keeps verification fast.
    """
    o3d = import_open3d("geometric verification (registration of scans)")

    reg = o3d.pipelines.registration
    query = np.asarray(query)
    if init is None:
        init = yaw_matrix(initial_yaw(query[:, :3], np.asarray(candidate)[:, :3]))
    src = _cloud(query, query.shape[1] >= 6, voxel)
    tgt = _cloud(candidate, True, voxel)
    plane = reg.TransformationEstimationPointToPlane()
    stop = reg.ICPConvergenceCriteria(max_iteration=int(iterations))
    # The coarse round on a grid twice as coarse: a quarter of the points, same basin.
    coarse_src, coarse_tgt = src.voxel_down_sample(2 * voxel), tgt.voxel_down_sample(2 * voxel)
    T = np.asarray(init, np.float64)
    T = reg.registration_icp(coarse_src, coarse_tgt, COARSE_DISTANCE, T, plane, stop).transformation
    no_info = np.full((6, 6), np.nan)
    if min_fitness is not None:
        coarse = reg.evaluate_registration(_structure(coarse_src), coarse_tgt, 2 * voxel, T)
        if coarse.fitness < min_fitness:
            return Registration(np.array(T), float(coarse.fitness), float("nan"), no_info)
    T = reg.registration_icp(src, tgt, FINE_DISTANCE, T, plane, stop).transformation
    result = reg.evaluate_registration(_structure(src), tgt, fitness_distance, T)
    if min_fitness is None or result.fitness >= min_fitness:
        info = np.array(reg.get_information_matrix_from_point_clouds(src, tgt, fitness_distance, T))
    else:
        info = no_info
    return Registration(
        T_candidate_query=np.array(T, np.float64),
        fitness=float(result.fitness),
        inlier_rmse=float(result.inlier_rmse),
        information=info,
    )


def pose_error(T_estimate, T_truth) -> tuple[float, float]:
    """(translation metres, |yaw| degrees) of `inv(T_truth) @ T_estimate`, both `[4, 4]`."""
    err = np.linalg.inv(np.asarray(T_truth, np.float64)) @ np.asarray(T_estimate, np.float64)
    return float(np.linalg.norm(err[:3, 3])), float(
        abs(np.degrees(np.arctan2(err[1, 0], err[0, 0])))
    )
