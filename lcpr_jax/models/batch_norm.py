"""BatchNorm as cheaper equivalents: eval-mode folding, and one train-mode fused tail.

In eval mode a BatchNorm is the per-feature affine map `x * a + b` with
`a = scale / sqrt(var + eps)` and `b = bias - mean * a` (running statistics), so it can be
folded into the kernel of a bias-free product before it (`bn(x @ W) = x @ (W * a) + b`) or
after it (`bn(x) @ W = x @ (a[:, None] * W) + b @ W`): the same function up to rounding,
without the element-wise passes. In training the modules run unchanged, except each
grouping stage's last BatchNorm + ReLU + max over neighbours (`batch_norm_relu_max`, a
custom VJP with the same forward, used by point_embed.GroupMaxBatchNorm on one device).
"""

from functools import partial

import flax.linen as nn
import jax
import jax.numpy as jnp
from jax import lax


def bn_affine(bn: nn.BatchNorm) -> tuple[jax.Array, jax.Array]:
    """(a, b) of an eval-mode BatchNorm `bn` (bound; its variables are read, it is not
    called): `bn(x)` equals `x * a + b` up to rounding."""
    v = bn.variables
    a = lax.rsqrt(v["batch_stats"]["var"] + bn.epsilon) * v["params"]["scale"]
    return a, v["params"]["bias"] - v["batch_stats"]["mean"] * a


def fold_batch_norm(kernel: jax.Array, bn: nn.BatchNorm) -> tuple[jax.Array, jax.Array]:
    """An eval-mode BatchNorm after a bias-free product as (kernel * a, b): `bn(x @ kernel)`
    equals `x @ (kernel * a) + b` up to rounding. `kernel`'s last axis is the output
    feature axis (a Dense kernel `[I, O]`, a convolution's `[..., I, O]`)."""
    a, b = bn_affine(bn)
    return kernel * a, b


def fold_affine_before(a: jax.Array, b: jax.Array, kernel: jax.Array):
    """The affine map `x * a + b` before a Dense kernel `[I, O]` as (kernel', offset):
    `(x * a + b) @ kernel` equals `x @ kernel' + offset` up to rounding."""
    return a[:, None] * kernel, b @ kernel


def small_matmul(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """`x @ kernel` for a kernel of a few input rows (xyz: 3) as that many broadcast
    multiply-adds: XLA's CPU product kernel is slow on such a thin operand (paper size,
    8192 x 3 -> 64: ~0.47 ms CPU against ~0.09), the result is the same up to rounding."""
    out = x[..., 0:1] * kernel[0]
    for i in range(1, kernel.shape[0]):
        out = out + x[..., i : i + 1] * kernel[i]
    return out


@partial(jax.custom_vjp, nondiff_argnums=(3,))
def batch_norm_relu_max(x, scale, bias, epsilon):
    """Train-mode `max_k relu(BatchNorm(x))` over axis 2 of `x` `[B, S, k, C]`, with the batch
    statistics: (`[B, S, C]`, mean `[C]`, var `[C]`), as flax's BatchNorm (fast variance)
    followed by ReLU and the max computes them, bit for bit in the forward.

    BatchNorm in train mode is the per-feature map `(x - mean) * a + bias`, `a = scale /
    sqrt(var + eps)`, monotone in x (rising where `a >= 0`, falling where it is negative),
    and so is ReLU; the max over k is then ReLU of that map at each column's max (or min)
    over k. The backward (a custom VJP) uses it too: the output's gradient reaches only
    the selected neighbour of each (b, s, c) (shared among the neighbours whose BatchNorm
    outputs tie, as autodiff of the plain max shares it), so BatchNorm's backward sums
    `sum g` and `sum g * x_hat` run over `[B, S, C]`, and the `[B, S, k, C]` work is two
    passes over x (the ties' count, then dx) instead of autodiff's masks, ReLU and
    BatchNorm passes over the neighbourhood. Alone, value_and_grad of this tail at paper
    size, batch 16 ran 2x faster than autodiff of the plain modules (CPU time, stage 0
    `[16, 512, 32, 128]` 261 -> 135 ms, stage 1 `[16, 256, 32, 256]` 250 -> 127 ms).
    """
    return _bn_relu_max_fwd(x, scale, bias, epsilon)[0]


def _bn_stats(x):
    axes = (0, 1, 2)
    mean = x.mean(axes)
    var = jnp.maximum(0.0, (x * x).mean(axes) - mean * mean)
    return mean, var


def _bn_relu_max_fwd(x, scale, bias, epsilon):
    mean, var = _bn_stats(x)
    inv = lax.rsqrt(var + epsilon)
    a = inv * scale
    # Each column's max over k where the map rises, its min where it falls: `[B, S, C]`.
    sel = jnp.where(a >= 0, jnp.max(x, axis=2), jnp.min(x, axis=2))
    z = (sel - mean) * a + bias
    return (jnp.maximum(z, 0.0), mean, var), (x, sel, z, mean, inv, a, bias)


def _bn_relu_max_bwd(epsilon, res, cotangents):
    del epsilon
    x, sel, z, mean, inv, a, bias = res
    g, g_mean, g_var = cotangents
    m = x.shape[0] * x.shape[1] * x.shape[2]
    gz = jnp.where(z > 0, g, 0.0)  # ReLU's gradient (0 at 0, as jax.nn.relu's)
    g_bias = gz.sum((0, 1))
    g_scale = (gz * ((sel - mean) * inv)).sum((0, 1))
    # Ties of the BatchNorm output (distinct x can round to one output), as autodiff of
    # the plain max sees them; `x == sel` keeps the selected neighbour whatever XLA's
    # multiply-add contraction does to the recomputed outputs, so count >= 1.
    tie = ((x - mean) * a + bias == z[:, :, None]) | (x == sel[:, :, None])
    count = tie.sum(axis=2, dtype=x.dtype)
    g_at = (gz / count)[:, :, None]
    # BatchNorm's dx with batch statistics, its output gradient g_at at the ties and 0
    # elsewhere; plus the cotangents of the returned statistics.
    x_hat = (x - mean) * inv
    dx = a * (jnp.where(tie, g_at, 0.0) - g_bias / m - x_hat * (g_scale / m))
    dx = dx + (g_mean / m + g_var * (2.0 / m) * (x - mean))
    return dx, g_scale, g_bias


batch_norm_relu_max.defvjp(_bn_relu_max_fwd, _bn_relu_max_bwd)


__all__ = [
    "batch_norm_relu_max",
    "bn_affine",
    "fold_affine_before",
    "fold_batch_norm",
    "small_matmul",
]
