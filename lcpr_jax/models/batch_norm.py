"""Eval-mode BatchNorm folding: a BatchNorm next to a linear layer as that layer's weights.

In eval mode a BatchNorm is the per-feature affine map `x * a + b` with
`a = scale / sqrt(var + eps)` and `b = bias - mean * a` (running statistics), so it can be
folded into the kernel of a bias-free product before it (`bn(x @ W) = x @ (W * a) + b`) or
after it (`bn(x) @ W = x @ (a[:, None] * W) + b @ W`): the same function up to rounding,
without the element-wise passes. Training always runs the plain modules.
"""

import flax.linen as nn
import jax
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


__all__ = ["bn_affine", "fold_affine_before", "fold_batch_norm", "small_matmul"]
