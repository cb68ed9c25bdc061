"""The real sensor's imperfections on top of the ray caster: what `--sensor real` scans have.

A Velodyne HDL-64E as on the KITTI car: two blocks of 32 lasers (+2 to -8.33 degrees and
-8.83 to -24.33 degrees) with per-laser angle and range offsets of a calibrated unit,
about 2000 firings a turn; range noise of a few cm; no return from the sky, little from
dark, glassy, grazing and far surfaces, plus random drop; intensity from the material and
the incidence angle; returns through windows and tree crowns; mixed returns at depth
edges; and the motion of the car during the 100 ms sweep (points are not de-skewed, as in
KITTI's raw scans).
"""

from __future__ import annotations

import numpy as np

from lcpr_jax.data.synthetic import meshes as m
from lcpr_jax.data.synthetic import shading

SWEEP_SECONDS = 0.1
REAL_AZIMUTH_STEPS = 2083  # HDL-64E at 10 Hz: ~1.33 M firings a second over 64 lasers
# One calibrated unit: the same offsets in every sequence (a fixed seed, not the world's).
_UNIT_SEED = 64064
# Reflectance per material as KITTI's 0-1 values (asphalt ~0.3, vegetation bright in the
# near infrared, dark glass and tyres low, retro-reflective paint and signs high).
REFLECTANCE = np.full(m.NUM_MATERIALS, 0.3, np.float32)
REFLECTANCE[
    [m.GROUND, m.FACADE, m.ROOF, m.TRUNK, m.FOLIAGE, m.POLE, m.CAR, m.CAR_GLASS, m.WALL]
] = (0.4, 0.3, 0.3, 0.28, 0.34, 0.45, 0.26, 0.05, 0.3)
PAINT_REFLECTANCE = 0.7
FOLIAGE_PASS = 0.4  # chance a ray goes on through a tree crown or hedge
WINDOW_PASS = 0.6  # chance a ray goes through a window pane into the room behind
WINDOW_RECESS = 0.15  # metres the panes sit behind the facade
EDGE_MIX = 0.35  # chance of a mixed return where neighbouring ranges jump by over 1 m


def hdl64_elevations() -> np.ndarray:
    """Elevation angles [64] in degrees, top laser first, with the unit's offsets."""
    upper = np.linspace(2.0, -8.33, 32)
    lower = np.linspace(-8.83, -24.33, 32)
    offsets = np.random.default_rng(_UNIT_SEED).normal(0.0, 0.04, 64)
    return np.concatenate([upper, lower]) + offsets


def beam_elevations(beams: int, top: float, bottom: float) -> np.ndarray:
    if beams == 64:
        return hdl64_elevations()
    offsets = np.random.default_rng([_UNIT_SEED, beams]).normal(0.0, 0.04, beams)
    return np.linspace(top, bottom, beams) + offsets


def azimuth_offsets(beams: int, steps: int) -> np.ndarray:
    """Per-laser azimuth offsets [beams] in degrees: lasers fire a fraction of a step apart."""
    return np.random.default_rng([_UNIT_SEED, 1, beams]).uniform(0.0, 360.0 / steps, beams)


def range_bias(beams: int) -> np.ndarray:
    """Per-laser range offsets [beams] in metres that the calibration leaves (~1.5 cm)."""
    return (
        np.random.default_rng([_UNIT_SEED, 2, beams]).normal(0.0, 0.015, beams).astype(np.float32)
    )


# The car under the sensor, in the LiDAR frame (metres; the road is 1.73 m down): body and
# bonnet up to 0.95 m above the road, the cabin to 1.38 m. KITTI's scans have no ground
# returns within ~4.6 m ahead and ~5.2 m behind for it, and reach ~3.5 m to the sides.
EGO_BOXES = np.array(
    [[-2.3, 2.0, -0.8, 0.8, -1.73, -0.78], [-1.2, 0.6, -0.75, 0.75, -1.73, -0.35]], np.float32
)


def ego_blocked(directions) -> np.ndarray:
    """True [n] for rays from the sensor (the origin) that hit the car it sits on."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / directions
        blocked = np.zeros(len(directions), bool)
        for box in EGO_BOXES:
            lo = box[[0, 2, 4]] * inv
            hi = box[[1, 3, 5]] * inv
            near = np.nanmax(np.minimum(lo, hi), axis=1)
            far = np.nanmin(np.maximum(lo, hi), axis=1)
            blocked |= (near <= far) & (far > 0)
    return blocked


_EGO_CACHE: dict = {}


def _ego_blocked_cached(directions) -> np.ndarray:
    """ego_blocked of the one direction table a generation reuses for every frame."""
    hit = _EGO_CACHE.get(id(directions))
    if hit is None or hit[0] is not directions:
        if len(_EGO_CACHE) > 4:
            _EGO_CACHE.clear()
        hit = _EGO_CACHE[id(directions)] = (directions, ego_blocked(directions))
    return hit[1]


def _rotate_z(vectors, angle):
    """vectors [n, 3] turned by `angle` [n] radians about z."""
    c, s = np.cos(angle), np.sin(angle)
    out = vectors.copy()
    out[:, 0] = c * vectors[:, 0] - s * vectors[:, 1]
    out[:, 1] = s * vectors[:, 0] + c * vectors[:, 1]
    return out


FOG_VISIBILITY = 60.0  # metres of the densest fog (fog = 1): extinction 3 / visibility
FOG_BACKSCATTER = 0.01  # fraction of rays that return from the fog itself at full fog


def real_scan(
    scene, world, pose, spec, directions, rng, motion=None, rain=0.0, fog=0.0
) -> np.ndarray:
    """One sweep as the real sensor gives it: float32 [M, 4] x, y, z, intensity.

    `directions` [beams * steps, 3] ring by ring (LidarSpec.directions); `motion`:
    (translation [3] in metres, yaw in radians) of the sensor over the sweep in its own
    frame at mid-sweep, or None for a standing sensor. `rain` (0-1): a wet road returns
    less, more random drop, and droplets return close to the sensor. `fog` (0-1): the
    return power falls with the two-way extinction of fog (FOG_VISIBILITY), so far returns
    vanish, and some rays return from the fog itself a few metres out.
    """
    from lcpr_jax.data.synthetic.sensors import rotate

    beams, steps = spec.beams, len(directions) // spec.beams
    n = len(directions)
    # Column k fires at sweep fraction k / steps; the pose is the sensor at mid-sweep.
    frac = np.tile(np.arange(steps, dtype=np.float32) / steps - 0.5, beams)
    local_dirs = directions
    origins_local = np.zeros((n, 3), np.float32)
    if motion is not None:
        move, yaw = motion
        origins_local = frac[:, None] * np.asarray(move, np.float32)[None]
        local_dirs = _rotate_z(directions, frac * np.float32(yaw)).astype(np.float32)
    world_dirs = rotate(local_dirs, pose[:3, :3])
    origins = rotate(origins_local, pose[:3, :3]) + pose[:3, 3].astype(np.float32)
    t, tri, normals = scene.cast(origins, world_dirs)
    hit = tri >= 0
    mat = np.where(hit, scene.material[np.maximum(tri, 0)], 255)

    # Tree crowns, hedges and windows let part of the light through: cast on from beyond.
    window = np.zeros(n, bool)
    facade = np.flatnonzero(mat == m.FACADE)
    if len(facade):
        points = origins[facade] + world_dirs[facade] * t[facade, None]
        window[facade] = shading.facade_windows(
            points, _facing(normals[facade], world_dirs[facade]), scene.params[tri[facade]]
        )
    u = rng.random((4, n), np.float32)
    # Through a pane: the room behind returns 1-6 m deeper (or nothing, see the drop below).
    room = window & (u[0] < WINDOW_PASS)
    t[room] += 1.0 + 5.0 * u[2, room]
    # The panes that return sit in a recess (the window's reveal) behind the facade plane.
    t[window & ~room] += (
        WINDOW_RECESS / np.maximum(np.abs(dot3(normals, world_dirs)), 0.3)[window & ~room]
    )
    through = ((mat == m.FOLIAGE) & (u[0] < FOLIAGE_PASS)) | ((mat == m.CAR_GLASS) & (u[0] < 0.5))
    idx = np.flatnonzero(through)
    if len(idx):
        skip = np.float32(0.3)
        start = origins[idx] + world_dirs[idx] * (t[idx, None] + skip)
        t2, tri2, n2 = scene.cast(start, world_dirs[idx])
        t[idx] = t[idx] + skip + t2
        tri[idx], normals[idx] = tri2, n2
        mat[idx] = np.where(tri2 >= 0, scene.material[np.maximum(tri2, 0)], 255)

    # Mixed returns: where the next firing's range jumps, the beam's footprint straddles
    # both surfaces and the return lands in between.
    grid_t = t.reshape(beams, steps)
    nxt = np.roll(grid_t, -1, axis=1).ravel()
    with np.errstate(invalid="ignore"):  # inf - inf between two misses
        jump = np.isfinite(t) & np.isfinite(nxt) & (np.abs(nxt - t) > 1.0) & (u[1] < EDGE_MIX)
    w = u[2]
    r = np.where(jump, w * t + (1 - w) * nxt, t)

    cos = np.abs(dot3(normals, world_dirs))
    refl = REFLECTANCE[np.minimum(mat, m.NUM_MATERIALS - 1)].copy()
    # Dark paint reflects the laser little too: scale by the surface's albedo (not the
    # ground's, whose texture is shaded per point).
    albedo = scene.albedo[np.maximum(tri, 0)]
    refl = np.where(mat == m.GROUND, refl, refl * (0.3 + 1.4 * albedo))
    refl[window] = 0.06
    if rain:
        refl[mat == m.GROUND] *= np.float32(1.0 - 0.45 * rain)  # water film: mirror-like
    ground = np.flatnonzero(mat == m.GROUND)
    if len(ground):
        xy = origins[ground, :2] + world_dirs[ground, :2] * t[ground, None]
        refl[ground[shading.road_markings(world, xy)]] = PAINT_REFLECTANCE
    noise = rng.standard_normal((2, n), np.float32)
    intensity = refl * (0.75 + 0.25 * cos) * np.exp(0.3 * noise[1])
    # Drop: the return's power falls with range squared and with dark, grazing surfaces.
    power = intensity * cos / np.maximum(r / 20.0, 0.3) ** 2
    if fog:
        extinction = np.float32(3.0 * fog / FOG_VISIBILITY)
        fade = np.exp(-2.0 * extinction * np.where(np.isfinite(r), r, 0.0))
        power, intensity = power * fade, intensity * fade
    p_drop = spec.dropout + 0.06 * rain + 0.6 * np.exp(-power / 0.015) + 0.5 * (cos < 0.06)
    if fog:  # what the fog swallows does not come back
        p_drop = np.maximum(p_drop, 1.0 - fade)
    if rain:  # droplets: a return 1.6-6 m out, weak, on a few rays
        drops = u[1] > 1.0 - 0.004 * rain
        r = np.where(drops, 1.6 + 4.4 * u[2], r)
        intensity = np.where(drops, 0.02 + 0.08 * u[3], intensity)
        hit, mat, p_drop = hit | drops, np.where(drops, m.WALL, mat), np.where(drops, 0.0, p_drop)
    if fog:  # backscatter: a weak return 2-12 m out
        back = u[1] < FOG_BACKSCATTER * fog
        r = np.where(back, 2.0 + 10.0 * u[2] ** 2, r)
        intensity = np.where(back, 0.01 + 0.04 * u[3], intensity)
        hit, mat, p_drop = hit | back, np.where(back, m.WALL, mat), np.where(back, 0.0, p_drop)
    keep = hit & np.isfinite(r) & (mat != m.WATER) & (mat != 255) & (u[3] >= p_drop)
    keep &= ~_ego_blocked_cached(directions)
    keep &= (r >= spec.min_range) & (r <= spec.max_range)
    idx = np.flatnonzero(keep)
    beam = idx // steps
    rr = r[idx] + range_bias(beams)[beam] + spec.range_noise * noise[0, idx]
    out = np.empty((len(idx), 4), np.float32)
    out[:, :3] = directions[idx] * rr[:, None]  # reported in the sensor's own frame
    out[:, 3] = np.clip(np.round(intensity[idx] * 100) / 100, 0.0, 0.99)
    return out


def _facing(normals, dirs):
    """Normals turned toward the viewer (mesh winding is arbitrary)."""
    flip = np.where(dot3(normals, dirs) > 0, np.float32(-1), np.float32(1))
    return normals * flip[:, None]


def dot3(a, b):
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]
