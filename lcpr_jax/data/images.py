"""Reading camera images as RGB uint8, converting grayscale or odd-sized ones with a warning."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import cv2
import numpy as np

from lcpr_jax.errors import DataError


class ImageConversionWarning(UserWarning):
    """An image was converted (grayscale -> RGB, or resized to the sequence's size)."""


def read_image(path: str | os.PathLike, expected_size=None) -> np.ndarray:
    """Reads an image file -> uint8 `[H, W, 3]` RGB.

    `expected_size = (H, W)` is the size of the sequence's other images: a frame of
    another size is resized to it with a warning, as is a grayscale frame converted.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"image {path}: file not found, expected an image for this frame")
    buf = np.fromfile(path, np.uint8)
    try:
        image = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
    except cv2.error as err:  # e.g. a header claiming more pixels than OpenCV accepts
        reason = str(err).strip().splitlines()[-1][:120]
        raise DataError(f"image {path}: unreadable ({reason}), expected an image") from None
    if image is None:
        raise DataError(f"image {path}: unreadable, expected a PNG, JPEG or TIFF image")
    if image.dtype == np.uint16:
        # 16-bit PNG/TIFF: keep the top 8 bits.
        image = (image >> 8).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise DataError(f"image {path}: pixel type {image.dtype}, expected 8 or 16 bit")
    if image.ndim == 2 or image.shape[2] == 1:
        warnings.warn(
            f"image {path}: grayscale, converted to RGB", ImageConversionWarning, stacklevel=2
        )
        image = cv2.cvtColor(image.reshape(image.shape[:2]), cv2.COLOR_GRAY2RGB)
    elif image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    elif image.shape[2] == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    else:
        raise DataError(f"image {path}: {image.shape[2]} channels, expected 1, 3 or 4")
    if expected_size is not None and tuple(image.shape[:2]) != tuple(expected_size):
        height, width = expected_size
        warnings.warn(
            f"image {path}: {image.shape[1]}x{image.shape[0]} (WxH), resized to the "
            f"sequence's {width}x{height}",
            ImageConversionWarning,
            stacklevel=2,
        )
        image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(image)


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """(H, W) of an image file (decodes it; used once per sequence)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ImageConversionWarning)
        return tuple(read_image(path).shape[:2])
