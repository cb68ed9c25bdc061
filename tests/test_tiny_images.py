"""Tiny images: unit descriptors that ignore brightness and contrast, and see the layout."""

from __future__ import annotations

import numpy as np

from lcpr_jax.handcrafted.tiny_images import SIZE, describe_many


def test_descriptors_are_unit_and_blind_to_brightness_and_contrast():
    rng = np.random.default_rng(0)
    scene = rng.uniform(60, 160, (1, 96, 320, 3))
    darker = 0.5 * scene + 10  # a dimmer exposure of the same view
    other = rng.uniform(60, 160, (1, 96, 320, 3))
    d = describe_many(np.concatenate([scene, darker, other]).astype(np.uint8))
    assert d.shape == (3, SIZE[0] * SIZE[1]) and d.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, rtol=1e-5)
    assert d[0] @ d[1] > 0.99  # the same view however lit
    assert abs(d[0] @ d[2]) < 0.3  # another view


def test_a_uniform_image_is_the_zero_vector():
    d = describe_many(np.full((2, 64, 192, 3), 128, np.uint8))
    assert not np.any(d)
