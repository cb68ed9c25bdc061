"""model.image_standardise: each image standardised over its own pixels before the image branch."""

import jax
import numpy as np

from configs import default
from lcpr_jax.models import build_model
from lcpr_jax.models.lcpr import standardise_per_image
from lcpr_jax.train import state


def test_each_image_and_channel_gets_mean_zero_std_one():
    rng = np.random.default_rng(0)
    images = rng.normal(3.0, 2.0, size=(2, 8, 12, 3)).astype(np.float32)
    images[1] *= 0.1  # a dark frame
    out = np.asarray(standardise_per_image(images))
    np.testing.assert_allclose(out.mean(axis=(1, 2)), 0.0, atol=1e-5)
    np.testing.assert_allclose(out.std(axis=(1, 2)), 1.0, atol=1e-4)


def _descriptors(standardise: bool, images, points, variables=None):
    """Descriptors of the tiny network (eval mode: frames independent), one compiled call;
    with `variables` None it initialises them (standardising adds no parameter, so the
    variables of one setting serve the other). Returns (descriptors, variables)."""
    config = default.get_config("tiny")
    config.model.image_standardise = standardise
    model = build_model(config.model)
    if variables is None:
        variables = state.init_variables(
            model, jax.random.PRNGKey(0), config.data.image_size, config.data.num_points
        )
    return np.asarray(jax.jit(model.apply)(variables, images, points)), variables


def test_descriptor_ignores_a_change_of_exposure_only_when_standardising():
    config = default.get_config("tiny")
    h, w = config.data.image_size
    rng = np.random.default_rng(1)
    images = rng.uniform(-1, 1, size=(2, h, w, 3)).astype(np.float32)
    points = rng.normal(0, 0.2, size=(2, config.data.num_points, 3)).astype(np.float32)
    # Dusk: darker, with another white balance (a gain and an offset per channel).
    dusk = images * np.float32([0.4, 0.5, 0.7]) - np.float32([0.6, 0.5, 0.3])
    # Both exposures in one batch: rows 0-1 by day, 2-3 at dusk, the same points.
    both, twice = np.concatenate([images, dusk]), np.concatenate([points, points])
    same, variables = _descriptors(True, both, twice)
    np.testing.assert_allclose(same[:2], same[2:], atol=1e-3)  # float32 rounding only
    moved, _ = _descriptors(False, both, twice, variables)
    assert np.abs(moved[:2] - moved[2:]).max() > 1e-2
