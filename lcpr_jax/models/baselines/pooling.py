"""Small layers the baselines share: L2 normalisation, GeM pooling, context gating."""

import flax.linen as nn
import jax
import jax.numpy as jnp

from lcpr_jax.models.init import layer_init


def l2_normalize(x: jax.Array, axis: int = -1, eps: float = 1e-12) -> jax.Array:
    """x / max(||x||, eps) along `axis` (as torch.nn.functional.normalize)."""
    norm = jnp.sqrt(jnp.sum(x * x, axis=axis, keepdims=True))
    return x / jnp.maximum(norm, eps)


class GeM(nn.Module):
    """Generalised-mean pooling (Radenovic et al.) with a learned exponent p.

    `[B, ..., C]` -> `[B, C]`: (mean over all middle axes of clamp(x, eps)^p)^(1/p).
    """

    p_init: float = 3.0
    eps: float = 1e-6

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        p = self.param("p", nn.initializers.constant(self.p_init), (1,))
        axes = tuple(range(1, x.ndim - 1))
        pooled = jnp.mean(jnp.maximum(x, self.eps) ** p, axis=axes)
        return pooled ** (1.0 / p)


class ContextGating(nn.Module):
    """x * sigmoid(BN(x W)) (Miech et al.), as PointNetVLAD's gating. `[B, D]` -> `[B, D]`."""

    batch_norm: bool = True
    axis_name: str | None = None
    bn_momentum: float = 0.9  # BatchNorm running statistics, Flax convention
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        init = layer_init(self.init_scheme, x.shape[-1])
        gates = nn.Dense(x.shape[-1], use_bias=not self.batch_norm, name="gate", **init)(x)
        if self.batch_norm:
            gates = nn.BatchNorm(
                use_running_average=not train,
                momentum=self.bn_momentum,
                axis_name=self.axis_name,
                name="bn",
            )(gates)
        return x * nn.sigmoid(gates)
