"""Town layouts, night and fog, winter content, turns and lane changes of the world."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from lcpr_jax.data.synthetic import generate, plan_route
from lcpr_jax.data.synthetic import meshes as m
from lcpr_jax.data.synthetic.layout import LAYOUTS, get_layout
from lcpr_jax.data.synthetic.presets import CONDITIONS
from lcpr_jax.data.synthetic.routes import (
    Polyline,
    _lane_changes,
    _rounded_rectangle,
    corner_speed,
)
from lcpr_jax.data.synthetic.scene import LAMP_HEIGHT, build_world
from lcpr_jax.data.synthetic.sensors import LidarSpec, RayScene, scan
from lcpr_jax.data.synthetic.street_life import KEEP_CLEAR, SNOW_COLOUR, _clear_of_route
from lcpr_jax.errors import ConfigError

TINY = dict(azimuth_steps=256, image_size=(47, 155), progress=False, contact_sheet=False)


def _files(root, kind):
    folder = root / "sequences" / "00" / kind
    return [p.read_bytes() for p in sorted(folder.iterdir())]


@pytest.mark.parametrize("preset", ["urban-night", "urban-fog", "suburban-loop"])
def test_new_presets_same_arguments_same_bytes(tmp_path, preset):
    for run in ("a", "b"):
        generate(tmp_path / run, "00", preset, 3, 2, **TINY)
    for kind in ("velodyne", "image_2"):
        assert _files(tmp_path / "a", kind) == _files(tmp_path / "b", kind)


def test_night_is_dark_but_lit_and_fog_fades_the_far_lidar(tmp_path):
    generate(tmp_path / "night", "00", "urban-night", 3, 2, **TINY)
    generate(tmp_path / "fog", "00", "urban-fog", 3, 2, **TINY)
    images = [
        cv2.imread(str(tmp_path / "night/sequences/00/image_2" / f"{i:06d}.png")) for i in (0, 1)
    ]
    assert images[1].mean() < 0.6 * images[0].mean()  # the night pass (frame 1) is darker
    assert images[1].max() > 150  # ... but headlights and street lamps light something

    def far(path):
        points = np.fromfile(path, np.float32).reshape(-1, 4)
        return np.mean(np.linalg.norm(points[:, :3], axis=1) > 25.0), len(points)

    scans = tmp_path / "fog/sequences/00/velodyne"
    (clear, _), (foggy, _) = [far(scans / f"{i:06d}.bin") for i in (0, 1)]
    assert foggy < 0.5 * clear


def test_street_lamps_and_headlights_add_light():
    route = plan_route("urban-night", 3, 40)
    world = build_world("urban", 3, route, grid=True)
    assert len(world.lamps) > 4
    np.testing.assert_allclose(
        world.lamps[:, 2] - world.ground_height(world.lamps[:, :2]), LAMP_HEIGHT, atol=1e-4
    )
    from lcpr_jax.data.synthetic.shading import artificial_light

    lamp = world.lamps[0]
    below = np.array([[lamp[0], lamp[1], lamp[2] - 6.7]], np.float32)
    up = np.array([[0.0, 0.0, 1.0]], np.float32)
    night, noon = CONDITIONS["night"], CONDITIONS["summer-noon"]
    assert artificial_light(world, night, below, up).sum() > 0.3
    assert artificial_light(world, noon, below, up).sum() == 0.0
    # A wall 10 m ahead of the headlights is lit, one beside the car is not.
    ahead = np.array([[10.0, 0.0, 0.0], [0.0, 10.0, 0.0]], np.float32)
    facing = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]], np.float32)
    lit = artificial_light(SimpleNamespace(lamps=None), night, ahead, facing, (0, 0, 0), (1, 0, 0))
    assert lit[0].sum() > 0.5 and lit[1].sum() < 1e-3


def test_fog_lidar_loses_far_returns_and_sees_backscatter():
    b = m.MeshBuilder()
    for x in (10.0, 45.0):  # a near wall left, a far wall right
        y = 20.0 if x < 20 else -20.0
        m.add_box(b, (x, y), (1.0, 30.0), -3.0, 7.0, 0.0, m.WALL, (0.6, 0.6, 0.6))
    scene = RayScene([b.build()], nthreads=1)
    spec = LidarSpec.for_sensor("real")
    d = spec.directions()
    world = SimpleNamespace(kind="test")
    clear = scan(scene, world, np.eye(4), spec, d, np.random.default_rng(0))
    foggy = scan(scene, world, np.eye(4), spec, d, np.random.default_rng(0), fog=1.0)
    r = [np.linalg.norm(p[:, :3], axis=1) for p in (clear, foggy)]
    assert (r[1] > 40).sum() < 0.2 * (r[0] > 40).sum()
    assert (r[0] < 9).sum() == 0 and (r[1] < 9).sum() > 50


def test_layouts_change_the_street_and_bad_names_are_refused(tmp_path):
    assert get_layout("residential").street.kerb < get_layout("arterial").street.kerb
    for name, layout in LAYOUTS.items():
        route = plan_route("urban-loop", 5, 60, layout=name)
        world = build_world("urban", 5, route, grid=True, layout=name)
        dist = world.roads.query(world.parking[:, :2])[0]
        # (Organic streets curve: a slot's nearest point may lie on the next piece.)
        atol = 1e-6 if layout.plan == "grid" else 0.2
        np.testing.assert_allclose(dist, layout.street.parking, atol=atol)
        assert route.terrain.kerb == layout.street.kerb
    with pytest.raises(ConfigError, match="layout 'maze'"):
        generate(tmp_path, "00", "urban-loop", 0, 1, layout="maze", **TINY)


def test_winter_has_snow_banks_and_bare_crowns():
    route = plan_route("seasons-winter", 4, 120)
    world = build_world("urban", 4, route, grid=True)
    summer = world.dynamic(CONDITIONS["summer-noon"], 0)
    winter = world.dynamic(CONDITIONS["winter-morning"], 0)
    snow = np.all(np.isclose(winter.colour, SNOW_COLOUR), axis=1) & (winter.material == m.WALL)
    assert snow.sum() > 100 and not np.any(np.all(np.isclose(summer.colour, SNOW_COLOUR), 1))
    assert (winter.material == m.TRUNK).sum() > (summer.material == m.TRUNK).sum() + 100


def test_traffic_keeps_clear_of_the_route_and_the_rig_of_parked_cars():
    route = plan_route("urban-loop", 2, 200)
    world = build_world("urban", 2, route, grid=True)
    on_path = route.positions[::7] + 0.5
    assert not _clear_of_route(world, on_path).any()
    probe = np.random.default_rng(0).uniform(-150, 150, (500, 2)) + route.positions.mean(0)
    nearest = np.linalg.norm(probe[:, None] - route.positions[None], axis=-1).min(1)
    clear = _clear_of_route(world, probe)
    assert clear[nearest > KEEP_CLEAR + 1.5].all() and not clear[nearest < KEEP_CLEAR].any()
    # Parked cars (1.8 m wide) leave room for the rig (1.8 m) however it wanders.
    street = world.street
    assert np.abs(route.lateral).max() <= street.parking - 2.1 + 1e-9


def test_drivers_slow_for_turns_and_later_passes_change_lane():
    loop = Polyline(_rounded_rectangle(0, 0, 120, 80, 9.0), closed=True)
    s = np.linspace(0, loop.length, 400, endpoint=False)
    speed = corner_speed(loop, s)
    assert speed.min() < 0.6 and speed.max() > 0.97
    shift = _lane_changes(np.random.default_rng(0), np.linspace(0, 3000, 2000), 3.0)
    assert shift.max() == pytest.approx(3.0, abs=0.01) and shift.min() == 0.0
    route = plan_route("urban-loop", 2, 400)
    steps = np.linalg.norm(np.diff(route.positions[route.pass_index == 0], axis=0), axis=1)
    assert steps.min() < 0.7 * np.median(steps)


def test_lens_distortion_rays_project_back_through_the_calib(tmp_path):
    from lcpr_jax.data.synthetic.sensors import Camera

    pinhole, lens = Camera((47, 155)), Camera((47, 155), (-0.3, 0.1))
    rays = lens.directions.astype(np.float64)
    pixels = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), lens.k, lens.distortion)[0][:, 0]
    h, w = lens.image_size
    grid = np.stack(np.meshgrid(np.arange(w), np.arange(h)), -1).reshape(-1, 2)
    assert np.abs(pixels - grid).max() < 0.05
    corner = np.degrees(np.arccos(np.clip(np.sum(rays[0] * pinhole.directions[0]), -1, 1)))
    assert corner > 1.0  # barrel distortion: the corner pixel looks further out
    generate(tmp_path, "00", "urban-loop", 0, 1, distortion=(-0.3, 0.1), **TINY)
    lines = (tmp_path / "sequences/00/distortion.txt").read_text().splitlines()
    assert lines[1].startswith("D2:") and float(lines[1].split()[1]) == -0.3
    with pytest.raises(ConfigError, match="lens distortion"):
        generate(tmp_path, "00", "urban-loop", 0, 1, distortion=(5.0,), **TINY)


def test_worlds_of_an_older_version_are_made_again(tmp_path):
    import json

    from lcpr_jax.data.pipeline import _synthetic_complete

    generate(tmp_path, "00", "urban-loop", 0, 1, **TINY)
    assert _synthetic_complete(tmp_path, "00", "urban-loop", 0, 1)
    marker = tmp_path / "sequences/00/synthetic.json"
    made = json.loads(marker.read_text())
    del made["world_version"]
    marker.write_text(json.dumps(made))
    assert not _synthetic_complete(tmp_path, "00", "urban-loop", 0, 1)


def test_cli_refuses_unknown_layouts_and_bad_distortion(tmp_path, capsys):
    from lcpr_jax.data.synthetic.__main__ import main as cli_main

    base = ["--preset", "urban-loop", "--out", str(tmp_path), "--frames", "1"]
    for extra, said in (
        (["--layout", "maze"], "invalid choice: 'maze'"),
        (["--lens-distortion", "a,b"], "--lens-distortion 'a,b'"),
    ):
        with pytest.raises(SystemExit):
            cli_main(base + extra)
        assert said in capsys.readouterr().err
    assert not (tmp_path / "sequences").exists()
