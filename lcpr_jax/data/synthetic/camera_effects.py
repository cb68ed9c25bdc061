"""What a real camera does to the rendered light: `--sensor real` images.

Auto exposure and white balance that differ between passes (and a little between frames),
a tone curve with the contrast and saturation of KITTI's colour camera, glare around bright
sky and sun, vignetting, motion blur growing toward the image sides (forward motion), and
shot plus read noise per channel.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Look:
    """One pass's camera settings: exposure gain and white-balance gains (R, G, B)."""

    exposure: float
    white_balance: tuple


def pass_look(seed: int, pass_number: int) -> Look:
    """The auto exposure and white balance one pass settled on (same arguments, same look)."""
    rng = np.random.default_rng([seed, 606, pass_number])
    wb = (rng.uniform(0.9, 1.1), 1.0, rng.uniform(0.9, 1.1))
    return Look(float(rng.uniform(0.8, 1.25)), tuple(float(v) for v in wb))


SATURATION, CONTRAST, MID = 1.45, 1.7, 0.45
# Auto exposure: the gain brings the metered mean light (the lower two thirds of the image
# weigh twice) toward METER_TARGET, partly (AE_STRENGTH) and within the sensor's gain range;
# a night street stays dark at the top gain.
METER_TARGET, AE_STRENGTH, AE_GAIN = 0.37, 0.8, (0.5, 3.0)


def auto_gain(img: np.ndarray) -> float:
    """Auto-exposure gain for linear light `img` [H, W, 3]."""
    h = img.shape[0]
    sample = img[::4, ::4].mean(axis=2)
    weight = np.where(np.arange(sample.shape[0]) * 4 >= h // 3, 2.0, 1.0)[:, None]
    meter = float((sample * weight).sum() / (weight.sum() * sample.shape[1]))
    gain = (METER_TARGET / max(meter, 1e-4)) ** AE_STRENGTH
    return float(np.clip(gain, *AE_GAIN))


@functools.lru_cache(maxsize=4)
def _weights(h: int, w: int, blur_px: int):
    """Per-pixel weights [H, W, 1] of the sharp and the motion-blurred image, vignetting
    (cos^4-like fall-off to the corners) folded in; blur grows toward the sides."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = (((xx - w / 2) / (w / 2)) ** 2 + ((yy - h / 2) / (w / 2)) ** 2) * 0.6
    vignette = 1.0 - 0.25 * r2
    side = (np.abs(xx - w / 2) / (w / 2)) ** 2 if blur_px else np.zeros_like(xx)
    return ((1 - side) * vignette)[..., None], (side * vignette)[..., None]


def develop(
    colour: np.ndarray, image_size, look: Look, rng, blur_px: int = 2, rain: float = 0.0
) -> np.ndarray:
    """RGB uint8 [H, W, 3] from rendered linear light `colour` [H * W, 3] (0-1); `rain`
    (0-1) adds falling streaks and blurred droplets on the lens."""
    import cv2

    h, w = image_size
    img = colour.reshape(h, w, 3).astype(np.float32)
    # The pass's exposure bias on top of the auto exposure, with a per-frame jitter.
    gain = look.exposure * auto_gain(img) * float(np.exp(rng.normal(0.0, 0.05)))
    # Exposure, white balance, then a tone curve with more saturation and contrast than the
    # flat shading (KITTI's colour camera), as one affine colour transform.
    grey = np.full((3, 3), 1.0 / 3.0)
    tone = CONTRAST * (SATURATION * np.eye(3) + (1 - SATURATION) * grey)
    matrix = np.zeros((3, 4))
    matrix[:, :3] = tone * (gain * np.asarray(look.white_balance))[None, :]
    matrix[:, 3] = MID * (1 - CONTRAST)
    img = cv2.transform(img, matrix)
    # Glare: light above the sensor's range spreads around the bright area.
    if img.max() > 1.0:
        over = np.maximum(img - np.float32(1.0), np.float32(0.0))
        img += cv2.GaussianBlur(over, (0, 0), sigmaX=max(w / 80.0, 1.0))
    # Motion blur of forward driving (the image flows outward, more at the sides), and
    # vignetting, by the cached weights.
    sharp, blurred = _weights(h, w, int(blur_px))
    if blur_px:
        img = img * sharp + cv2.blur(img, (2 * int(blur_px) + 1, 1)) * blurred
    else:
        img = img * sharp
    if rain:
        img = _rain(img, rng, rain)
    # Shot noise (grows with the signal) plus read noise in 8-bit units; one draw a pixel
    # for its three channels (a draw per channel costs three times the time).
    np.clip(img, 0.0, 1.0, out=img)
    img *= np.float32(255.0)
    noise = rng.standard_normal((h, w, 1), np.float32)
    img += noise * (np.float32(2.5) + np.float32(0.035) * img) + np.float32(0.5)
    np.clip(img, 0.0, 255.0, out=img)
    return img.astype(np.uint8)


def _rain(img: np.ndarray, rng, rain: float) -> np.ndarray:
    """Falling streaks (sparse points smeared downward) and a few out-of-focus droplets."""
    import cv2

    h, w = img.shape[:2]
    seeds = (rng.random((h, w), np.float32) > 1.0 - 0.004 * rain).astype(np.float32)
    streaks = cv2.blur(seeds, (1, max(h // 12, 3))) * np.float32(2.5)
    img = img + streaks[..., None] * np.float32(0.25)
    for _ in range(int(6 * rain)):
        x, y = int(rng.integers(w)), int(rng.integers(h))
        radius = int(rng.integers(max(h // 30, 2), max(h // 10, 3)))
        x0, x1, y0, y1 = (
            max(x - radius, 0),
            min(x + radius, w),
            max(y - radius, 0),
            min(y + radius, h),
        )
        patch = img[y0:y1, x0:x1]
        img[y0:y1, x0:x1] = cv2.GaussianBlur(patch, (0, 0), radius / 2.0) * np.float32(1.08)
    return img
