"""model.point_turns: a network describes the cloud turned about the sensor by 0, 360 / T,
2 * 360 / T, ... degrees and averages the descriptors (not in the paper). With T = 2 a
revisit driven the other way, whose cloud is the first one turned by about 180 degrees,
gets the same point descriptor; the point side then runs T times
(docs/cross_scene.md, "Two turns of the cloud"). LCPR, pointnetvlad and late_fusion take it."""

import jax
import jax.numpy as jnp
import numpy as np

from lcpr_jax.errors import checked_count
from lcpr_jax.models.added_keys import model_value


def checked_point_turns(model_config) -> int:
    """model.point_turns (1 when unset); ConfigError unless it is an integer >= 1 (the
    check eval.point_draws has)."""
    return checked_count(model_value(model_config, "point_turns"), "model.point_turns")


def turned_copies(points: jax.Array, turns: int) -> jax.Array:
    """`[B, N, C]` -> `[turns * B, N, C]`: the clouds turned about the vertical axis through
    the sensor by 0, 360 / turns, 2 * 360 / turns, ... degrees, turn-major (copy t of cloud b
    at row t * B + b). Half and quarter turns are exact: their cosines and sines are snapped
    to -1, 0 and 1, so they only swap and negate coordinates."""
    if turns == 1:
        return points
    angles = 2.0 * np.pi * np.arange(turns) / turns
    snap = lambda v: np.where(np.abs(v) < 1e-12, 0.0, v).astype(np.float32)  # noqa: E731
    cos, sin = snap(np.cos(angles)), snap(np.sin(angles))
    x, y, rest = points[..., 0], points[..., 1], points[..., 2:]
    turned = [
        jnp.concatenate([(c * x - s * y)[..., None], (s * x + c * y)[..., None], rest], axis=-1)
        for c, s in zip(cos, sin, strict=True)
    ]
    return _turn_major(jnp.stack(turned))


def copies_over_turns(values: jax.Array, turns: int) -> jax.Array:
    """`[B, ...]` -> `[turns * B, ...]`: `turns` copies, turn-major (as turned_copies), for a
    part that does not turn (the image tokens the fusion branch meets each turned cloud with)."""
    if turns == 1:
        return values
    return _turn_major(jnp.broadcast_to(values[None], (turns,) + values.shape))


def _turn_major(stacked: jax.Array) -> jax.Array:
    """`[turns, B, ...]` -> `[turns * B, ...]`. A reshape, not a concatenation along the
    batch: under a symbolic batch jax2onnx gives the concatenation of copies of `[b, ...]`
    the batch b (not turns * b), and the ONNX export then breaks."""
    return stacked.reshape((-1,) + stacked.shape[2:])


def mean_over_turns(values: jax.Array, turns: int) -> jax.Array:
    """`[turns * B, ...]` (turn-major, as turned_copies) -> `[B, ...]`, the mean over turns."""
    if turns == 1:
        return values
    return jnp.mean(values.reshape((turns, -1) + values.shape[1:]), axis=0)
