"""NeXtVLAD aggregation of a token set into one descriptor."""

import flax.linen as nn
import jax
import jax.numpy as jnp

from lcpr_jax.models.dense import Dense
from lcpr_jax.models.init import layer_init


def l2_normalize(x: jax.Array, axis: int = -1, eps: float = 1e-12) -> jax.Array:
    """x / max(||x||, eps) along `axis` (as torch.nn.functional.normalize)."""
    norm = jnp.sqrt(jnp.sum(x * x, axis=axis, keepdims=True))
    return x / jnp.maximum(norm, eps)


class NeXtVLAD(nn.Module):
    """NeXtVLAD (Lin et al. 2018) as DESIGN.md section 1 fixes it.

    Attributes:
      expansion: lambda; tokens are expanded D -> lambda*D and split into groups.
      groups: G.
      clusters: K.
      output_dim: width of the output descriptor.
    """

    expansion: int = 2
    groups: int = 8
    clusters: int = 64
    output_dim: int = 256
    axis_name: str | None = None
    bn_momentum: float = 0.9  # BatchNorm running statistics, Flax convention
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        """tokens `[B, T, D]` -> descriptor `[B, output_dim]` (not normalised)."""
        b, t, d = x.shape
        wide = self.expansion * d
        g, k = self.groups, self.clusters
        if wide % g:
            raise ValueError(f"NeXtVLAD: lambda*D = {wide} is not divisible by groups={g}")
        sub = wide // g

        def bn(name):
            return nn.BatchNorm(
                use_running_average=not train,
                momentum=self.bn_momentum,
                axis_name=self.axis_name,
                name=name,
            )

        def dense(features, fan_in, **kwargs):
            return Dense(features, **kwargs, **layer_init(self.init_scheme, fan_in))

        x = dense(wide, d, name="expand")(x)  # [B, T, lambda*D]
        attention = nn.sigmoid(dense(g, wide, name="group_attention")(x))  # [B, T, G]
        logits = bn("bn_logits")(dense(g * k, wide, use_bias=False, name="cluster_logits")(x))
        assign = jax.nn.softmax(logits.reshape(b, t, g, k), axis=-1) * attention[..., None]
        centres = self.param("centres", nn.initializers.normal(0.01), (sub, k))
        xg = x.reshape(b, t, g, sub)
        vlad = (
            jnp.einsum("btgk,btgd->bdk", assign, xg)
            - jnp.sum(assign, axis=(1, 2))[:, None] * centres
        )
        vlad = l2_normalize(vlad, axis=1).reshape(b, sub * k)  # intra-normalisation per cluster
        vlad = bn("bn_vlad")(vlad)
        out = bn("bn_out")(dense(self.output_dim, sub * k, use_bias=False, name="reduce")(vlad))
        # Context gating: re-weight descriptor dimensions by a learned function of itself.
        gates = nn.sigmoid(
            bn("bn_gate")(dense(self.output_dim, self.output_dim, use_bias=False, name="gate")(out))
        )
        return out * gates
