"""OverlapTransformer: shapes, normalisation, yaw invariance by whole columns, one training run."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lcpr_jax.models.baselines import OverlapTransformer
from lcpr_jax.ops.range_image import project_batch
from tests.models.baselines import helpers

H, W = 16, 90
MODEL = OverlapTransformer(
    height=H,
    width=W,
    conv_dims=(8, 16, 16, 32, 32),
    conv_kernels=(5, 3, 3, 3, 1),
    conv_strides=(1, 2, 2, 2, 2),
    token_dim=32,
    num_heads=2,
    mlp_dim=64,
    vlad_input_dim=64,
    num_clusters=8,
    output_dim=24,
)


def _scan(batch, seed, turn_columns=0):
    """Points at pixel-centre directions (so rounding cannot move them across a pixel),
    turned by `turn_columns` * 360/W degrees about z; float32 `[B, N, 3]` / 50."""
    rng = np.random.default_rng(seed)
    n = helpers.NUM_POINTS
    cols = rng.integers(0, W, (batch, n))
    rows = rng.integers(0, H, (batch, n))
    yaw = np.deg2rad(180.0 - (cols + 0.5) * 360.0 / W)
    pitch = np.deg2rad(3.0 - (rows + 0.5) * 28.0 / H)
    r = rng.uniform(2.0, 45.0, (batch, n))
    pts = np.stack([r * np.cos(pitch) * np.cos(yaw), r * np.cos(pitch) * np.sin(yaw)], -1)
    angle = turn_columns * 2 * np.pi / W
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    xy = pts @ rot.T
    out = np.concatenate([xy, (r * np.sin(pitch))[..., None]], -1) / 50.0
    return jnp.asarray(out.astype(np.float32))


@pytest.fixture(scope="module")
def setup():
    images, _ = helpers.random_inputs(6)
    points = _scan(6, 0)
    return images, points, helpers.init(MODEL, images, points), helpers.eval_fn(MODEL)


def test_descriptor_shape_norm_and_range_image(setup):
    images, points, variables, run = setup
    desc, parts = run(variables, images, points)
    assert desc.shape == (6, 24) and desc.dtype == np.float32
    helpers.assert_unit_norm(desc)
    np.testing.assert_array_equal(parts["points"], desc)
    image = MODEL.range_image(points)
    expected = project_batch(np.asarray(points) * 50.0, height=H, width=W)
    np.testing.assert_allclose(np.asarray(image), expected, rtol=1e-5)


@pytest.mark.parametrize("turn", [1, 7, -30])
def test_invariant_to_yaw_turns_by_whole_columns(setup, turn):
    images, points, variables, run = setup
    desc, _ = run(variables, images, points)
    turned, _ = run(variables, images, _scan(6, 0, turn_columns=turn))
    np.testing.assert_allclose(turned, desc, atol=1e-5)
    other, _ = run(variables, images, _scan(6, 1))
    assert np.abs(np.asarray(other) - np.asarray(desc)).max() > 1e-3


def test_training_steps_lower_the_triplet_loss(setup):
    images, points, variables, _ = setup
    losses = helpers.triplet_losses(MODEL, variables, images, points)
    assert losses[0] > 0 and losses[-1] < losses[0]


def test_given_range_images_replace_the_projection_of_the_points(setup):
    images, points, variables, _ = setup
    apply = jax.jit(lambda v, i, p, r=None: MODEL.apply(v, i, p, range_images=r))
    desc = apply(variables, images, points)
    ranges = jnp.asarray(project_batch(np.asarray(points) * 50.0, height=H, width=W))
    np.testing.assert_allclose(apply(variables, images, points, ranges), desc, atol=1e-5)
    # The points are then ignored: the range image (of the full scan) is the input.
    other = apply(variables, images, _scan(6, 1), ranges)
    np.testing.assert_allclose(other, desc, atol=1e-5)
    with pytest.raises(ValueError, match=r"range images \(16, 45\): expected \(16, 90\)"):
        apply(variables, images, points, ranges[:, :, :45])
