"""LiDAR and camera of the synthetic rig, by ray casting with open3d's RaycastingScene."""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from lcpr_jax.data.synthetic import camera_effects, lidar, shading
from lcpr_jax.data.synthetic import meshes as m
from lcpr_jax.data.synthetic.calib import intrinsics
from lcpr_jax.errors import ConfigError
from lcpr_jax.open3d_import import import_open3d

# Vertical field of view (top, bottom) in degrees of the Velodyne models.
BEAM_LIMITS = {64: (2.0, -24.8), 32: (10.67, -30.67), 16: (15.0, -15.0)}
# Base reflectance per material (KITTI stores 0-1 floats); painted lines are brighter.
REFLECTANCE = np.zeros(m.NUM_MATERIALS, np.float32)
REFLECTANCE[
    [m.GROUND, m.FACADE, m.ROOF, m.TRUNK, m.FOLIAGE, m.POLE, m.CAR, m.CAR_GLASS, m.WALL]
] = (0.22, 0.35, 0.3, 0.28, 0.18, 0.5, 0.6, 0.05, 0.32)
PAINT_REFLECTANCE = 0.75
SENSORS = ("real", "ideal")  # --sensor: the default first


def rotate(vectors, rotation) -> np.ndarray:
    """vectors [n, 3] @ rotation.T, written out: BLAS matmul with an inner size of 3 is slow
    and spawns threads that fight the ray caster's."""
    r = np.asarray(rotation, np.float32)
    return vectors[:, 0:1] * r[:, 0] + vectors[:, 1:2] * r[:, 1] + vectors[:, 2:3] * r[:, 2]


def dot(a, b) -> np.ndarray:
    """Row-wise dot product [n] of a [n, 3] with b [n, 3] or [3]."""
    b = np.asarray(b, np.float32)
    if b.ndim == 1:
        return a[:, 0] * b[0] + a[:, 1] * b[1] + a[:, 2] * b[2]
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _checked_azimuth_steps(value) -> int:
    """`value` when it is a whole number of columns >= 1, else ConfigError: 0 is not the
    default (None is), and a negative count fails deep in the ray set-up."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ConfigError(
            f"synthetic azimuth_steps {value!r} (--azimuth-steps): expected a whole number of "
            "LiDAR columns >= 1, or none for the sensor's default (2083 real, 1024 ideal)"
        )
    return int(value)


@dataclass(frozen=True)
class LidarSpec:
    """A spinning LiDAR: `beams` rings (64, 32 or 16), `azimuth_steps` columns over 360
    degrees, Gaussian range noise (metres), random dropout fraction, range limits."""

    beams: int = 64
    azimuth_steps: int = 1024
    max_range: float = 80.0
    min_range: float = 1.5
    range_noise: float = 0.02
    dropout: float = 0.05
    model: str = "ideal"  # "ideal": even beams, no sweep; "real": lidar.py's HDL-64E

    @classmethod
    def for_sensor(cls, sensor: str, beams: int = 64, azimuth_steps: int | None = None):
        """The LiDAR of `--sensor ideal` (today's: even beams, 1024 columns, 5 % drop) or
        `--sensor real` (lidar.py: the HDL-64E's beams and 2083 columns, 2 % random drop)."""
        if sensor not in SENSORS:
            raise ConfigError(f"synthetic sensor {sensor!r}: expected one of {list(SENSORS)}")
        default = 1024 if sensor == "ideal" else lidar.REAL_AZIMUTH_STEPS
        steps = default if azimuth_steps is None else _checked_azimuth_steps(azimuth_steps)
        if sensor == "ideal":
            return cls(beams=beams, azimuth_steps=steps)
        return cls(beams=beams, azimuth_steps=steps, dropout=0.02, model="real")

    def directions(self) -> np.ndarray:
        """Unit ray directions [beams * azimuth_steps, 3] in the LiDAR frame, ring by ring."""
        if self.beams not in BEAM_LIMITS:
            raise ConfigError(f"LiDAR beams {self.beams}: expected one of {sorted(BEAM_LIMITS)}")
        top, bottom = BEAM_LIMITS[self.beams]
        az = np.deg2rad(np.arange(self.azimuth_steps) * (360.0 / self.azimuth_steps))[None]
        if self.model == "real":
            el = np.deg2rad(lidar.beam_elevations(self.beams, top, bottom))[:, None]
            az = az + np.deg2rad(lidar.azimuth_offsets(self.beams, self.azimuth_steps))[:, None]
        else:
            el = np.deg2rad(np.linspace(top, bottom, self.beams))[:, None]
        d = np.stack(
            np.broadcast_arrays(np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)), -1
        )
        return d.reshape(-1, 3)


def distortion_coefficients(values) -> np.ndarray:
    """OpenCV's five coefficients (k1, k2, p1, p2, k3) [5] from 2 to 5 numbers (the rest 0)."""
    try:
        out = np.zeros(5)
        given = np.asarray(values, np.float64).ravel()
        assert 2 <= len(given) <= 5 and np.all(np.isfinite(given)) and np.all(np.abs(given) < 1)
        out[: len(given)] = given
    except (ValueError, TypeError, AssertionError) as err:
        raise ConfigError(
            f"lens distortion {values!r}: expected 2 to 5 numbers k1, k2[, p1, p2, k3] "
            "(OpenCV's), each between -1 and 1"
        ) from err
    return out


class RayScene:
    """RaycastingScene over meshes, with their triangle attributes in one table."""

    def __init__(self, meshes, nthreads: int = 0):
        o3d = import_open3d("the synthetic world's ray casting")
        self.nthreads = nthreads  # 0: all cores
        self._o3d = o3d
        self.scene = o3d.t.geometry.RaycastingScene()
        offsets, mats, cols, pars = [], [], [], []
        total = 0
        for mesh in meshes:
            if not mesh.num_triangles:
                continue
            gid = self.scene.add_triangles(
                o3d.core.Tensor(mesh.vertices, o3d.core.float32),
                o3d.core.Tensor(mesh.triangles, o3d.core.uint32),
            )
            assert gid == len(offsets), "open3d geometry ids are expected to count from 0"
            offsets.append(total)
            total += mesh.num_triangles
            mats.append(mesh.material)
            cols.append(mesh.colour)
            pars.append(mesh.params)
        self.offsets = np.array(offsets, np.int64)
        self.material = np.concatenate(mats)
        self.colour = np.concatenate(cols)
        self.params = np.concatenate(pars)
        self.albedo = self.colour.mean(axis=1)  # grey level per triangle (LiDAR reflectance)

    def _rays(self, origins, directions):
        """Rays [n, 6] for origins and directions, each [n, 3] or one shared [3]."""
        n = max(len(a) if np.ndim(a) == 2 else 1 for a in (origins, directions))
        rays = np.empty((n, 6), np.float32)
        rays[:, :3] = origins
        rays[:, 3:] = directions
        return self._o3d.core.Tensor.from_numpy(rays)

    def cast(self, origins, directions):
        """Hits of rays: t [n] (inf on a miss), triangle ids [n] (-1 on a miss), normals [n, 3]."""
        ans = self.scene.cast_rays(self._rays(origins, directions), nthreads=self.nthreads)
        t = ans["t_hit"].numpy()
        hit = np.isfinite(t)
        tri = np.full(len(t), -1, np.int64)
        tri[hit] = (
            self.offsets[ans["geometry_ids"].numpy()[hit]] + ans["primitive_ids"].numpy()[hit]
        )
        return t, tri, ans["primitive_normals"].numpy()

    def occluded(self, origins, directions) -> np.ndarray:
        rays = self._rays(origins, directions)
        return self.scene.test_occlusions(rays, nthreads=self.nthreads).numpy().astype(bool)


def scan(
    scene: RayScene, world, pose, spec: LidarSpec, directions, rng, motion=None, rain=0.0, fog=0.0
):
    """One LiDAR sweep from `pose` [4, 4] (LiDAR to world): float32 [M, 4] x, y, z,
    reflectance in the LiDAR frame. The water surface and misses return nothing.
    `spec.model` "real" adds the real sensor's imperfections (lidar.real_scan; `motion`
    is the sensor's translation and yaw over the sweep); "ideal" is an instant sweep."""
    if spec.model == "real":
        return lidar.real_scan(scene, world, pose, spec, directions, rng, motion, rain, fog)
    world_dirs = rotate(directions, pose[:3, :3])
    t, tri, normals = scene.cast(pose[:3, 3], world_dirs)
    n = len(t)
    drop = rng.random(n, np.float32)
    noise = rng.standard_normal((2, n), np.float32)
    mat = scene.material[np.maximum(tri, 0)]
    keep = (tri >= 0) & (t >= spec.min_range) & (t <= spec.max_range) & (mat != m.WATER)
    # Random dropout; glass returns only half the time.
    keep &= drop >= np.where(mat == m.CAR_GLASS, 0.5, spec.dropout)
    idx = np.flatnonzero(keep)
    cos = np.abs(dot(normals[idx], world_dirs[idx]))
    idx, cos = idx[cos > 0.03], cos[cos > 0.03]  # very grazing hits rarely return
    t, mat = t[idx], mat[idx]
    r = t + spec.range_noise * noise[0, idx]
    out = np.empty((len(idx), 4), np.float32)
    out[:, :3] = directions[idx] * r[:, None]
    refl = REFLECTANCE[mat]
    ground = np.flatnonzero(mat == m.GROUND)
    if len(ground):
        hits = pose[:2, 3] + world_dirs[idx[ground], :2] * t[ground, None]
        paint = shading.road_markings(world, hits)
        refl[ground[paint]] = PAINT_REFLECTANCE
    out[:, 3] = np.clip(refl * (0.35 + 0.65 * cos) + 0.03 * noise[1, idx], 0.0, 0.99)
    return out


class Camera:
    """A pinhole camera with KITTI-like intrinsics for `image_size` (H, W), OpenCV axes;
    `distortion` (k1, k2, p1, p2, k3 as OpenCV's) renders through a lens with that radial
    and tangential distortion (None: an ideal, rectified pinhole as KITTI's images)."""

    def __init__(self, image_size, distortion=None):
        self.image_size = tuple(int(v) for v in image_size)
        h, w = self.image_size
        self.k = intrinsics(self.image_size)
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pix = np.stack([u.ravel(), v.ravel(), np.ones(h * w)], axis=1)
        d = pix @ np.linalg.inv(self.k).T
        self.distortion = None if distortion is None else distortion_coefficients(distortion)
        if self.distortion is not None:
            import cv2

            # Each pixel of the distorted image looks along its undistorted ray.
            flat = cv2.undistortPoints(pix[:, None, :2], self.k, self.distortion)[:, 0]
            d = np.c_[flat, np.ones(len(flat))]
        self.directions = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)

    def render(self, scene: RayScene, world, condition, pose, rng, look=None) -> np.ndarray:
        """RGB uint8 [H, W, 3] seen from `pose` [4, 4] (camera to world); `look`
        (camera_effects.Look) develops it as a real camera, None as today's ideal one."""
        origin = pose[:3, 3].astype(np.float32)
        dirs = rotate(self.directions, pose[:3, :3])
        t, tri, normals = scene.cast(origin, dirs)
        colour = np.empty((len(t), 3), np.float32)
        hit = tri >= 0
        miss = np.flatnonzero(~hit)
        colour[miss] = shading.sky(dirs[miss], condition)
        idx = np.flatnonzero(hit)
        forward = pose[:3, 2].astype(np.float32)  # headlights point where the camera does
        colour[idx] = self._shade(
            scene,
            world,
            condition,
            origin,
            dirs[idx],
            t[idx],
            tri[idx],
            normals[idx],
            rng,
            forward=forward,
        )
        if look is not None:
            rain = getattr(condition, "rain", 0.0)
            return camera_effects.develop(colour, self.image_size, look, rng, rain=rain)
        # Sensor noise, one value per pixel for all channels.
        colour *= np.float32(255.0)
        colour += rng.standard_normal((len(t), 1), np.float32) * np.float32(3.0) + np.float32(0.5)
        h, w = self.image_size
        return np.clip(colour, 0.0, 255.0).astype(np.uint8).reshape(h, w, 3)

    def _shade(
        self, scene, world, condition, origin, dirs, t, tri, normals, rng, bounce=True, forward=None
    ):
        points = origin + dirs * t[:, None]
        # Face the normals toward the viewer: winding order of the meshes is arbitrary.
        normals = normals * np.where(dot(normals, dirs) > 0, np.float32(-1), np.float32(1))[:, None]
        mat = scene.material[tri]
        albedo = shading.surface_colour(
            world, condition, points, normals, mat, scene.colour[tri], scene.params[tri]
        )
        sun = shading.sun_direction(condition)
        lit = np.zeros(len(t), np.float32)
        facing = np.flatnonzero(dot(normals, sun) > 0)
        if bounce and len(facing):
            blocked = scene.occluded(points[facing] + normals[facing] * np.float32(0.05), sun)
            lit[facing] = ~blocked
        elif len(facing):
            lit[facing] = 1.0
        irradiance = shading.light(condition, normals, lit)
        if getattr(condition, "lights", 0.0):
            eye = origin if forward is not None else None
            irradiance = irradiance + shading.artificial_light(
                world, condition, points, normals, eye, forward
            )
        colour = albedo * irradiance
        water = np.flatnonzero(mat == m.WATER)
        if bounce and len(water):
            colour[water] = self._water(scene, world, condition, points[water], dirs[water], rng)
        return shading.haze(colour, t, condition)

    def _water(self, scene, world, condition, points, dirs, rng):
        """Mirror reflection of banks and sky, rippled, mixed with the water's own colour."""
        ripple = shading.cell_noise(points, (1.5, 4.0, 1.0)) - 0.5
        refl = dirs * np.array([1.0, 1.0, -1.0], np.float32)
        refl[:, :2] += 0.04 * ripple[:, None]
        refl /= np.linalg.norm(refl, axis=1, keepdims=True)
        origins = points + np.array([0.0, 0.0, 0.01], np.float32)
        t, tri, normals = scene.cast(origins, refl)
        out = np.empty((len(t), 3), np.float32)
        hit = tri >= 0
        out[~hit] = shading.sky(refl[~hit], condition)
        if hit.any():
            # Reflections are shaded without their own shadows or reflections (one bounce).
            sub = self._shade(
                scene,
                world,
                condition,
                origins[hit],
                refl[hit],
                t[hit],
                tri[hit],
                normals[hit],
                rng,
                bounce=False,
            )
            out[hit] = sub
        fresnel = (0.35 + 0.6 * (1.0 - np.abs(dirs[:, 2])) ** 4)[:, None]
        body = np.array([0.06, 0.14, 0.15]) * (0.5 + condition.ambient)
        return body * (1 - fresnel) + out * fresnel * 0.85
