"""Synthetic world: KITTI layout, determinism, revisits, water, route files, the CLI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from lcpr_jax.data.synthetic import PRESETS, generate, plan_route
from lcpr_jax.data.synthetic.__main__ import main as cli_main
from lcpr_jax.data.synthetic.calib import LIDAR_HEIGHT, cam2_in_velo
from lcpr_jax.data.synthetic.generator import lidar_poses
from lcpr_jax.data.synthetic.meshes import FOLIAGE, WATER
from lcpr_jax.data.synthetic.presets import CONDITIONS, get_preset
from lcpr_jax.data.synthetic.routes import read_kitti_poses, route_from_poses
from lcpr_jax.data.synthetic.scene import build_world
from lcpr_jax.data.synthetic.sensors import Camera, LidarSpec, RayScene, rotate
from lcpr_jax.errors import ConfigError, DataError

REPO_ROOT = Path(__file__).resolve().parents[2]
KITTI_POSES_00 = REPO_ROOT / ".." / "shared" / "data" / "kitti" / "poses" / "00.txt"
SMALL = dict(azimuth_steps=256, image_size=(94, 310), progress=False)


def _numbers(line: str) -> np.ndarray:
    return np.array([float(v) for v in line.split()])


@pytest.fixture(scope="module")
def urban(tmp_path_factory) -> Path:
    """Three frames of urban-loop at the default sensor sizes."""
    root = tmp_path_factory.mktemp("urban")
    generate(root, "00", "urban-loop", 0, 3, progress=False)
    return root


def test_kitti_layout_and_record_sizes(urban):
    seq = urban / "sequences" / "00"
    scans = sorted((seq / "velodyne").glob("*.bin"))
    images = sorted((seq / "image_2").glob("*.png"))
    assert [p.name for p in scans] == ["000000.bin", "000001.bin", "000002.bin"]
    assert [p.stem for p in images] == [p.stem for p in scans]
    for scan in scans:
        assert scan.stat().st_size % 16 == 0  # float32 x, y, z, reflectance
        points = np.fromfile(scan, np.float32).reshape(-1, 4)
        assert len(points) > 20000
        assert np.isfinite(points).all()
        assert np.linalg.norm(points[:, :3], axis=1).max() <= 80.5
        assert 0.0 <= points[:, 3].min() and points[:, 3].max() < 1.0
    image = cv2.imread(str(images[0]), cv2.IMREAD_UNCHANGED)
    assert image.shape == (188, 620, 3) and image.dtype == np.uint8
    assert image.std() > 20  # a scene, not a flat colour

    calib = dict(line.split(":", 1) for line in (seq / "calib.txt").read_text().splitlines())
    assert sorted(calib) == ["P0", "P1", "P2", "P3", "Tr"]
    assert all(len(_numbers(v)) == 12 for v in calib.values())
    p2 = _numbers(calib["P2"]).reshape(3, 4)
    assert p2[0, 2] == pytest.approx(620 / 2, rel=0.03)  # principal point near the centre

    times = np.loadtxt(seq / "times.txt")
    assert times.shape == (3,) and times[0] == 0 and np.all(np.diff(times) > 0)
    poses = [_numbers(line) for line in (urban / "poses" / "00.txt").read_text().splitlines()]
    assert len(poses) == 3 and all(len(p) == 12 for p in poses)
    np.testing.assert_allclose(poses[0], np.eye(4)[:3].ravel(), atol=1e-9)


def test_poses_follow_the_route_through_tr(urban):
    """inv(Tr) @ T_cam @ Tr must give the LiDAR motion the scans were taken with."""
    seq = urban / "sequences" / "00"
    tr_line = next(ln for ln in (seq / "calib.txt").read_text().splitlines() if ln[:2] == "Tr")
    tr = np.eye(4)
    tr[:3] = _numbers(tr_line.split(":")[1]).reshape(3, 4)
    cam = np.tile(np.eye(4), (3, 1, 1))
    cam[:, :3] = np.loadtxt(urban / "poses" / "00.txt").reshape(-1, 3, 4)
    velo = np.linalg.inv(tr) @ cam @ tr
    expected = lidar_poses(plan_route("urban-loop", 0, 3))
    expected = np.linalg.inv(expected[0]) @ expected
    np.testing.assert_allclose(velo, expected, atol=1e-4)
    # Points are in the LiDAR frame: the road lies LIDAR_HEIGHT below the sensor.
    points = np.fromfile(seq / "velodyne" / "000000.bin", np.float32).reshape(-1, 4)
    near = points[np.linalg.norm(points[:, :2], axis=1) < 6.0]
    assert np.median(near[:, 2]) == pytest.approx(-LIDAR_HEIGHT, abs=0.1)


def test_calib_matches_the_camera_that_rendered_the_images(urban):
    """LiDAR points projected with calib.txt (P2 @ Tr) land on pixels whose rays, cast from
    the camera that made image_2, hit the scene at the points' depth."""
    seq = urban / "sequences" / "00"
    calib = {
        k: _numbers(v).reshape(3, 4)
        for k, v in (ln.split(":", 1) for ln in (seq / "calib.txt").read_text().splitlines())
    }
    p2, tr = calib["P2"], np.vstack([calib["Tr"], [0, 0, 0, 1]])
    points = np.fromfile(seq / "velodyne" / "000000.bin", np.float32).reshape(-1, 4)[:, :3]
    cam0 = points @ tr[:3, :3].T + tr[:3, 3]
    uvw = cam0 @ p2[:, :3].T + p2[:, 3]
    u, v = uvw[:, 0] / uvw[:, 2], uvw[:, 1] / uvw[:, 2]
    seen = (uvw[:, 2] > 3.0) & (u >= 0) & (u <= 619) & (v >= 0) & (v <= 187)
    assert seen.sum() > 2000
    centre = -np.linalg.solve(p2[:, :3], p2[:, 3])  # camera 2's centre in camera-0 coordinates
    depth = np.linalg.norm(cam0[seen] - centre, axis=1)

    route = plan_route("urban-loop", 0, 3)
    world = build_world("urban", 0, route, grid=True)
    condition = CONDITIONS[get_preset("urban-loop").passes[0].condition]
    scene = RayScene([world.static, world.dynamic(condition, 0)])
    pose = lidar_poses(route)[0] @ cam2_in_velo()
    pixels = np.round(v[seen]).astype(int) * 620 + np.round(u[seen]).astype(int)
    rays = rotate(Camera((188, 620)).directions[pixels], pose[:3, :3])
    t, _, _ = scene.cast(pose[:3, 3], rays)
    assert np.median(np.abs(t - depth) / depth) < 0.02


def test_reads_back_with_the_kitti_reader(urban):
    from lcpr_jax.data.kitti import read_kitti_sequence

    sequence = read_kitti_sequence(urban, "00")
    assert len(sequence) == 3
    route = plan_route("urban-loop", 0, 3)
    # 3-D steps: the rig drives over hills, so the first pose is tilted.
    travelled = np.linalg.norm(np.diff(sequence.positions, axis=0), axis=1)
    expected = np.diff(lidar_poses(route)[:, :3, 3], axis=0)
    np.testing.assert_allclose(travelled, np.linalg.norm(expected, axis=1), atol=1e-4)


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def test_same_arguments_same_bytes_other_seed_other_town(tmp_path):
    for name, workers in (("a", 2), ("b", 1)):  # threads do not change the bytes
        generate(tmp_path / name, "07", "urban-reverse", 5, 3, workers=workers, **SMALL)
    a, b = _files(tmp_path / "a"), _files(tmp_path / "b")
    assert "sequences/07/contact_sheet.png" in a and "poses/07.txt" in a
    assert a.keys() == b.keys() and all(a[k] == b[k] for k in a)
    # Rerunning into the same folder gives the same bytes too.
    generate(tmp_path / "a", "07", "urban-reverse", 5, 3, **SMALL)
    assert _files(tmp_path / "a") == a

    route = plan_route("urban-loop", 0, 200)
    towns = [build_world("urban", seed, route, grid=True).static for seed in (0, 1)]
    assert towns[0].num_triangles != towns[1].num_triangles or not np.array_equal(
        towns[0].vertices, towns[1].vertices
    )


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_routes_revisit_within_5m_after_50_frames(preset):
    route = plan_route(preset, 3, 400)
    pos = route.positions
    steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    # Lanes off the centre differ; organic towns' curves slow the driver more often, so
    # the median step (on the straighter parts) is longer than the mean.
    rel = 0.15 if get_preset(preset).layout == "organic" else 0.1
    assert np.median(steps) == pytest.approx(route.spacing, rel=rel)
    assert 1.0 <= route.spacing <= 2.5
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    later = np.triu(np.ones_like(dist, bool), k=51)
    revisited = (dist < 5.0) & later
    assert revisited.any(axis=0).sum() > 100  # most of the second pass revisits the first
    if preset == "urban-reverse":
        i, j = np.argwhere(revisited)[len(np.argwhere(revisited)) // 2]
        turn = np.angle(np.exp(1j * (route.yaw[j] - route.yaw[i])))
        assert abs(turn) > np.deg2rad(150)  # driven the other way
        # ... in its own lane, the other side of the street: 3.5 m left of the first pass,
        # so the benchmark's reverse column is also a lane offset (Scan Context's polar
        # bins cost more for that offset than for the 180-degree turn).
        first, second = pos[route.pass_index == 0], pos[route.pass_index == 1]
        nearest = np.linalg.norm(second[:, None] - first[None], axis=-1).argmin(axis=1)
        yaw = route.yaw[route.pass_index == 0][nearest]
        left = np.stack([-np.sin(yaw), np.cos(yaw)], axis=1)
        side = np.einsum("nd,nd->n", second - first[nearest], left)
        # (Each pass also wanders up to 1.5 m within its lane, so the median moves a little.)
        assert np.median(side) == pytest.approx(3.5, abs=1.0)
    if preset == "urban-offset":
        first, second = pos[route.pass_index == 0], pos[route.pass_index == 1]
        gap = np.linalg.norm(second[:, None] - first[None], axis=-1).min(axis=1)
        assert np.median(gap) == pytest.approx(3.5, abs=1.0)  # the other lane, wandering


def test_seasons_share_the_town_but_not_the_foliage():
    route = plan_route("seasons-summer", 4, 120)
    np.testing.assert_array_equal(route.positions, plan_route("seasons-winter", 4, 120).positions)
    world = build_world("urban", 4, route, grid=True)
    summer = world.dynamic(CONDITIONS["summer-noon"], 0)
    winter = world.dynamic(CONDITIONS["winter-morning"], 2)
    foliage = [(w.material == FOLIAGE).sum() for w in (summer, winter)]
    assert foliage[1] < 0.5 * foliage[0]
    assert get_preset("seasons-winter").passes[0].condition.startswith("winter")


def test_waterway_returns_no_points_on_the_water(tmp_path):
    generate(tmp_path, "00", "waterway", 2, 2, **SMALL)
    route = plan_route("waterway", 2, 2)
    world = build_world("waterway", 2, route, grid=True)
    poses = lidar_poses(route)
    hits_near_surface = 0
    for i in range(2):
        points = np.fromfile(tmp_path / f"sequences/00/velodyne/{i:06d}.bin", np.float32)
        world_points = points.reshape(-1, 4)[:, :3] @ poses[i, :3, :3].T + poses[i, :3, 3]
        dist, along = world.roads.query(world_points[:, :2])
        inside = dist < world.canal_half_width(along) - 5.0  # well inside the channel
        hits_near_surface += int((inside & (np.abs(world_points[:, 2]) < 0.3)).sum())
        assert len(points) > 0
    assert hits_near_surface == 0
    # The beams do reach the water: the scene returns water hits that the LiDAR drops.
    scene = RayScene([world.static])
    directions = LidarSpec(azimuth_steps=256).directions()
    _, tri, _ = scene.cast(poses[0, :3, 3], rotate(directions, poses[0, :3, :3]))
    assert (scene.material[tri[tri >= 0]] == WATER).sum() > 500


def test_route_file_is_followed(tmp_path):
    if not KITTI_POSES_00.is_file():
        pytest.skip("../shared/data (real sample files) is not beside this checkout")
    generate(tmp_path, "00", "urban-loop", 0, 3, route_file=KITTI_POSES_00, **SMALL)
    written = np.loadtxt(tmp_path / "poses" / "00.txt").reshape(-1, 3, 4)
    source = read_kitti_poses(KITTI_POSES_00)
    # Camera frame: x right, z forward span the ground; each written pose lies on the route.
    for pose in written:
        gap = np.linalg.norm(source[:, [0, 2], 3] - pose[[0, 2], 3], axis=1).min()
        assert gap < 0.05
    steps = np.linalg.norm(np.diff(written[:, [0, 2], 3], axis=0), axis=1)
    assert np.all(steps >= 1.0)
    long_route = route_from_poses(source, 300)
    assert len(long_route.positions) == 300 and long_route.spacing >= 1.0


def test_bad_arguments_raise_one_sentence_errors(tmp_path):
    with pytest.raises(ConfigError, match="urban-loop"):
        generate(tmp_path, "00", "no-such-preset", 0, 3)
    bad = tmp_path / "bad.txt"
    bad.write_text("1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(DataError, match="12 numbers"):
        generate(tmp_path, "00", "urban-loop", 0, 3, route_file=bad)
    real = tmp_path / "kitti" / "sequences" / "00" / "velodyne"
    real.mkdir(parents=True)
    (real / "000000.bin").write_bytes(b"")
    with pytest.raises(DataError, match="refusing to overwrite"):
        generate(tmp_path / "kitti", "00", "urban-loop", 0, 3)
    assert (real / "000000.bin").exists()


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--seed", "-1"], "synthetic seed -1 (--seed): expected an integer >= 0"),
        (["--azimuth-steps", "-1"], "synthetic azimuth_steps -1 (--azimuth-steps): expected a"),
        (["--azimuth-steps", "0"], "synthetic azimuth_steps 0 (--azimuth-steps): expected a"),
    ],
)
def test_cli_refuses_a_negative_seed_and_azimuth_steps_below_1(tmp_path, capsys, flags, message):
    """Were a traceback from numpy's seeding and the ray set-up; 0 columns silently meant
    the default, which --help does not say."""
    out = tmp_path / "out"
    args = ["--preset", "urban-loop", "--out", str(out), "--frames", "2", "--no-progress"]
    assert cli_main([*args, *flags]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {message}") and len(err.splitlines()) == 1
    assert not out.exists()


def test_route_file_with_a_nan_names_its_line(tmp_path, capsys):
    """A NaN pose was dropped without a word (its frame fell out of the route)."""
    rows = [np.c_[np.eye(3), [0.0, 0.0, 2.0 * i]].reshape(-1) for i in range(6)]
    rows[3][3] = np.nan
    route = tmp_path / "route.txt"
    route.write_text("".join(" ".join(f"{v:.6e}" for v in row) + "\n" for row in rows))
    with pytest.raises(DataError, match=r"route file .*route\.txt: line 4 has NaN or inf"):
        read_kitti_poses(route)
    out = tmp_path / "out"
    args = ["--preset", "urban-loop", "--out", str(out), "--frames", "2", "--no-progress"]
    assert cli_main([*args, "--route", str(route)]) == 2
    err = capsys.readouterr().err
    assert err == f"error: route file {route}: line 4 has NaN or inf in its pose, expected finite\n"
    assert not out.exists()
    rows[3][3] = 0.0
    route.write_text("".join(" ".join(f"{v:.6e}" for v in row) + "\n" for row in rows))
    assert len(read_kitti_poses(route)) == 6


def test_cli_help_and_seasons_writes_two_sequences(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "lcpr_jax.data.synthetic", "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "--preset" in out and "--route" in out
    args = ["--preset", "seasons", "--out", str(tmp_path), "--frames", "1", "--sequence", "05"]
    assert cli_main([*args, "--beams", "16", "--no-progress"]) == 0
    for seq in ("05", "06"):
        assert len(list((tmp_path / "sequences" / seq / "velodyne").glob("*.bin"))) == 1
        assert (tmp_path / "poses" / f"{seq}.txt").is_file()
    scan = np.fromfile(tmp_path / "sequences/05/velodyne/000000.bin", np.float32).reshape(-1, 4)
    elevation = np.degrees(np.arctan2(scan[:, 2], np.linalg.norm(scan[:, :2], axis=1)))
    assert elevation.min() > -16.0 and elevation.max() > 3.0  # VLP-16 field of view, not HDL-64
