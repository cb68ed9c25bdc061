"""Turning raw frames into network inputs; shared by prepare, training and the loop detector."""

from __future__ import annotations

import cv2
import numpy as np

# Per-channel statistics used to standardise RGB images in [0, 1].
IMAGE_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGE_STD = np.array([0.229, 0.224, 0.225], np.float32)


def resize_image(image: np.ndarray, image_size) -> np.ndarray:
    """uint8 `[h, w, 3]` RGB -> uint8 `[H, W, 3]` for `image_size = (H, W)`."""
    height, width = image_size
    if image.shape[:2] == (height, width):
        return np.ascontiguousarray(image, np.uint8)
    interp = cv2.INTER_AREA if image.shape[0] > height else cv2.INTER_LINEAR
    return cv2.resize(image, (width, height), interpolation=interp)


def _kept_rows(points: np.ndarray, max_range: float):
    """(x, y, z float32 `[n, 3]`, possibly a view of `points`; the boolean rows to keep, or
    None when every row is kept)."""
    xyz = np.asarray(points, np.float32)[:, :3]
    # Column by column: `np.isfinite(xyz).all(axis=1)` reduces over a length-3 axis of a
    # strided view, ~15x slower (2-6 ms of a 120 000-point scan, most of a frame's preprocess).
    keep = np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1]) & np.isfinite(xyz[:, 2])
    if max_range > 0:
        keep &= np.einsum("ij,ij->i", xyz, xyz) <= max_range * max_range
    return xyz, None if keep.all() else keep


def clean_points(points: np.ndarray, max_range: float = 0.0) -> np.ndarray:
    """x, y, z float32 `[n, 3]` with non-finite rows (and rows beyond max_range) removed."""
    xyz, keep = _kept_rows(points, max_range)
    return xyz.copy() if keep is None else xyz[keep]


# The resampling seed of every online frame (loop detector, export): the same scan always
# gives the same descriptor.
RESAMPLE_SEED = 0


def resample_points(
    points: np.ndarray,
    num_points: int,
    rng: np.random.Generator,
    max_range: float = 0.0,
    ground_normalise: bool = False,
) -> np.ndarray:
    """Exactly `num_points` x, y, z rows: a random subset without replacement when
    there are more, with replacement when fewer. Returns float32 `[num_points, 3]`.

    Raises ValueError when no finite point is left (callers name the file).
    """
    xyz, keep = _kept_rows(points, max_range)
    if keep is not None:  # else all rows: no copy of the scan (the rows picked are copied)
        xyz = xyz[keep]
    if len(xyz) == 0:
        raise ValueError("no finite point left")
    replace = len(xyz) < num_points
    idx = rng.choice(len(xyz), num_points, replace=replace)
    if not replace:
        idx.sort()  # keep the scan order, as a LiDAR driver delivers it
    out = xyz[idx]
    if ground_normalise:
        # Put the ground (a low percentile of z) at height 0 so mounting height matters less.
        out = out.copy()
        out[:, 2] -= np.percentile(out[:, 2], 5)
    return out


def model_inputs(images: np.ndarray, points: np.ndarray, point_scale: float):
    """Cached arrays -> what the network takes.

    Args:
      images: uint8 `[..., H, W, 3]`, or None (LiDAR-only: stays None).
      points: float32 `[..., P, 3]` metres.
    Returns:
      (float32 standardised images `[..., H, W, 3]` or None, float32 points / point_scale).
    """
    pts = np.asarray(points, np.float32) / np.float32(point_scale)
    if images is None:
        return None, pts.astype(np.float32)
    imgs = (np.asarray(images, np.float32) / 255.0 - IMAGE_MEAN) / IMAGE_STD
    return imgs.astype(np.float32), pts.astype(np.float32)
