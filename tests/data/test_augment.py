"""Augmentation: the one-pass colour jitter equals its stepwise definition; the image and
point steps of the cross-scene config (hue, crop-resize, gamma, dropout, jitter) do what
they say."""

import numpy as np

from lcpr_jax.data.augment import (
    LUMA,
    augment_image,
    augment_points,
    crop_resize,
    drop_and_jitter_points,
    hue_matrix,
    jitter_colour,
)


def _stepwise(image, rng, strength):
    b, c, s = rng.uniform(1 - strength, 1 + strength, size=3)
    img = image.astype(np.float32) * b
    mean = (img @ LUMA).mean()
    img = (img - mean) * c + mean
    gray = (img @ LUMA)[..., None]
    return np.clip(gray + (img - gray) * s, 0.0, 255.0)


def test_jitter_matches_stepwise_definition():
    image = np.random.default_rng(0).integers(0, 256, (9, 11, 3), dtype=np.uint8)
    for seed in range(5):
        got = jitter_colour(image, np.random.default_rng(seed), 0.4)
        want = _stepwise(image, np.random.default_rng(seed), 0.4)
        np.testing.assert_allclose(got, want, atol=1e-3)
    np.testing.assert_allclose(
        jitter_colour(image, np.random.default_rng(1), 0.0), image, atol=1e-3
    )


def test_points_rotation_and_shift_bounds():
    pts = np.random.default_rng(0).uniform(-30, 30, (200, 3)).astype(np.float32)
    for seed in range(10):
        out = augment_points(pts, np.random.default_rng(seed), 10.0, 0.5)
        # Fit the rigid motion back: yaw within 10 degrees, shift within 0.5 m, z untouched.
        centre_in, centre_out = pts[:, :2].mean(0), out[:, :2].mean(0)
        a, b = pts[:, :2] - centre_in, out[:, :2] - centre_out
        yaw = np.degrees(np.arctan2((a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum(), (a * b).sum()))
        c, s = np.cos(np.radians(yaw)), np.sin(np.radians(yaw))
        shift = centre_out - np.array([[c, -s], [s, c]]) @ centre_in
        assert abs(yaw) <= 10.0 + 1e-3 and np.abs(shift).max() <= 0.5 + 1e-3
        np.testing.assert_array_equal(out[:, 2], pts[:, 2])


def _image(seed=0, shape=(12, 16, 3)):
    return np.random.default_rng(seed).integers(0, 256, shape).astype(np.float32)


def test_hue_rotation_keeps_luma_and_a_full_turn_is_identity():
    img = _image()
    for turns in (0.03, -0.2, 0.5):
        out = img @ hue_matrix(turns)
        np.testing.assert_allclose(out @ LUMA, img @ LUMA, atol=1e-2)
    np.testing.assert_allclose(img @ hue_matrix(1.0), img, atol=1e-2)
    assert not np.allclose(img @ hue_matrix(0.25), img, atol=1.0)


def test_crop_resize_full_window_is_identity_and_a_half_window_magnifies():
    img = _image()
    np.testing.assert_allclose(crop_resize(img, 0.0, 0.0, 1.0), img, atol=1e-4)
    # A horizontal ramp: the left half, stretched, spans half the range at half the slope.
    ramp = np.tile(np.arange(16, dtype=np.float32)[None, :, None], (4, 1, 3))
    out = crop_resize(ramp, 0.0, 0.0, 0.5)
    slope = np.diff(out[0, 2:-2, 0])
    np.testing.assert_allclose(slope, 0.5, atol=1e-4)
    assert out.shape == ramp.shape and out.max() <= 8.0


def test_augment_image_steps_off_at_zero_and_jitter_alone_matches_jitter_colour():
    img = _image()
    off = {"crop": 0, "colour_jitter": 0, "gamma": 0, "hue": 0, "blur": 0, "noise": 0}
    np.testing.assert_array_equal(augment_image(img, np.random.default_rng(0), off), img)
    only_jitter = {**off, "colour_jitter": 0.3}
    np.testing.assert_array_equal(
        augment_image(img, np.random.default_rng(4), only_jitter),
        jitter_colour(img, np.random.default_rng(4), 0.3),
    )
    every = {"crop": 0.1, "colour_jitter": 0.2, "gamma": 0.2, "hue": 0.03, "blur": 1.0,
             "noise": 4.0}  # fmt: skip
    outs = [augment_image(img, np.random.default_rng(s), every) for s in range(4)]
    for out in outs:
        assert out.dtype == np.float32 and out.shape == img.shape
        assert out.min() >= 0.0 and out.max() <= 255.0
        assert not np.allclose(out, img, atol=0.5)
    assert not np.allclose(outs[0], outs[1])
    np.testing.assert_array_equal(outs[2], augment_image(img, np.random.default_rng(2), every))


def test_gamma_keeps_black_and_white():
    img = np.zeros((2, 2, 3), np.float32)
    img[0] = 255.0
    out = augment_image(img, np.random.default_rng(0), {"gamma": 0.5})
    np.testing.assert_allclose(out, img, atol=1e-3)


def test_point_dropout_refills_with_kept_points_and_jitter_is_bounded():
    pts = np.random.default_rng(0).uniform(-30, 30, (500, 3)).astype(np.float32)
    out = drop_and_jitter_points(pts, np.random.default_rng(1), 0.5, 0.0)
    assert out.shape == pts.shape
    rows = {tuple(p) for p in pts}
    assert all(tuple(p) in rows for p in out)  # every slot holds an original point
    assert len({tuple(p) for p in out}) < len(pts)  # some were dropped and refilled
    jit = drop_and_jitter_points(pts, np.random.default_rng(2), 0.0, 0.02)
    moved = np.abs(jit - pts)
    assert moved.max() <= 0.06 + 1e-6 and moved.mean() > 0.005
    np.testing.assert_array_equal(drop_and_jitter_points(pts, np.random.default_rng(3), 0, 0), pts)
