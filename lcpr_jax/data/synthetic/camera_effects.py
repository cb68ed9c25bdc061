"""What a real camera does to the rendered light: `--sensor real` images.

Auto exposure and white balance that differ between passes (and a little between frames),
a tone curve with the contrast and saturation of KITTI's colour camera, glare around bright
sky and sun, vignetting, motion blur growing toward the image sides (forward motion), and
shot plus read noise per channel.
"""

from __future__ import annotations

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


def develop(colour: np.ndarray, image_size, look: Look, rng, blur_px: float = 2.0) -> np.ndarray:
    """RGB uint8 [H, W, 3] from rendered linear light `colour` [H * W, 3] (0-1)."""
    import cv2

    h, w = image_size
    img = colour.reshape(h, w, 3).astype(np.float32)
    gain = look.exposure * float(np.exp(rng.normal(0.0, 0.05)))  # per-frame exposure jitter
    img = img * (np.float32(gain) * np.asarray(look.white_balance, np.float32))
    # Glare: light above the sensor's range spreads around the bright area.
    over = np.maximum(img - 0.95, 0.0)
    if over.any():
        img = img + cv2.GaussianBlur(over, (0, 0), sigmaX=max(w / 80.0, 1.0)) * 1.5
    # Tone curve: more contrast and saturation than the flat shading (KITTI's colour camera).
    grey = img.mean(axis=2, keepdims=True)
    img = grey + (img - grey) * np.float32(1.45)
    img = 0.45 + (img - 0.45) * np.float32(1.7)
    # Vignetting: cos^4-like fall-off to the corners.
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - w / 2) / (w / 2)) ** 2 * 0.6 + ((yy - h / 2) / (w / 2)) ** 2 * 0.6
    img = img * (1.0 - 0.25 * r2)[..., None]
    # Motion blur of forward driving: the image flows outward, more at the sides.
    k = int(round(blur_px)) * 2 + 1
    if k > 1:
        blurred = cv2.blur(img, (k, 1))
        side = (np.abs(xx - w / 2) / (w / 2)) ** 2
        img = img + (blurred - img) * side[..., None]
    # Shot noise (grows with the signal) plus read noise, per channel, in 8-bit units.
    img = np.clip(img, 0.0, 1.0) * np.float32(255.0)
    sigma = np.sqrt(np.float32(0.6) * img + np.float32(4.0))
    img = img + rng.standard_normal(img.shape, np.float32) * sigma + np.float32(0.5)
    return np.clip(img, 0.0, 255.0).astype(np.uint8)
