"""Spherical range-image projection of a LiDAR scan, as OverlapNet's `range_projection`.

NumPy for preprocessing (`project`, `project_batch`) and jnp for use inside a model
(`project_jnp`); both fill the same pixels, with ranges equal to float32 rounding
(XLA may fuse the squares' sum into FMAs).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def _pixels_np(points, fov_up, fov_down, height, width, max_range):
    """(row, col, range, keep) of each point; float32 arithmetic as the jnp version."""
    xyz = np.asarray(points, np.float32)[:, :3]
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    depth = np.sqrt(x * x + y * y + z * z)
    keep = np.isfinite(depth) & (depth > 0) & (depth < max_range)
    safe = np.where(keep, depth, np.float32(1.0))
    up = np.float32(np.deg2rad(fov_up))
    down = np.float32(np.deg2rad(fov_down))
    fov = np.abs(down) + np.abs(up)
    yaw = -np.arctan2(xyz[:, 1], xyz[:, 0])
    pitch = np.arcsin(np.clip(xyz[:, 2] / safe, -1.0, 1.0))
    col = np.float32(0.5) * (yaw / np.float32(np.pi) + np.float32(1.0)) * np.float32(width)
    row = (np.float32(1.0) - (pitch + np.abs(down)) / fov) * np.float32(height)
    col = np.clip(np.floor(np.nan_to_num(col)), 0, width - 1).astype(np.int64)
    row = np.clip(np.floor(np.nan_to_num(row)), 0, height - 1).astype(np.int64)
    return row, col, depth, keep


def project(
    points: np.ndarray,
    fov_up: float = 3.0,
    fov_down: float = -25.0,
    height: int = 64,
    width: int = 900,
    max_range: float = 50.0,
) -> np.ndarray:
    """Range image of one scan.

    Column 0 looks towards yaw +180 degrees (behind the sensor) and columns run
    clockwise seen from above (yaw = -atan2(y, x)); row 0 is `fov_up`, the last row
    `fov_down`. Points outside the vertical field of view are clamped to the first
    or last row, as OverlapNet does; points at range 0 or >= max_range are dropped.

    Args:
      points: float `[N, >=3]` x, y, z (metres) in the LiDAR frame.
    Returns:
      float32 `[height, width]`: the range of the nearest point falling in each
      pixel, -1 where no point falls.
    """
    row, col, depth, keep = _pixels_np(points, fov_up, fov_down, height, width, max_range)
    flat = np.full(height * width, np.inf, np.float32)
    # minimum.at makes "nearest wins" exact whatever the point order.
    np.minimum.at(flat, (row * width + col)[keep], depth[keep])
    flat[np.isinf(flat)] = -1.0
    return flat.reshape(height, width)


def project_batch(points: np.ndarray, **kwargs) -> np.ndarray:
    """`project` for float `[B, N, >=3]` -> float32 `[B, height, width]`."""
    return np.stack([project(p, **kwargs) for p in np.asarray(points)])


def project_jnp(
    points: jax.Array,
    fov_up: float = 3.0,
    fov_down: float = -25.0,
    height: int = 64,
    width: int = 900,
    max_range: float = 50.0,
) -> jax.Array:
    """`project` in jnp for a batch, jit- and grad-safe (a scatter-min per pixel).

    Args:
      points: float32 `[B, N, 3]` metres.
    Returns:
      float32 `[B, height, width]`, -1 where no point falls.
    """
    xyz = points[..., :3].astype(jnp.float32)
    depth = jnp.sqrt(xyz[..., 0] ** 2 + xyz[..., 1] ** 2 + xyz[..., 2] ** 2)
    keep = jnp.isfinite(depth) & (depth > 0) & (depth < max_range)
    safe = jnp.where(keep, depth, 1.0)
    up = np.float32(np.deg2rad(fov_up))
    down = np.float32(np.deg2rad(fov_down))
    fov = np.abs(down) + np.abs(up)
    yaw = -jnp.arctan2(xyz[..., 1], xyz[..., 0])
    pitch = jnp.arcsin(jnp.clip(xyz[..., 2] / safe, -1.0, 1.0))
    col = 0.5 * (yaw / np.float32(np.pi) + 1.0) * width
    row = (1.0 - (pitch + np.abs(down)) / fov) * height
    col = jnp.clip(jnp.floor(jnp.nan_to_num(col)), 0, width - 1).astype(jnp.int32)
    row = jnp.clip(jnp.floor(jnp.nan_to_num(row)), 0, height - 1).astype(jnp.int32)
    # Dropped points go to an extra slot past the image that is cut off afterwards.
    index = jnp.where(keep, row * width + col, height * width)
    value = jnp.where(keep, depth, jnp.inf)
    # The image is a function of the points, not a learned input: no gradient through it.
    value = jax.lax.stop_gradient(value)

    def one(idx, val):
        flat = jnp.full(height * width + 1, jnp.inf, jnp.float32)
        return flat.at[idx].min(val)[: height * width]

    flat = jax.vmap(one)(index, value)
    flat = jnp.where(jnp.isinf(flat), -1.0, flat)
    return flat.reshape(points.shape[0], height, width)
