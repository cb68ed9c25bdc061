"""Training augmentation on raw frames: scan yaw + translation (metres), image colour jitter."""

from __future__ import annotations

import numpy as np

from lcpr_jax.errors import ConfigError

# data.augment_* key -> (lowest, highest, whether the highest is allowed); None: unbounded.
# A crop or point dropout of 1 would leave an empty window or no point; a colour jitter
# above 1 can scale brightness below zero.
_AUGMENT_RANGES = {
    "augment_yaw_deg": (0.0, None, True),
    "augment_translation_m": (0.0, None, True),
    "augment_color_jitter": (0.0, 1.0, True),
    "augment_crop": (0.0, 1.0, False),
    "augment_gamma": (0.0, None, True),
    "augment_hue": (0.0, None, True),
    "augment_blur": (0.0, None, True),
    "augment_noise": (0.0, None, True),
    "augment_point_dropout": (0.0, 1.0, False),
    "augment_point_jitter": (0.0, None, True),
}


def check_augment_settings(data_config) -> None:
    """ConfigError naming the first `data.augment_*` value outside its range (0 is off)."""
    for key, (low, high, high_allowed) in _AUGMENT_RANGES.items():
        value = float(data_config.get(key, 0.0))
        above = high is not None and (value > high or (value == high and not high_allowed))
        if not value >= low or above:  # `not >=` also refuses NaN
            if high is None:
                expected = f"{low:g} (off) or more"
            else:
                expected = f"a value in [{low:g}, {high:g}{']' if high_allowed else ')'}"
            raise ConfigError(f"data.{key}={value}: expected {expected}")


def augment_points(
    points: np.ndarray, rng: np.random.Generator, yaw_deg: float, translation_m: float
) -> np.ndarray:
    """float32 `[P, 3]` metres -> rotated about z by U(-yaw, yaw) and shifted in x, y by
    U(-t, t) each. Applied before dividing by point_scale, so `translation_m` is metres."""
    yaw = np.deg2rad(rng.uniform(-yaw_deg, yaw_deg))
    shift = rng.uniform(-translation_m, translation_m, size=2)
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], np.float32)
    out = points.astype(np.float32) @ rot.T
    out[:, :2] += shift.astype(np.float32)
    return out


LUMA = np.array([0.299, 0.587, 0.114], np.float32)


def jitter_colour(image: np.ndarray, rng: np.random.Generator, strength: float) -> np.ndarray:
    """uint8 or float `[H, W, 3]` RGB in [0, 255] -> float32 `[H, W, 3]` in [0, 255] with
    brightness, contrast and saturation each scaled by U(1 - s, 1 + s).

    Brightness (x b), contrast (about the mean gray level g) and saturation (about each
    pixel's gray value) compose to one affine map, so it costs one pass:
    out = s b c x + (1 - s) b c gray(x) + (1 - c) b g.
    """
    img = image.astype(np.float32)
    brightness, contrast, saturation = rng.uniform(1 - strength, 1 + strength, size=3)
    gray = img @ LUMA
    bc = brightness * contrast
    offset = (1 - contrast) * brightness * float(gray.mean())
    img *= np.float32(saturation * bc)
    img += (np.float32((1 - saturation) * bc) * gray + np.float32(offset))[..., None]
    return np.clip(img, 0.0, 255.0, out=img)


# YIQ: luma plus two chroma axes; a hue shift is a rotation of the chroma plane.
_RGB_TO_YIQ = np.array(
    [[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]], np.float32
)
_YIQ_TO_RGB = np.linalg.inv(_RGB_TO_YIQ).astype(np.float32)


def hue_matrix(turns: float) -> np.ndarray:
    """float32 `[3, 3]` acting on RGB rows (`rgb @ M`): rotates the hue by `turns` of a full
    circle, keeping luma (0.299 R + 0.587 G + 0.114 B) unchanged."""
    a = 2.0 * np.pi * turns
    c, s = np.cos(a), np.sin(a)
    rot = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]], np.float32)
    return (_YIQ_TO_RGB @ rot @ _RGB_TO_YIQ).T.astype(np.float32)


def crop_resize(image: np.ndarray, top: float, left: float, scale: float) -> np.ndarray:
    """float32 `[H, W, C]` -> the window of `scale` x the size starting at fractional corner
    (top, left) (each in [0, 1 - scale]), resized back to `[H, W, C]` bilinearly."""
    h, w = image.shape[:2]
    ys = (top + scale * (np.arange(h) + 0.5) / h) * h - 0.5
    xs = (left + scale * (np.arange(w) + 0.5) / w) * w - 0.5
    ys, xs = np.clip(ys, 0, h - 1), np.clip(xs, 0, w - 1)
    y0, x0 = np.floor(ys).astype(int), np.floor(xs).astype(int)
    y1, x1 = np.minimum(y0 + 1, h - 1), np.minimum(x0 + 1, w - 1)
    fy, fx = (ys - y0)[:, None, None], (xs - x0)[None, :, None]
    top_row = image[y0][:, x0] * (1 - fx) + image[y0][:, x1] * fx
    bottom_row = image[y1][:, x0] * (1 - fx) + image[y1][:, x1] * fx
    return (top_row * (1 - fy) + bottom_row * fy).astype(np.float32)


def augment_image(image: np.ndarray, rng: np.random.Generator, settings) -> np.ndarray:
    """uint8 or float `[H, W, 3]` RGB in [0, 255] -> float32 in [0, 255], each step drawn
    from `rng` and skipped where its setting is 0:

    - crop: a window of U(1 - crop, 1) of the size at a random place, resized back;
    - colour_jitter: brightness, contrast, saturation (`jitter_colour`);
    - gamma: x = 255 (x / 255) ** g with log g ~ U(-gamma, gamma);
    - hue: a hue rotation of U(-hue, hue) turns;
    - blur: with probability 1/2, a Gaussian blur of sigma U(0, blur) pixels;
    - noise: Gaussian pixel noise of sigma U(0, noise) (0-255 units).

    `settings` has those keys (attributes of a ConfigDict or a dict's items).
    """
    get = settings.get
    img = np.asarray(image, np.float32)
    crop = float(get("crop", 0.0))
    if crop > 0:
        scale = rng.uniform(1.0 - crop, 1.0)
        top, left = rng.uniform(0.0, 1.0 - scale, size=2)
        img = crop_resize(img, top, left, scale)
    if float(get("colour_jitter", 0.0)) > 0:
        img = jitter_colour(img, rng, float(get("colour_jitter")))
    gamma = float(get("gamma", 0.0))
    if gamma > 0:
        g = np.exp(rng.uniform(-gamma, gamma))
        img = np.float32(255.0) * np.power(np.clip(img, 0, 255) / np.float32(255.0), np.float32(g))
    hue = float(get("hue", 0.0))
    if hue > 0:
        img = img @ hue_matrix(rng.uniform(-hue, hue))
    blur = float(get("blur", 0.0))
    if blur > 0 and rng.random() < 0.5:
        from scipy.ndimage import gaussian_filter

        img = gaussian_filter(img, sigma=(rng.uniform(0, blur),) * 2 + (0,), mode="nearest")
    noise = float(get("noise", 0.0))
    if noise > 0:
        img = img + rng.normal(0.0, rng.uniform(0, noise), img.shape).astype(np.float32)
    return np.clip(img, 0.0, 255.0).astype(np.float32, copy=False)


def drop_and_jitter_points(
    points: np.ndarray, rng: np.random.Generator, dropout: float, jitter_m: float
) -> np.ndarray:
    """float32 `[P, 3]` metres -> `[P, 3]`: each point dropped with probability U(0, dropout)
    and its slot refilled with a copy of a kept point (the count stays P), then every
    coordinate moved by N(0, jitter_m) clipped to +-3 jitter_m."""
    out = np.asarray(points, np.float32).copy()
    n = len(out)
    if dropout > 0 and n > 1:
        dropped = rng.random(n) < rng.uniform(0.0, dropout)
        kept = np.flatnonzero(~dropped)
        if len(kept) == 0:
            kept = np.array([0])
        out[dropped] = out[rng.choice(kept, int(dropped.sum()))]
    if jitter_m > 0:
        noise = rng.normal(0.0, jitter_m, out.shape)
        out += np.clip(noise, -3 * jitter_m, 3 * jitter_m).astype(np.float32)
    return out
