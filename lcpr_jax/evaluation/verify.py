"""Geometric verification of one loop candidate: register the query scan to the candidate's.

Coarse: the yaw of Scan Context's best column shift (the descriptor's own alignment, no
features to compute). Fine: point-to-plane ICP (Open3D), first on a grid twice as coarse
with a wide correspondence distance that pulls in lane offsets of a few metres, then on the
voxel-downsampled scans with a tight one (source: the structure points and a quarter of the
ground, 5 iterations from the coarse pose). The fitness counts structure only: the share of
the query's non-horizontal points (walls, poles, trees; normal |z| < 0.8) within
`fitness_distance` of the candidate after alignment, because ground matches ground at any
wrong place (the synthetic town: all points 0.42-0.64 on true pairs, 0.14-0.46 on wrong
ones; structure 0.69-0.77 against 0.02-0.13).
What a frame needs for any pair (clouds, coarse grid, structure points, Scan Context) is
made once by `prepare`; a caller that registers a frame more than once keeps its
PreparedScan (evaluation/verified_search.py PreparedFrames does).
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
# Register a query's candidates in the descriptor's order and stop at the first whose fitness
# reaches this. Demo town 02 (realistic world): true pairs 0.41 / 0.51 / 0.67 (5th / 50th /
# 95th percentile), pairs over 5.7 m apart at most 0.36. 0.4 stopped at the first candidate
# for 96 % of the true pairs but cut Scan Context + verification's recall at 100 % precision
# from 0.980 to 0.956: a neighbour 5-6 m away (a false positive at d_pos = 5 m) reaches 0.4
# before the nearer frame behind it is tried; at 0.5 the rows equal registering all top k.
DEFAULT_STOP_FITNESS = 0.5
# The verified distance of an accepted candidate (what ranks loops and thresholds the PR curve)
# is 1 - fitness + TRANSLATION_WEIGHT * |registered translation| in metres: of two scans that
# fit alike, the one the registration puts nearer is the surer loop. Lane-offset town 12
# (second pass 3.5 m aside): every false loop accepted at weight 0 was a frame 5.0-6.0 m away,
# 15 of 17 registered within 0.1 m of the true pose (fitness 0.31-0.46 against 0.30-0.60 for
# pairs within 5 m); they led 33 of the 101 true ones, so R@100%P stopped at 0.450 (0.589 at
# 0.03). 0.02-0.05 a metre raised LCPR + verification on towns 02 and 12 and left 08, 09 and
# 13 -> 14 as they were (README "Loop closures for a pose graph").
DEFAULT_TRANSLATION_WEIGHT = 0.03  # per metre; 0: rank by fitness alone
# Reject an accepted pair whose weakest horizontal constraint (horizontal_constraint) is
# below this (None: never). Town 02: true loops 0.054 / 0.138 (5th percentile / median); the
# false loops left after the translation weight (ICP slid 2.8-6.6 m along a straight street)
# 0.012-0.028. 0.03 raised LCPR + verification's R@100%P there from 0.728 to 0.782 and
# Scan Context's from 0.891 to 0.901 (lane offset 0.603 -> 0.629) but cut LCPR's Recall@1 on
# 02 from 0.822 to 0.807, so it is off by default (eval.verify_min_constraint).
DEFAULT_MIN_CONSTRAINT = None
# Reject a pair before any ICP when its Scan Context distance is above this (None: never).
DEFAULT_MAX_SC_DISTANCE = None
DEFAULT_VOXEL = 0.6  # metres, the verification cache's grid
FITNESS_DISTANCE = 0.3  # metres
COARSE_DISTANCE = 2.0  # metres: first ICP round (lane offsets, the 6-degree yaw steps)
FINE_DISTANCE = 0.6  # metres: second round
ICP_ITERATIONS = 10  # the coarse round's most
FINE_ITERATIONS = 5  # the fine round starts from the coarse one's pose: a few suffice
CONVERGED = 1e-4  # relative change of fitness and RMSE that ends an ICP round
MIN_POINTS = 10  # a scan with fewer points (on the voxel grid) is rejected unregistered
GROUND_STRIDE = 4  # the fine round's source: all structure points, every 4th other one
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
    constraint: horizontal_constraint of the result (NaN when register was not asked for
      min_constraint).
    """

    T_candidate_query: np.ndarray
    fitness: float
    inlier_rmse: float
    information: np.ndarray
    constraint: float = float("nan")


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


def _structure_index(cloud) -> np.ndarray | None:
    """Indices of the non-horizontal points of `cloud` (what the fitness counts); None when
    it has no normals or no such point (then every point counts)."""
    normals = np.asarray(cloud.normals)
    if not len(normals):
        return None
    length = np.maximum(np.linalg.norm(normals, axis=1), 1e-12)  # averaged by voxel grids
    keep = np.flatnonzero(np.abs(normals[:, 2]) <= HORIZONTAL_NORMAL_Z * length)
    return keep if len(keep) else None


def _structure(cloud):
    """The points of `cloud` (with normals) that are not horizontal: what the fitness counts."""
    keep = _structure_index(cloud)
    return cloud if keep is None else cloud.select_by_index(keep)


@dataclass(frozen=True)
class PreparedScan:
    """What registering a scan needs, made once per frame (prepare) and reused for every pair
    it takes part in: its Scan Context (the initial yaw, the early rejection), Open3D clouds
    on the voxel grid and on the coarse grid, their structure points (the fitness) and the
    fine round's source points (all structure points, every GROUND_STRIDE-th other one).
    """

    scan_context: np.ndarray  # float32 [rings, sectors]
    cloud: object  # open3d PointCloud with normals, the cached voxel grid
    coarse: object  # the same on a grid twice as coarse
    structure: object
    coarse_structure: object
    source: object
    voxel: float

    def __len__(self) -> int:
        return len(self.cloud.points)


def prepare(points, voxel: float = DEFAULT_VOXEL) -> PreparedScan:
    """A PreparedScan of `[n, 6]` (points and normals, as data/verify_cache.py stores them)
    or `[n, 3]` points (normals estimated here) already on the `voxel` grid."""
    points = np.asarray(points)
    cloud = _cloud(points, True, voxel)
    coarse = cloud.voxel_down_sample(2 * voxel)
    keep = _structure_index(cloud)
    if keep is None:
        structure = source = cloud
    else:
        ground = np.setdiff1d(np.arange(len(cloud.points)), keep)
        structure = cloud.select_by_index(keep)
        source = cloud.select_by_index(np.sort(np.r_[keep, ground[::GROUND_STRIDE]]))
    return PreparedScan(
        scan_context=sc.describe(points[:, :3]),
        cloud=cloud,
        coarse=coarse,
        structure=structure,
        coarse_structure=_structure(coarse),
        source=source,
        voxel=float(voxel),
    )


def _prepared(scan, voxel: float) -> PreparedScan:
    return scan if isinstance(scan, PreparedScan) else prepare(scan, voxel)


def scan_context_distance(query: PreparedScan, candidate: PreparedScan) -> float:
    """Scan Context distance in [0, 1] of two prepared scans (min over yaw shifts)."""
    return sc.distance(query.scan_context, candidate.scan_context)


def register(
    query,
    candidate,
    init: np.ndarray | None = None,
    voxel: float = DEFAULT_VOXEL,
    fitness_distance: float = FITNESS_DISTANCE,
    iterations: int = ICP_ITERATIONS,
    min_fitness: float | None = None,
    max_sc_distance: float | None = None,
    information: bool = True,
    min_constraint: float | None = None,
) -> Registration:
    """Registers `query` to `candidate`.

    Args:
      query, candidate: PreparedScan (prepare) or `[n, 3]` x, y, z or `[n, 6]` with normals
        (data/verify_cache.py stores them so), metres, sensor frame, already
        voxel-downsampled at `voxel`; arrays are prepared here, so a caller registering a
        frame more than once prepares it once itself.
      init: `[4, 4]` initial T_candidate_query; default the Scan Context yaw.
      iterations: the coarse round's most ICP iterations (the fine round: FINE_ITERATIONS).
      min_fitness: when set, a candidate whose structure fitness after the coarse round
        (within one coarse voxel, looser than the final test: true pairs score 0.77-0.88
        there, wrong ones 0.03-0.30 in the synthetic towns) is already below it is returned
        without the fine round, with that fitness; and the information matrix (NaN) is
        computed only for accepted candidates. Most candidates are wrong, so this is what
        keeps verification fast.
      max_sc_distance: when set, a pair whose Scan Context distance is above it is rejected
        before any ICP (fitness 0, NaN information).
      information: False leaves the information matrix NaN (see information_matrix).
      min_constraint: when set, a candidate passing min_fitness whose horizontal_constraint
        is below it (ICP free to slide along a straight street) is returned with fitness 0
        (rejected) and its constraint.
    """
    o3d = import_open3d("geometric verification (registration of scans)")

    reg = o3d.pipelines.registration
    src, tgt = _prepared(query, voxel), _prepared(candidate, voxel)
    no_info = np.full((6, 6), np.nan)
    if init is None:
        shift = sc.yaw_shift(src.scan_context, tgt.scan_context)
        init = yaw_matrix(shift * 2.0 * np.pi / sc.NUM_SECTORS)
    T = np.asarray(init, np.float64)
    if len(src) < MIN_POINTS or len(tgt) < MIN_POINTS:  # an empty frame matches nothing
        return Registration(np.array(T), 0.0, float("nan"), no_info)
    if max_sc_distance is not None and scan_context_distance(src, tgt) > max_sc_distance:
        return Registration(np.array(T), 0.0, float("nan"), no_info)
    plane = reg.TransformationEstimationPointToPlane()
    # Both rounds stop once the fitness and RMSE change by under CONVERGED (relative).
    coarse_stop = reg.ICPConvergenceCriteria(CONVERGED, CONVERGED, int(iterations))
    fine_stop = reg.ICPConvergenceCriteria(CONVERGED, CONVERGED, FINE_ITERATIONS)
    # The coarse round on a grid twice as coarse: a third of the points, same basin.
    T = reg.registration_icp(src.coarse, tgt.coarse, COARSE_DISTANCE, T, plane, coarse_stop)
    T = T.transformation
    if min_fitness is not None:
        coarse = reg.evaluate_registration(src.coarse_structure, tgt.coarse, 2 * voxel, T)
        if coarse.fitness < min_fitness:
            return Registration(np.array(T), float(coarse.fitness), float("nan"), no_info)
    T = reg.registration_icp(src.source, tgt.cloud, FINE_DISTANCE, T, plane, fine_stop)
    T = T.transformation
    result = reg.evaluate_registration(src.structure, tgt.cloud, fitness_distance, T)
    accepted = min_fitness is None or result.fitness >= min_fitness
    fitness, constraint = float(result.fitness), float("nan")
    if min_constraint is not None and accepted:
        constraint = horizontal_constraint(src, tgt, T, fitness_distance)
        if constraint < min_constraint:
            fitness, accepted = 0.0, False
    info = no_info
    if information and accepted:
        info = information_matrix(src, tgt, T, fitness_distance)
    return Registration(
        T_candidate_query=np.array(T, np.float64),
        fitness=fitness,
        inlier_rmse=float(result.inlier_rmse),
        information=info,
        constraint=constraint,
    )


def horizontal_constraint(
    query: PreparedScan, candidate: PreparedScan, T, fitness_distance: float = FITNESS_DISTANCE
) -> float:
    """How well the inliers pin the weakest horizontal direction: the smallest eigenvalue of
    sum n_xy n_xy^T over the candidate normals n of the query's structure points within
    `fitness_distance` under T_candidate_query `T`, divided by the number of those structure
    points (at most the fitness; near 0 when all matched surfaces run one way, as the walls
    of a straight street do, so point-to-plane ICP may slide along it)."""
    from scipy.spatial import cKDTree

    T = np.asarray(T, np.float64)
    points = np.asarray(query.structure.points) @ T[:3, :3].T + T[:3, 3]
    if not len(points):
        return 0.0
    dist, idx = cKDTree(np.asarray(candidate.cloud.points)).query(
        points, distance_upper_bound=fitness_distance
    )
    normals = np.asarray(candidate.cloud.normals)[idx[np.isfinite(dist)]][:, :2]
    return float(np.linalg.eigvalsh(normals.T @ normals)[0] / len(points))


def loop_distance(
    fitness: float, T_candidate_query, translation_weight: float = DEFAULT_TRANSLATION_WEIGHT
) -> float:
    """The verified distance of a registered candidate: 1 - fitness plus `translation_weight`
    times the length (metres) of T_candidate_query's translation; lower is a surer loop."""
    T = np.asarray(T_candidate_query, np.float64)
    return float(1.0 - fitness + float(translation_weight) * np.linalg.norm(T[:3, 3]))


def information_matrix(query, candidate, T, fitness_distance: float = FITNESS_DISTANCE):
    """float64 `[6, 6]` (Open3D order) of the correspondences within `fitness_distance` of
    PreparedScans `query` and `candidate` under T_candidate_query `T`."""
    o3d = import_open3d("geometric verification (registration of scans)")

    reg = o3d.pipelines.registration
    T = np.asarray(T, np.float64)
    return np.array(
        reg.get_information_matrix_from_point_clouds(
            query.cloud, candidate.cloud, fitness_distance, T
        )
    )


def pose_error(T_estimate, T_truth) -> tuple[float, float]:
    """(translation metres, |yaw| degrees) of `inv(T_truth) @ T_estimate`, both `[4, 4]`."""
    err = np.linalg.inv(np.asarray(T_truth, np.float64)) @ np.asarray(T_estimate, np.float64)
    return float(np.linalg.norm(err[:3, 3])), float(
        abs(np.degrees(np.arctan2(err[1, 0], err[0, 0])))
    )
