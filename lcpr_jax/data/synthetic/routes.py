"""Routes of the synthetic rig: town loops, canal loops, passes over them, and KITTI pose files."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from lcpr_jax.data.poses import check_finite, read_text
from lcpr_jax.data.synthetic.calib import velo_to_cam
from lcpr_jax.errors import DataError

TARGET_SPACING = 1.5  # metres between frames, like KITTI at 10 Hz in town
CORNER_RADIUS = 9.0  # metres; larger than the outer lane offset so offset paths stay smooth


class Polyline:
    """A 2-D path through `points` [M, 2] parametrised by arc length; `closed` wraps it."""

    def __init__(self, points, closed: bool):
        points = np.asarray(points, np.float64)
        self.closed = closed
        self.points = np.concatenate([points, points[:1]]) if closed else points
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(self.s[-1])

    def at(self, s):
        """Positions [n, 2] and unit tangents [n, 2] at arc lengths `s` [n]."""
        s = np.asarray(s, np.float64)
        s = np.mod(s, self.length) if self.closed else np.clip(s, 0.0, self.length)
        i = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 2)
        seg = self.points[i + 1] - self.points[i]
        seg_len = np.maximum(self.s[i + 1] - self.s[i], 1e-9)
        frac = ((s - self.s[i]) / seg_len)[:, None]
        return self.points[i] + frac * seg, seg / seg_len[:, None]

    def dense(self, step: float = 0.5):
        """Samples every `step` metres: positions [K, 2] and their arc lengths [K]."""
        s = np.arange(0.0, self.length, step)
        return self.at(s)[0], s


@dataclass
class Route:
    """Where the rig is at each frame, and the road or canal centre it follows.

    positions [N, 2] (world x, y, metres), yaw [N] (radians, heading of the LiDAR x axis),
    pass_index [N] (which drive over the route the frame belongs to).
    """

    positions: np.ndarray
    yaw: np.ndarray
    pass_index: np.ndarray
    centreline: Polyline
    spacing: float
    lateral: np.ndarray | None = None  # [N] metres right of the centre line (None: unknown)
    terrain: object = None  # terrain.Terrain the route runs over (None: flat ground)


def street_grid(seed: int, gaps=(32.0, 85.0), num: int = 40):
    """Street centre coordinates along x and along y [2 * num + 1], street 0 at 0 m,
    `gaps` (lo, hi) metres apart."""
    out = []
    for axis in range(2):
        rng = np.random.default_rng([seed, 101, axis])
        gaps_ = rng.uniform(0.0, 1.0, size=(2, num)) * (gaps[1] - gaps[0]) + gaps[0]
        out.append(np.concatenate([-np.cumsum(gaps_[0])[::-1], [0.0], np.cumsum(gaps_[1])]))
    return out[0], out[1]


def _rounded_rectangle(x0, y0, x1, y1, r, arc_points=10):
    """Counter-clockwise corner points [M, 2] of a rectangle with rounded corners."""
    corners = [
        ((x1 - r, y0 + r), -90),
        ((x1 - r, y1 - r), 0),
        ((x0 + r, y1 - r), 90),
        ((x0 + r, y0 + r), 180),
    ]
    pts = [((x0 + x1) / 2, y0)]
    for (cx, cy), start in corners:
        a = np.deg2rad(start + np.linspace(0.0, 90.0, arc_points))
        pts.extend(zip(cx + r * np.cos(a), cy + r * np.sin(a), strict=True))
    return np.array(pts)


def grid_loop(seed: int, length: float, gaps=(32.0, 85.0)) -> Polyline:
    """A loop around blocks of the seed's street grid whose length is closest to `length`
    (blocks near the origin, so short loops can use the smallest block there)."""
    xs, ys = street_grid(seed, gaps)
    ix0, iy0 = int(np.argmin(np.abs(xs))), int(np.argmin(np.abs(ys)))
    best = None
    for i in range(ix0 - 3, ix0 + 4):
        for j in range(iy0 - 3, iy0 + 4):
            for a in range(1, 12):
                for b in range(1, 12):
                    w, h = xs[i + a] - xs[i], ys[j + b] - ys[j]
                    perimeter = 2 * (w + h) - (8 - 2 * np.pi) * CORNER_RADIUS
                    # Prefer squarish loops: long thin ones revisit little and look repetitive.
                    score = abs(perimeter - length) / length + 0.05 * max(w / h, h / w)
                    if best is None or score < best[0]:
                        best = (score, xs[i], ys[j], w, h)
    _, x0, y0, w, h = best
    return Polyline(_rounded_rectangle(x0, y0, x0 + w, y0 + h, CORNER_RADIUS), closed=True)


def canal_loop(seed: int, length: float) -> Polyline:
    """A smooth, wobbly closed canal of about `length` metres around the origin."""
    rng = np.random.default_rng([seed, 202])
    theta = np.linspace(0.0, 2 * np.pi, 720, endpoint=False)
    a1, a2 = rng.uniform(0.05, 0.14), rng.uniform(0.02, 0.07)
    p1, p2 = rng.uniform(0, 2 * np.pi, 2)
    radius = 1 + a1 * np.sin(2 * theta + p1) + a2 * np.sin(3 * theta + p2)
    pts = np.stack([rng.uniform(1.0, 1.4) * radius * np.cos(theta), radius * np.sin(theta)], 1)
    unit = Polyline(pts, closed=True).length
    return Polyline(pts * (length / unit), closed=True)


MAX_DRIFT = 1.5  # metres: how far a driver wanders from the lane centre
SPEED_CHANGE = 0.15  # later passes drive up to 15 % faster or slower (other frame spacing)


def _wander(rng, s, amplitude):
    """Smooth random offsets [n] along arc lengths `s` [n]: three waves of 30-250 m."""
    wavelengths = rng.uniform(30.0, 250.0, 3)
    phases = rng.uniform(0, 2 * np.pi, 3)
    weights = rng.dirichlet(np.ones(3))
    waves = np.sin(2 * np.pi * s[:, None] / wavelengths + phases) @ weights
    return amplitude * waves


CORNER_SLOWDOWN = 9.0  # metres: a turn of this radius is driven at half speed
LANE_CHANGES_PER_METRE = 1.0 / 300.0  # later passes: one lane change (and back) in 300 m


def corner_speed(centreline: Polyline, s) -> np.ndarray:
    """Speed factor [n] in (0, 1] at arc lengths `s` [n]: drivers slow for turns (1 / (1 +
    CORNER_SLOWDOWN * curvature)), braking and speeding up over about 12 m either side."""
    window = np.linspace(-12.0, 12.0, 9)
    probe = np.asarray(s, np.float64)[:, None] + window[None]
    _, ahead = centreline.at((probe + 2.0).ravel())
    _, behind = centreline.at((probe - 2.0).ravel())
    turn = (
        np.abs(
            np.arctan2(
                behind[:, 0] * ahead[:, 1] - behind[:, 1] * ahead[:, 0],
                np.sum(behind * ahead, axis=1),
            )
        )
        / 4.0
    )
    curvature = turn.reshape(probe.shape).max(axis=1)
    return 1.0 / (1.0 + CORNER_SLOWDOWN * curvature)


def _lane_changes(rng, travelled, width) -> np.ndarray:
    """Offsets [n] of a few overtakes: `width` metres over for 30-80 m, 20 m ramps."""
    out = np.zeros(len(travelled))
    length = float(travelled[-1]) if len(travelled) else 0.0
    for _ in range(int(rng.poisson(LANE_CHANGES_PER_METRE * length))):
        start, hold = rng.uniform(0.0, max(length - 40.0, 1.0)), rng.uniform(30.0, 80.0)
        up = np.clip((travelled - start) / 20.0, 0.0, 1.0)
        down = np.clip((start + 20.0 + hold - travelled) / 20.0, 0.0, 1.0)
        ramp = np.minimum(up, down)
        out = np.maximum(out, width * (3 * ramp**2 - 2 * ramp**3))
    return out


def drive(
    centreline: Polyline,
    passes,
    num_frames: int,
    seed: int | None = None,
    lane_width=3.5,
    max_lateral=None,
) -> Route:
    """Frames over `centreline` for each pass (lateral metres right of travel, reverse flag).

    Frames are split evenly over the passes; later passes start a fraction of a spacing
    later so they do not sample the exact same spots. With a `seed`, every pass wanders
    within its lane (up to MAX_DRIFT), slows for turns (corner_speed) and its speed changes
    along the way, later passes drive at another mean speed and now and then change lane
    (`lane_width` toward the street centre and back), as real drives do; without, they
    retrace the lane centre at one spacing. `max_lateral` (metres) bounds how far from the
    centre line a pass strays (clear of the parked cars).
    """
    num_passes = len(passes)
    counts = [num_frames // num_passes + (k < num_frames % num_passes) for k in range(num_passes)]
    spacing = centreline.length / max(counts[0], 1)
    positions, yaws, pass_index, laterals = [], [], [], []
    lane_width = float(lane_width)
    for k, (spec, count) in enumerate(zip(passes, counts, strict=True)):
        steps = np.full(count, spacing)
        drift = np.zeros(count)
        if seed is not None:
            rng = np.random.default_rng([seed, 909, k])
            mean = 1.0 if k == 0 else 1.0 + rng.uniform(-SPEED_CHANGE, SPEED_CHANGE)
            travelled = np.arange(count) * spacing * mean
            steps = spacing * mean * (1.0 + _wander(rng, travelled, 0.12))
            drift = np.clip(_wander(rng, travelled, 1.1), -MAX_DRIFT, MAX_DRIFT)
            # Slower through turns, at the same mean spacing (the pass covers its length).
            where = (0.37 * k) * spacing + travelled
            slow = corner_speed(centreline, centreline.length - where if spec.reverse else where)
            steps = steps * slow * (steps.sum() / max((steps * slow).sum(), 1e-9))
            if k > 0 and spec.lateral != 0:
                side = -np.sign(spec.lateral)  # toward the street centre
                drift = drift + side * _lane_changes(rng, travelled, lane_width)
        s = (0.37 * k) * spacing + np.r_[0.0, np.cumsum(steps)][:count]
        if spec.reverse:
            s = centreline.length - s
        xy, tangent = centreline.at(s)
        if spec.reverse:
            tangent = -tangent
        right = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)
        lateral = spec.lateral + drift
        if max_lateral is not None:
            lateral = np.clip(lateral, -max_lateral, max_lateral)
        positions.append(xy + lateral[:, None] * right)
        # The car turns with its drift: heading follows the path it actually drives.
        turn = np.arctan(np.gradient(drift) / np.maximum(steps, 1e-3)) if count > 1 else 0.0
        yaws.append(np.arctan2(tangent[:, 1], tangent[:, 0]) - turn)
        pass_index.append(np.full(count, k))
        laterals.append(lateral)
    return Route(
        np.concatenate(positions),
        np.concatenate(yaws),
        np.concatenate(pass_index),
        centreline,
        spacing,
        np.concatenate(laterals),
    )


def read_kitti_poses(path: str | os.PathLike) -> np.ndarray:
    """Poses [N, 4, 4] from a KITTI odometry pose file (12 numbers a line, camera-0 frame)."""
    rows = []
    # The pose files' own checks (data/poses.py, as prepare reads them): unreadable or not
    # text, and NaN, inf or a coordinate no recording has, name the file and line.
    for number, line in enumerate(read_text(path, "route file").splitlines(), 1):
        if not line.strip():
            continue
        try:
            values = [float(v) for v in line.split()]
        except ValueError:
            values = []
        if len(values) != 12:
            raise DataError(f"route file {path}, line {number}: expected 12 numbers (a 3x4 pose)")
        check_finite(values, f"route file {path}", "pose", number)
        rows.append(values)
    if len(rows) < 2:
        raise DataError(f"route file {path}: expected at least 2 poses, found {len(rows)}")
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :] = np.array(rows).reshape(-1, 3, 4)
    return poses


def route_from_poses(cam_poses: np.ndarray, num_frames: int, min_step: float = 1.0) -> Route:
    """Follows KITTI camera poses [N, 4, 4] on flat ground, frames at least `min_step` apart.

    Poses move to the LiDAR frame (T_velo = inv(Tr) @ T_cam @ Tr), so x, y is the ground
    plane; height, roll and pitch are dropped. `num_frames` caps the frames kept.
    """
    tr = velo_to_cam()
    velo = np.linalg.inv(tr) @ cam_poses @ tr
    xy = velo[:, :2, 3]
    keep = [0]
    for i in range(1, len(xy)):
        if len(keep) >= num_frames:
            break
        if np.linalg.norm(xy[i] - xy[keep[-1]]) >= min_step:
            keep.append(i)
    keep = np.array(keep)
    yaw = np.arctan2(velo[keep, 1, 0], velo[keep, 0, 0])
    # The road follows every original pose in the kept span (smoother than the kept frames).
    path = xy[: keep[-1] + 1]
    steps = np.r_[True, np.linalg.norm(np.diff(path, axis=0), axis=1) > 1e-3]
    centreline = Polyline(path[steps], closed=False)
    spacing = (
        float(np.mean(np.linalg.norm(np.diff(xy[keep], axis=0), axis=1))) if len(keep) > 1 else 0
    )
    return Route(xy[keep], yaw, np.zeros(len(keep), int), centreline, spacing)
