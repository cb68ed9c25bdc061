"""Geometric verification: known transforms recovered, wrong places rejected, a real KITTI pair."""

import numpy as np
import pytest

from lcpr_jax.data.verify_cache import downsample_with_normals
from lcpr_jax.evaluation import verify
from tests.evaluation.scenes import seen_from, street_scene


def _pose(x, y, yaw_deg):
    T = verify.yaw_matrix(np.radians(yaw_deg))
    T[:2, 3] = x, y
    return T


@pytest.mark.parametrize(
    "x, y, yaw_deg", [(1.5, -0.8, 20.0), (-3.0, 2.0, -75.0), (0.4, 0.3, 170.0)]
)
def test_recovers_known_transform_between_two_scans_of_one_place(x, y, yaw_deg):
    world = street_scene(0)
    T_world_cand = np.eye(4)
    T_world_query = _pose(x, y, yaw_deg)
    cand = downsample_with_normals(seen_from(world, T_world_cand, seed=1), verify.DEFAULT_VOXEL)
    query = downsample_with_normals(seen_from(world, T_world_query, seed=2), verify.DEFAULT_VOXEL)
    result = verify.register(query, cand)
    t_err, yaw_err = verify.pose_error(result.T_candidate_query, T_world_query)
    assert t_err < 0.1 and yaw_err < 0.5, (t_err, yaw_err)
    assert result.fitness > verify.DEFAULT_FITNESS
    assert result.information.shape == (6, 6)
    assert np.all(np.linalg.eigvalsh(result.information) > 0)


def test_initial_yaw_is_the_rotation_of_T_candidate_query():
    world = street_scene(3)
    cand = seen_from(world, np.eye(4), seed=1)
    query = seen_from(world, _pose(0.0, 0.0, 90.0), seed=2)
    yaw = np.degrees(verify.initial_yaw(query, cand))
    assert abs((yaw - 90.0 + 180.0) % 360.0 - 180.0) <= 6.0  # one Scan Context sector


def test_wrong_candidate_is_rejected():
    query = downsample_with_normals(seen_from(street_scene(0), np.eye(4), 1), verify.DEFAULT_VOXEL)
    other = downsample_with_normals(seen_from(street_scene(7), np.eye(4), 2), verify.DEFAULT_VOXEL)
    assert verify.register(query, other).fitness < verify.DEFAULT_FITNESS


KITTI_00_CALIB = "kitti/object/training/calib/000000.txt"


def test_real_kitti_pair_frames_0_and_1(shared_data):
    """KITTI 00 frames 0 and 1 (0.86 m apart) against the ground-truth poses moved into the
    LiDAR frame as the KITTI reader does (inv(Tr) @ T_cam @ Tr). The samples carry no
    calib.txt of sequence 00; the object benchmark's Tr differs from it by < 0.04 in any
    entry, which moves a 0.86 m translation by under 1 cm."""
    from lcpr_jax.data.poses import camera_to_lidar_poses, read_kitti_calib, read_kitti_poses
    from lcpr_jax.data.scans import read_kitti_bin

    cam = read_kitti_poses(shared_data / "kitti" / "poses" / "00.txt")[:2]
    poses = camera_to_lidar_poses(cam, read_kitti_calib(shared_data / KITTI_00_CALIB)["Tr"])
    truth = np.linalg.inv(poses[0]) @ poses[1]  # T_0_1: frame 1 is the query
    scans = [
        read_kitti_bin(shared_data / "kitti" / "00" / "velodyne" / f"{i:06d}.bin") for i in (0, 1)
    ]
    cand, query = (downsample_with_normals(s, verify.DEFAULT_VOXEL) for s in scans)
    result = verify.register(query, cand)
    t_err, yaw_err = verify.pose_error(result.T_candidate_query, truth)
    # Measured 0.18 m and 0.06 deg, fitness 0.72: the ground truth at the very start of 00
    # and the sweep; frames 94/95 and 198/199 of the samples agree to 2 cm (fitness 0.73-0.78).
    assert t_err < 0.3 and yaw_err < 1.0, (t_err, yaw_err)
    assert result.fitness > verify.DEFAULT_FITNESS
    # A place 100 m away (frame 198) is rejected.
    far = downsample_with_normals(
        read_kitti_bin(shared_data / "kitti" / "00" / "velodyne" / "000198.bin"),
        verify.DEFAULT_VOXEL,
    )
    assert verify.register(far, cand).fitness < verify.DEFAULT_FITNESS


def test_early_rejection_keeps_true_pairs_and_skips_the_rest():
    world = street_scene(0)
    T_query = _pose(1.0, 0.5, 10.0)
    cand = downsample_with_normals(seen_from(world, np.eye(4), 1), verify.DEFAULT_VOXEL)
    query = downsample_with_normals(seen_from(world, T_query, 2), verify.DEFAULT_VOXEL)
    other = downsample_with_normals(seen_from(street_scene(7), np.eye(4), 3), verify.DEFAULT_VOXEL)
    full = verify.register(query, cand)
    fast = verify.register(query, cand, min_fitness=verify.DEFAULT_FITNESS)
    np.testing.assert_allclose(fast.T_candidate_query, full.T_candidate_query, atol=1e-9)
    assert fast.fitness == full.fitness and np.isfinite(fast.information).all()
    wrong = verify.register(query, other, min_fitness=verify.DEFAULT_FITNESS)
    assert wrong.fitness < verify.DEFAULT_FITNESS and np.isnan(wrong.information).all()


def test_prepared_scans_register_as_the_arrays_do():
    world = street_scene(2)
    T_query = _pose(-1.0, 1.5, 35.0)
    cand = downsample_with_normals(seen_from(world, np.eye(4), 1), verify.DEFAULT_VOXEL)
    query = downsample_with_normals(seen_from(world, T_query, 2), verify.DEFAULT_VOXEL)
    arrays = verify.register(query, cand)
    prepared = verify.register(verify.prepare(query), verify.prepare(cand))
    np.testing.assert_allclose(prepared.T_candidate_query, arrays.T_candidate_query, atol=1e-9)
    assert prepared.fitness == arrays.fitness
    np.testing.assert_allclose(prepared.information, arrays.information)
    # The fine round's source: every structure point and a share of the ground.
    p = verify.prepare(query)
    assert len(p.structure.points) < len(p.source.points) < len(p.cloud.points)


def test_an_empty_scan_is_rejected_not_an_error():
    query = downsample_with_normals(seen_from(street_scene(0), np.eye(4), 1), verify.DEFAULT_VOXEL)
    empty = np.zeros((0, 6), np.float32)
    for a, b in ((query, empty), (empty, query)):
        result = verify.register(a, b, min_fitness=verify.DEFAULT_FITNESS)
        assert result.fitness == 0.0 and np.isnan(result.information).all()
