"""Shared helpers of the model tests: the project config and random network inputs."""

import jax.numpy as jnp
import numpy as np

from configs.default import get_config  # noqa: F401 (the model tests' config)


def random_inputs(config, batch: int, seed: int):
    """(images `[B, H, W, 3]`, points `[B, N, 3]`) float32 like model_inputs makes them."""
    rng = np.random.default_rng(seed)
    height, width = config.data.image_size
    images = rng.standard_normal((batch, height, width, 3)).astype(np.float32)
    # A LiDAR-like spread: +-50 m horizontally, a few metres vertically, over point_scale.
    points = rng.uniform(-1.0, 1.0, (batch, config.data.num_points, 3)).astype(np.float32)
    points[..., 2] *= 0.05
    return jnp.asarray(images), jnp.asarray(points)


def random_variables(model, images, points, seed: int):
    """A variables tree of `model` filled with seeded NumPy values (no XLA init compile).

    Kernels ~ N(0, 1/fan_in); biases, LayerNorm/BN offsets and NeXtVLAD centres
    ~ N(0, 0.1); scales and running variances ~ U(0.5, 1.5); running means
    ~ N(0, 0.1), so BatchNorm in eval mode is not the identity.
    """
    import jax

    shapes = jax.eval_shape(model.init, jax.random.key(0), images, points)
    rng = np.random.default_rng(seed)

    def fill(path, leaf):
        name = path[-1].key
        shape = leaf.shape
        if name == "kernel":
            fan_in = int(np.prod(shape[:-1])) if len(shape) > 1 else 1
            value = rng.standard_normal(shape) / np.sqrt(fan_in)
        elif name in ("scale", "var"):
            value = rng.uniform(0.5, 1.5, shape)
        else:
            value = 0.1 * rng.standard_normal(shape)
        return jnp.asarray(value, jnp.float32)

    return jax.tree_util.tree_map_with_path(fill, shapes)
