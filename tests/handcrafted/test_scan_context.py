"""Scan Context against a direct port of the authors' per-point, per-shift Python code."""

from pathlib import Path

import numpy as np
import pytest

from lcpr_jax.handcrafted import scan_context as sc
from lcpr_jax.retrieval import metrics

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


def _reference_describe(points, num_ring=20, num_sector=60, max_length=80.0):
    """Per-point loop as in the authors' ptcloud2sc, dropping points beyond max_length."""
    desc = np.zeros((num_ring, num_sector))
    for x, y, z in points[:, :3]:
        r = np.hypot(x, y)
        if r >= max_length:
            continue
        theta = np.degrees(np.arctan2(y, x)) % 360.0
        i = min(int(r // (max_length / num_ring)), num_ring - 1)
        j = min(int(theta // (360.0 / num_sector)), num_sector - 1)
        desc[i, j] = max(desc[i, j], z + 2.0)
    return desc


def _reference_distance(sc1, sc2):
    """The authors' distance_sc: every shift, cosine over columns both non-empty."""
    best = -np.inf
    for shift in range(sc1.shape[1]):
        a = np.roll(sc1, shift, axis=1)
        total, cols = 0.0, 0
        for j in range(sc1.shape[1]):
            ca, cb = a[:, j], sc2[:, j]
            if not ca.any() or not cb.any():
                continue
            total += ca @ cb / (np.linalg.norm(ca) * np.linalg.norm(cb))
            cols += 1
        best = max(best, total / cols if cols else 0.0)
    return 1.0 - best


def _scan(rng, n=4000):
    """A toy street: ground, two walls and a few poles, as seen from the origin."""
    ground = np.c_[rng.uniform(-60, 60, (n, 2)), np.full(n, -1.8)]
    wall = np.c_[rng.uniform(-70, 70, n // 2), np.full(n // 2, 9.0), rng.uniform(-2, 8, n // 2)]
    poles = np.c_[rng.uniform(-50, 50, (n // 4, 2)).round(-1), rng.uniform(-2, 5, n // 4)]
    return np.concatenate([ground, wall, -wall * [1, 1, -1] + [0, 0, 6], poles]).astype(np.float32)


def test_describe_matches_reference_loop():
    pts = _scan(np.random.default_rng(0), 1500)
    desc = sc.describe(pts)
    assert desc.shape == (20, 60) and desc.dtype == np.float32 and desc.min() >= 0
    np.testing.assert_allclose(desc, _reference_describe(pts), rtol=1e-6)
    np.testing.assert_allclose(sc.ring_key(desc), desc.mean(axis=1), rtol=1e-6)


def test_distance_matches_reference_and_finds_yaw():
    rng = np.random.default_rng(1)
    a, b = sc.describe(_scan(rng)), sc.describe(_scan(rng))
    assert sc.distance(a, b) == pytest.approx(_reference_distance(b, a), abs=1e-6)
    rolled = np.roll(a, 7, axis=1)
    assert sc.distance(a, rolled) == pytest.approx(0.0, abs=1e-9)
    assert sc.yaw_shift(a, rolled) == 7  # np.roll(rolled, -7, axis=1) is a again
    assert 0 < sc.distance(a, b) <= 1
    assert sc.distance(a, np.zeros_like(a)) == 1.0


def _street_scans():
    """Scans of a synthetic town street: a function of (frame, sensor yaw change in degrees)."""
    from lcpr_jax.data.synthetic.generator import lidar_poses, plan_route
    from lcpr_jax.data.synthetic.presets import CONDITIONS
    from lcpr_jax.data.synthetic.scene import build_world
    from lcpr_jax.data.synthetic.sensors import LidarSpec, RayScene, scan

    route = plan_route("urban-loop", 5, 60)
    world = build_world("urban", 5, route, grid=True)
    scene = RayScene([world.static, world.dynamic(CONDITIONS["summer-noon"], 0)])
    spec = LidarSpec(azimuth_steps=512)
    poses = lidar_poses(route)

    def at(frame, turn_deg=0.0):
        a = np.deg2rad(turn_deg)
        pose = poses[frame].copy()
        turn = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
        pose[:3, :3] = pose[:3, :3] @ turn  # about the sensor's z: positive turns left
        return scan(scene, world, pose, spec, spec.directions(), np.random.default_rng(0))[:, :3]

    return at


def test_yaw_invariant_on_a_synthetic_street():
    # The reverse column of the cross-scene benchmark relies on this: the same spot seen
    # with the sensor turned (180 degrees, or any yaw) must stay far closer than another spot.
    at = _street_scans()
    points = at(3)
    here = sc.describe(points)
    other = sc.describe(at(23))  # about 40 m further along the street
    far = sc.distance(here, other)
    assert far > 0.5
    # The same points turned by exactly 180 degrees (x, y negated): 30 sectors; only points
    # on a sector edge (rays at azimuth 0 and 180 degrees) may land in the next sector.
    half_turn = sc.describe(points * [-1, -1, 1])
    assert sc.distance(here, half_turn) < 0.02
    assert sc.yaw_shift(here, half_turn) == 30
    key_change = np.linalg.norm(sc.ring_key(half_turn) - sc.ring_key(here))
    assert key_change < 0.1 * np.linalg.norm(sc.ring_key(other) - sc.ring_key(here))
    # Rays cast again from the turned sensor: other samples of the same surfaces.
    flipped = sc.describe(at(3, 180.0))
    assert sc.distance(here, flipped) < 0.02
    assert sc.yaw_shift(here, flipped) == 30
    turned = sc.describe(at(3, 37.0))  # not a whole number of 6-degree sectors
    assert sc.distance(here, turned) < 0.3 * far
    # The sensor turned left by 37 degrees sees the scene 37 degrees (about 6 sectors) right.
    assert sc.yaw_shift(here, turned) == 60 - 6


def test_loop_search_finds_revisit_after_turning():
    rng = np.random.default_rng(2)
    places = [_scan(rng, 1200) for _ in range(5)]
    # Frames 0-4 visit five places; 5-9 revisit them in order, turned by 90 degrees.
    turn = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], np.float32)
    scans = places + [p @ turn.T for p in places]
    descs = sc.describe_many(scans)
    nb = sc.loop_neighbours(descs, min_gap=3, num_candidates=3)
    assert list(nb.indices[5:, 0]) == [0, 1, 2, 3, 4]
    assert (nb.distances[5:, 0] < 0.05).all()
    np.testing.assert_array_equal(nb.distances, np.sort(nb.distances, axis=1))
    pos = np.r_[np.arange(5), np.arange(5)][:, None] * [100.0, 0]
    res = metrics.loop_closure_pr(None, pos, d_pos=5.0, min_gap=3, neighbours=nb)
    assert res.max_f1 == 1.0 and res.num_revisits == 5


def test_split_search_matches_brute_force():
    rng = np.random.default_rng(3)
    db = sc.describe_many([_scan(rng, 800) for _ in range(12)])
    nb = sc.split_neighbours(db, db[[3, 7]], num_candidates=12)
    want = [[sc.distance(q, d) for d in db] for q in db[[3, 7]]]
    np.testing.assert_allclose(nb.distances, np.sort(want, axis=1), atol=1e-9)
    assert list(nb.indices[:, 0]) == [3, 7]


def test_real_kitti_scans_nearby_frames_closer():
    velo = SHARED / "kitti" / "00" / "velodyne"
    if not velo.is_dir():
        pytest.skip("KITTI scans: ../shared/data (real sample files) is not beside this checkout")
    d = {
        f: sc.describe(np.fromfile(velo / f"{f:06d}.bin", np.float32).reshape(-1, 4))
        for f in (0, 1, 15, 198)
    }
    assert sc.distance(d[0], d[1]) < sc.distance(d[0], d[15]) < sc.distance(d[0], d[198]) + 0.1
    assert sc.distance(d[0], d[1]) < 0.2
