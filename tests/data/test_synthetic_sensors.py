"""The real sensors, the hilly ground, wandering revisits and street life of the world."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from lcpr_jax.data.synthetic import generate, plan_route
from lcpr_jax.data.synthetic import meshes as m
from lcpr_jax.data.synthetic.camera_effects import develop, pass_look
from lcpr_jax.data.synthetic.generator import lidar_poses
from lcpr_jax.data.synthetic.lidar import REAL_AZIMUTH_STEPS, hdl64_elevations
from lcpr_jax.data.synthetic.presets import CONDITIONS
from lcpr_jax.data.synthetic.routes import MAX_DRIFT
from lcpr_jax.data.synthetic.scene import build_world
from lcpr_jax.data.synthetic.sensors import LidarSpec, RayScene, scan
from lcpr_jax.data.synthetic.terrain import CURB_HEIGHT, street_profile
from lcpr_jax.errors import ConfigError

NOT_A_TOWN = SimpleNamespace(kind="test")  # no road markings to look up


def _wall_scene(x=10.0):
    """A wall across the x axis at `x` metres, 40 m wide and 10 m tall, nothing else."""
    b = m.MeshBuilder()
    m.add_box(b, (x + 0.5, 0.0), (1.0, 40.0), -3.0, 7.0, 0.0, m.WALL, (0.6, 0.6, 0.6))
    return RayScene([b.build()], nthreads=1)


def test_hdl64_beams_are_two_blocks():
    el = hdl64_elevations()
    assert el.shape == (64,) and np.all(np.diff(el) < 0)
    assert el[0] == pytest.approx(2.0, abs=0.15) and el[-1] == pytest.approx(-24.33, abs=0.15)
    upper, lower = np.median(-np.diff(el[:32])), np.median(-np.diff(el[32:]))
    assert upper == pytest.approx(1 / 3, abs=0.03) and lower == pytest.approx(0.5, abs=0.03)


def test_sweep_motion_skews_a_wall_and_ideal_does_not():
    scene, pose = _wall_scene(), np.eye(4)
    spec = LidarSpec.for_sensor("real")
    d = spec.directions()
    rng = np.random.default_rng(0)
    moving = scan(scene, NOT_A_TOWN, pose, spec, d, rng, (np.array([0.8, 0.0, 0.0]), 0.0))
    # The sweep starts at azimuth 0 (left of the wall's centre) half a sweep early, 0.4 m
    # back, and ends just right of it 0.4 m ahead: the wall is reported 0.8 m skewed.
    centre = np.abs(moving[:, 1]) < 3.0
    left = np.median(moving[centre & (moving[:, 1] > 0), 0])
    right = np.median(moving[centre & (moving[:, 1] < 0), 0])
    assert left - right == pytest.approx(0.8, abs=0.1)
    ideal = LidarSpec.for_sensor("ideal")
    still = scan(scene, NOT_A_TOWN, pose, ideal, ideal.directions(), rng)
    assert np.abs(still[np.abs(still[:, 1]) < 3.0, 0] - 10.0).max() < 0.12
    # Real intensities are KITTI's two-decimal values; noise spreads the wall's ranges.
    assert np.allclose(moving[:, 3] * 100, np.round(moving[:, 3] * 100), atol=1e-3)
    assert 0.0 <= moving[:, 3].min() and moving[:, 3].max() < 1.0
    standing = scan(scene, NOT_A_TOWN, pose, spec, d, rng)
    spread = standing[np.abs(standing[:, 1]) < 0.5, 0]
    assert 0.01 < spread.std() < 0.1


def test_camera_looks_differ_between_passes_and_corners_are_darker():
    looks = [pass_look(3, k) for k in range(3)]
    assert len({(lk.exposure, lk.white_balance) for lk in looks}) == 3
    grey = np.full((94 * 310, 3), 0.4, np.float32)
    image = develop(grey, (94, 310), looks[0], np.random.default_rng(0)).astype(float)
    assert image[:10, :10].mean() < image[40:54, 145:165].mean() - 5  # vignetting
    again = develop(grey, (94, 310), looks[0], np.random.default_rng(0))
    assert np.array_equal(image.astype(np.uint8), again)
    assert image[40:54, 145:165].std() > 1.0  # sensor noise


def test_ground_has_hills_camber_and_curbs():
    assert street_profile(np.array([0.0]))[0] == 0.0
    gutter, sidewalk = street_profile(np.array([8.2, 9.0]), kerb=8.5)
    # The curb (15 cm) less the last 0.3 m of camber below it.
    assert gutter < 0 and sidewalk - gutter == pytest.approx(CURB_HEIGHT - 0.006, abs=0.002)
    route = plan_route("urban-loop", 4, 400)
    poses = lidar_poses(route)
    assert np.ptp(poses[:, 2, 3]) > 0.5  # the route climbs and descends
    pitch = np.degrees(np.arcsin(-poses[:, 2, 0]))
    assert 0.3 < np.abs(pitch).max() < 8.0
    world = build_world("urban", 4, route, grid=True)
    under = world.ground_height(route.positions) + 1.73
    np.testing.assert_allclose(poses[:, 2, 3], under, atol=0.05)  # camber: a few cm
    assert plan_route("waterway", 4, 10).terrain.height(route.positions[:5]).max() == 0.0


def test_revisits_wander_in_the_lane_and_change_speed():
    route = plan_route("urban-loop", 6, 400)
    first, second = route.lateral[route.pass_index == 0], route.lateral[route.pass_index == 1]
    # The second pass may also change lane (one lane width toward the street centre).
    for lateral, most in ((first, MAX_DRIFT), (second, MAX_DRIFT + 3.0)):
        drift = lateral - 1.75
        assert np.abs(drift).max() <= most + 1e-9 and drift.std() > 0.2
    steps = [
        np.median(np.linalg.norm(np.diff(route.positions[route.pass_index == k], axis=0), axis=1))
        for k in (0, 1)
    ]
    assert abs(steps[1] / steps[0] - 1) > 0.01  # another speed on the second pass
    assert not np.allclose(first[:50], second[:50])


def test_street_life_differs_between_passes():
    route = plan_route("urban-loop", 2, 200)
    world = build_world("urban", 2, route, grid=True)
    cond = CONDITIONS["summer-noon"]
    a, b = world.dynamic(cond, 0), world.dynamic(cond, 1)
    assert a.num_triangles != b.num_triangles or not np.array_equal(a.vertices, b.vertices)
    again = world.dynamic(cond, 0)
    assert np.array_equal(a.vertices, again.vertices)
    # Hedges are part of the town: foliage boxes (12 triangles) on both passes.
    assert (a.material == m.FOLIAGE).sum() > 1000


def test_ideal_and_real_files(tmp_path):
    small = dict(image_size=(94, 310), progress=False, contact_sheet=False)
    generate(tmp_path / "ideal", "00", "urban-loop", 0, 1, sensor="ideal", **small)
    generate(tmp_path / "real", "00", "urban-loop", 0, 1, **small)
    made = {
        k: json.loads((tmp_path / k / "sequences/00/synthetic.json").read_text())
        for k in ("ideal", "real")
    }
    assert made["ideal"]["sensor"] == "ideal" and made["ideal"]["azimuth_steps"] == 1024
    assert made["real"]["sensor"] == "real" and made["real"]["azimuth_steps"] == REAL_AZIMUTH_STEPS
    counts = {
        k: np.fromfile(tmp_path / k / "sequences/00/velodyne/000000.bin", np.float32).size // 4
        for k in made
    }
    assert counts["ideal"] <= 64 * 1024 and 85_000 < counts["real"] < 64 * REAL_AZIMUTH_STEPS
    with pytest.raises(ConfigError, match="sensor"):
        generate(tmp_path / "bad", "00", "urban-loop", 0, 1, sensor="perfect", **small)


def test_rain_brings_droplets_and_streaks():
    scene, pose = _wall_scene(), np.eye(4)
    spec = LidarSpec.for_sensor("real")
    d = spec.directions()
    dry = scan(scene, NOT_A_TOWN, pose, spec, d, np.random.default_rng(1))
    wet = scan(scene, NOT_A_TOWN, pose, spec, d, np.random.default_rng(1), rain=1.0)
    near = [int((np.linalg.norm(p[:, :3], axis=1) < 6.0).sum()) for p in (dry, wet)]
    assert near[0] == 0 and near[1] > 100  # the wall is 10 m out; droplets are nearer
    assert CONDITIONS["dusk-rain"].rain > 0 and CONDITIONS["dusk-rain"].visibility < 350
    grey = np.full((94 * 310, 3), 0.3, np.float32)
    look = pass_look(0, 0)
    plain = develop(grey, (94, 310), look, np.random.default_rng(0)).astype(float)
    rainy = develop(grey, (94, 310), look, np.random.default_rng(0), rain=1.0).astype(float)
    assert rainy.mean() > plain.mean() + 0.5  # bright streaks
