"""generate(): one synthetic sequence, from preset and seed to files in the KITTI layout."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from lcpr_jax.data.synthetic import routes, writer
from lcpr_jax.data.synthetic.calib import LIDAR_HEIGHT, cam2_in_velo
from lcpr_jax.data.synthetic.camera_effects import pass_look
from lcpr_jax.data.synthetic.layout import Layout, get_layout
from lcpr_jax.data.synthetic.lidar import SWEEP_SECONDS
from lcpr_jax.data.synthetic.organic import organic_loop
from lcpr_jax.data.synthetic.presets import CONDITIONS, get_preset
from lcpr_jax.data.synthetic.scene import build_world
from lcpr_jax.data.synthetic.sensors import Camera, LidarSpec, RayScene, scan
from lcpr_jax.data.synthetic.sensors import distortion_coefficients as camera_distortion
from lcpr_jax.data.synthetic.terrain import Terrain, street_profile
from lcpr_jax.data.synthetic.terrain import pose_tilt as tilt
from lcpr_jax.errors import ConfigError, DataError

IMAGE_SIZE = (188, 620)  # (H, W): half the KITTI size, same aspect
SPEED = {"urban": 8.0, "waterway": 3.0}  # metres per second, for times.txt
MARKER = "synthetic.json"
# Raised whenever the same arguments would give another world, so the caches of data
# pipelines (data/pipeline.py) make theirs again: 2 the residential layout of issue 14.
WORLD_VERSION = 2
MIN_CANAL_LOOP = 400.0  # metres


def plan_route(
    preset_name: str, seed: int, num_frames: int, route_file=None, layout: str | None = None
) -> routes.Route:
    """Where each frame is taken, without rendering anything (cheap; used by tests too).
    `layout` (a name in layout.LAYOUTS, or a Layout) overrides the preset's town layout."""
    preset = get_preset(preset_name)
    town = layout if isinstance(layout, Layout) else get_layout(layout or preset.layout)
    # Canals stay level (water); towns get hills.
    amplitude = 0.0 if preset.world == "waterway" else town.hills
    hills = Terrain(seed, amplitude=amplitude, kerb=town.street.kerb, camber=town.camber)
    if route_file is not None:
        route = routes.route_from_poses(routes.read_kitti_poses(route_file), num_frames)
        route.terrain = hills
        return route
    per_pass = -(-num_frames // len(preset.passes))
    length = per_pass * routes.TARGET_SPACING
    if preset.world == "waterway":
        # Short sequences get sparser frames rather than a pond too small for a canal.
        centre = routes.canal_loop(seed, max(length, MIN_CANAL_LOOP))
    elif town.plan == "organic":
        centre = organic_loop(seed, length, town.gaps)
    else:
        centre = routes.grid_loop(seed, length, town.gaps)
    route = routes.drive(
        centre,
        preset.passes,
        num_frames,
        seed=seed,
        lane_width=town.street.lane_width,
        # Parked cars and the rig are 1.8 m wide: keep 0.3 m between them.
        max_lateral=None if preset.world == "waterway" else town.street.parking - 2.1,
    )
    route.terrain = hills
    return route


def lidar_poses(route: routes.Route) -> np.ndarray:
    """LiDAR-to-world poses [N, 4, 4] of the route's frames: LIDAR_HEIGHT above the ground
    of `route.terrain` (hills and the street's camber), pitched and rolled with it and with
    the car's suspension; flat and level when the route has no terrain."""
    n = len(route.yaw)
    pitch, roll, ground = np.zeros(n), np.zeros(n), np.zeros(n)
    if route.terrain is not None:
        lateral = route.lateral if route.lateral is not None else np.zeros(n)
        rng = np.random.default_rng([route.terrain.seed, 707])
        pitch, roll = tilt(route.terrain, route.positions, route.yaw, lateral, rng)
        ground = route.terrain.height(route.positions)
        ground = ground + street_profile(np.abs(lateral), route.terrain.kerb, route.terrain.camber)
    cy, sy = np.cos(route.yaw), np.sin(route.yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    poses = np.tile(np.eye(4), (n, 1, 1))
    # R = Rz(yaw) @ Ry(pitch) @ Rx(roll)
    poses[:, 0, :3] = np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], 1)
    poses[:, 1, :3] = np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], 1)
    poses[:, 2, :3] = np.stack([-sp, cp * sr, cp * cr], 1)
    poses[:, :2, 3] = route.positions
    poses[:, 2, 3] = ground + LIDAR_HEIGHT
    return poses


def sweep_motion(route: routes.Route, speed: float) -> np.ndarray:
    """Per frame [N, 4]: the sensor's translation (x, y, z in its own frame) and yaw change
    over one 100 ms sweep, driving at `speed` m/s scaled by the frame's own spacing."""
    n = len(route.yaw)
    out = np.zeros((n, 4))
    if n < 2:
        out[:, 0] = speed * SWEEP_SECONDS
        return out
    step = np.linalg.norm(np.gradient(route.positions, axis=0), axis=1)
    v = speed * step / max(route.spacing, 1e-6)
    out[:, 0] = v * SWEEP_SECONDS
    dyaw = np.angle(np.exp(1j * np.gradient(np.unwrap(route.yaw))))
    out[:, 3] = dyaw / np.maximum(step, 1e-6) * v * SWEEP_SECONDS
    return out


def _check_folder(paths) -> None:
    seq = paths["sequence"]
    if seq.exists() and any(seq.iterdir()) and not (seq / MARKER).is_file():
        raise DataError(
            f"sequence folder {seq} exists without {MARKER}: refusing to overwrite data "
            "that the synthetic generator did not write"
        )


def _prepare_folder(paths, args) -> None:
    marker = paths["sequence"] / MARKER
    # A rerun (maybe with other arguments) starts clean, so the result is byte-identical.
    paths["poses"].unlink(missing_ok=True)
    (paths["sequence"] / "contact_sheet.png").unlink(missing_ok=True)
    (paths["sequence"] / "distortion.txt").unlink(missing_ok=True)
    for sub in ("velodyne", "image_2"):
        shutil.rmtree(paths[sub], ignore_errors=True)
        paths[sub].mkdir(parents=True)
    marker.write_text(json.dumps({**args, "complete": False}, indent=1) + "\n")


def generate(
    root: str | os.PathLike,
    sequence: str,
    preset: str,
    seed: int,
    num_frames: int,
    route_file: str | os.PathLike | None = None,
    *,
    beams: int = 64,
    azimuth_steps: int | None = None,
    image_size=IMAGE_SIZE,
    sensor: str = "real",
    layout: str | None = None,
    facade_recesses: bool | None = None,
    camber: float | None = None,
    hills: float | None = None,
    distortion=None,
    progress: bool = True,
    contact_sheet: bool = True,
    workers: int | None = None,
) -> Path:
    """Writes one synthetic sequence under `root` in the KITTI odometry layout.

    Files: `<root>/sequences/<sequence>/velodyne/%06d.bin` (float32 x, y, z, reflectance,
    LiDAR frame), `image_2/%06d.png` (left colour camera), `calib.txt` (P0-P3, Tr),
    `times.txt`, `contact_sheet.png`, `synthetic.json` (the arguments), and
    `<root>/poses/<sequence>.txt` (camera-0 poses, 12 numbers a line; written last, so its
    presence marks a complete sequence). Same arguments give the same bytes.

    `preset`: a name in presets.PRESETS; `seed`: the world (same seed, same town);
    `route_file`: a KITTI pose file to follow instead of the preset's loop (frames at least
    1 m apart, at most `num_frames`; the preset then only chooses the world and light).
    `sensor` "real" (default) scans and images as a real HDL-64E and colour camera give
    them (lidar.py, camera_effects.py); "ideal" keeps the exact geometry of an even-beam,
    instant LiDAR and a clean camera (`azimuth_steps` default: 2083 real, 1024 ideal).
    `layout` (a name in layout.LAYOUTS: residential, arterial, suburban) overrides the
    preset's town layout. `facade_recesses` True / False gives every house front depth
    (piers, recessed windows and doorways, balconies: facades.py) or flat boxes; None
    (default): the layout's own (on in organic towns only). `camber` (the road's fall from
    crown to gutter, 0.02 = 2 %, 3 % in organic towns) and `hills` (metres, 2.2) override
    the layout's ground likewise. `distortion` (k1, k2[, p1,
    p2, k3], OpenCV's) renders the images through a distorting lens and writes
    `distortion.txt` (K2, D2) beside calib.txt, whose P2 stays the undistorted pinhole;
    None (default): rectified images as KITTI's.
    `workers` frames render at a time (threads; default: up to 4, one a core); the bytes
    do not depend on it. Returns the sequence folder.
    """
    from tqdm import tqdm

    spec = get_preset(preset)
    if int(num_frames) < 1:
        raise ConfigError(f"synthetic num_frames {num_frames}: expected at least 1")
    if int(seed) < 0:  # numpy's generators take no negative seed
        raise ConfigError(f"synthetic seed {seed} (--seed): expected an integer >= 0")
    if not str(sequence) or "/" in str(sequence):
        raise ConfigError(f"synthetic sequence {sequence!r}: expected a folder name such as '00'")
    sequence, seed, num_frames = str(sequence), int(seed), int(num_frames)
    lidar = LidarSpec.for_sensor(sensor, beams, azimuth_steps)  # also checks the sensor
    town = layout or spec.layout
    town_layout = get_layout(town)  # also checks the name
    # Options left at None keep the layout's own and are not recorded (older records stay).
    options = {}
    if facade_recesses is not None:
        options["recesses"] = bool(facade_recesses)
    if camber is not None:
        if not 0.0 <= float(camber) <= 0.08:
            raise ConfigError(f"synthetic camber {camber}: expected a fall of 0 to 0.08 (8 %)")
        options["camber"] = float(camber)
    if hills is not None:
        if not 0.0 <= float(hills) <= 10.0:
            raise ConfigError(f"synthetic hills {hills}: expected 0 to 10 metres")
        options["hills"] = float(hills)
    town_layout = dataclasses.replace(town_layout, **options)
    args = dict(
        preset=preset,
        seed=seed,
        num_frames=num_frames,
        sensor=sensor,
        beams=beams,
        azimuth_steps=lidar.azimuth_steps,
        image_size=list(image_size),
        layout=town,
        world_version=WORLD_VERSION,
        distortion=None if distortion is None else list(camera_distortion(distortion)),
        route_file=None if route_file is None else os.path.basename(route_file),
    )
    names = {"recesses": "facade_recesses", "camber": "camber", "hills": "hills"}
    args.update({names[k]: v for k, v in options.items()})
    paths = writer.sequence_paths(root, sequence)
    _check_folder(paths)
    directions = lidar.directions()  # also checks the beam count
    camera = Camera(image_size, distortion)
    route = plan_route(preset, seed, num_frames, route_file, town_layout)
    world = build_world(spec.world, seed, route, grid=route_file is None, layout=town_layout)
    _prepare_folder(paths, args)
    writer.write_calib(paths["calib"], image_size)
    if camera.distortion is not None:
        writer.write_distortion(paths["sequence"] / "distortion.txt", image_size, camera.distortion)

    velo = lidar_poses(route)
    cam = velo @ cam2_in_velo()
    motion = sweep_motion(route, SPEED[spec.world])
    real = sensor == "real"
    passes = spec.passes
    bar = tqdm(
        total=len(velo),
        desc=f"synthetic {preset} seq {sequence}",
        unit="frame",
        disable=not progress,
    )
    for k in np.unique(route.pass_index):
        condition = CONDITIONS[passes[k].condition]
        scene = RayScene([world.static, world.dynamic(condition, passes[k].cars)])

        look = pass_look(seed, int(k)) if real else None

        def frame(i, scene=scene, condition=condition, look=look):
            rng = np.random.default_rng([seed, 505, int(i)])  # per frame: order-independent
            sweep = (motion[i, :3], motion[i, 3]) if real else None
            rain = condition.rain if real else 0.0
            fog = condition.fog if real else 0.0
            points = scan(scene, world, velo[i], lidar, directions, rng, sweep, rain, fog)
            writer.write_scan(paths["velodyne"] / f"{i:06d}.bin", points)
            image = camera.render(scene, world, condition, cam[i], rng, look)
            writer.write_image(paths["image_2"] / f"{i:06d}.png", image)

        # Frames are independent and numpy / open3d release the GIL: two at a time keep
        # both cores busy through the single-threaded shading.
        with ThreadPoolExecutor(max_workers=workers or min(4, os.cpu_count() or 1)) as pool:
            for _ in pool.map(frame, np.flatnonzero(route.pass_index == k)):
                bar.update(1)
    bar.close()

    # Constant speed: times follow the distance driven (kept increasing if the rig stands).
    steps = np.maximum(np.linalg.norm(np.diff(route.positions, axis=0), axis=1), 0.1)
    writer.write_times(paths["times"], np.r_[0.0, np.cumsum(steps)] / SPEED[spec.world])
    if contact_sheet:
        from lcpr_jax.data.synthetic.contact_sheet import write_contact_sheet

        write_contact_sheet(paths["sequence"], route.positions, route.pass_index)
    (paths["sequence"] / MARKER).write_text(json.dumps({**args, "complete": True}, indent=1) + "\n")
    writer.write_poses(paths["poses"], writer.camera_poses(velo))
    return paths["sequence"]
