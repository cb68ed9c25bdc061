"""data.range_image: training steps and embedding feed overlap_transformer the cached range
images; other models refuse them with a sentence."""

import jax
import numpy as np
import pytest

from configs import default
from lcpr_jax.data.cache import write_sequence_cache
from lcpr_jax.embed import embed_sequence
from lcpr_jax.errors import ConfigError
from lcpr_jax.models import build_model
from lcpr_jax.ops.range_image import project_batch
from lcpr_jax.train import state, steps


def _config():
    config = default.get_config("tiny+overlap_transformer")
    config.data.num_points = 64
    return config


def test_train_step_reads_the_range_images_of_the_batch():
    config = _config()
    model = build_model(config.model)
    variables = state.init_variables(
        model, jax.random.PRNGKey(0), config.data.image_size, config.data.num_points
    )
    train_state = state.create_train_state(model, variables, state.make_optimizer(config.train, 5))
    step = jax.jit(steps.make_train_step(config, state.make_schedule(config.train, 5)))
    rng = np.random.default_rng(0)
    h, w = config.data.image_size
    r = config.data.range_image
    b, t = 2, 2 + config.data.num_negatives
    batch = {
        "images": rng.normal(size=(b, t, h, w, 3)).astype(np.float32),
        "points": rng.normal(0, 0.2, size=(b, t, 64, 3)).astype(np.float32),
        "range_images": rng.uniform(1, 40, size=(b, t, r.height, r.width)).astype(np.float32),
    }
    key = jax.random.PRNGKey(1)
    _, with_ranges = step(train_state, batch, key)
    other = dict(batch, points=batch["points"][::-1])
    _, other_points = step(train_state, other, key)
    # The loss comes from the range images alone, whatever the resampled points.
    np.testing.assert_allclose(float(other_points["loss"]), float(with_ranges["loss"]), rtol=1e-5)
    other = dict(batch, range_images=batch["range_images"][::-1])
    _, other_ranges = step(train_state, other, key)
    assert abs(float(other_ranges["loss"]) - float(with_ranges["loss"])) > 1e-6


def test_embedding_uses_the_cached_range_images(tmp_path):
    config = _config()
    d = config.data
    model = build_model(config.model)
    variables = state.init_variables(model, jax.random.PRNGKey(0), d.image_size, d.num_points)
    rng = np.random.default_rng(0)
    n = 5
    points = rng.uniform(-30, 30, size=(n, d.num_points, 3)).astype(np.float32)
    cache = write_sequence_cache(
        tmp_path / "00",
        rng.integers(0, 256, size=(n, *d.image_size, 3), dtype=np.uint8),
        points,
        np.zeros((n, 3)),
        np.arange(n, dtype=np.float64),
        {"sequence": "00"},
    )
    r = d.range_image
    params = dict(height=r.height, width=r.width, fov_up=r.fov_up, fov_down=r.fov_down)
    cache.range_images = project_batch(points, max_range=r.max_range, **params)
    from_cache = embed_sequence(model, variables, cache, d, batch_size=2, progress=False)
    d.range_image.height = 0  # the network projects the resampled points itself
    from_points = embed_sequence(model, variables, cache, d, batch_size=2, progress=False)
    np.testing.assert_allclose(from_cache, from_points, atol=1e-5)
    d.range_image.height = params["height"]
    cache.range_images = cache.range_images[::-1].copy()  # frame order now reversed
    reversed_ = embed_sequence(model, variables, cache, d, batch_size=2, progress=False)
    np.testing.assert_allclose(reversed_, from_points[::-1], atol=1e-5)


def test_models_without_range_image_input_refuse_them():
    config = default.get_config("tiny")
    config.data.range_image.height, config.data.range_image.width = 16, 90
    with pytest.raises(ConfigError, match=r"data.range_image.height=16: model.name='lcpr' takes"):
        steps.make_train_step(config, state.make_schedule(config.train, 5))
