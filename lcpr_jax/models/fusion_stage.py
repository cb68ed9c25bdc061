"""Feature-wise Fusion Stage: an inverted-residual feed-forward block over the stacked tokens."""

import flax.linen as nn
import jax
import jax.numpy as jnp

from lcpr_jax.models.batch_norm import bn_affine, fold_affine_before
from lcpr_jax.models.dense import Dense
from lcpr_jax.models.init import layer_init


class DepthwiseConv1D(nn.Module):
    """Per-channel conv along tokens, "same" zero padding; `kernel` `[K, 1, C]` as nn.Conv's.

    Written as K shifted multiply-adds: XLA's CPU grouped convolution with one group per
    channel ran ~10x slower than the dense layers around it.
    """

    kernel_size: int = 3
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """`[B, T, C]` -> `[B, T, C]`."""
        k, channels, t = self.kernel_size, x.shape[-1], x.shape[1]
        # One input channel per group: fan_in = k, as torch.nn.Conv1d(groups=channels).
        init = layer_init(self.init_scheme, k)
        kernel_init = init.get("kernel_init", nn.initializers.lecun_normal())
        kernel = self.param("kernel", kernel_init, (k, 1, channels))
        bias = self.param("bias", init.get("bias_init", nn.initializers.zeros), (channels,))
        pad = k // 2
        padded = jnp.pad(x, ((0, 0), (pad, k - 1 - pad), (0, 0)))
        out = bias + sum(padded[:, i : i + t] * kernel[i, 0] for i in range(k))
        return out


class IRFFN(nn.Module):
    """Inverted-residual FFN (DESIGN.md section 1, fusion branch).

    Dense D -> rD, GELU, BN; depthwise conv (kernel 3 along tokens) with its own
    shortcut, GELU, BN; Dense rD -> D, BN; plus the outer residual. Tokens keep
    their order, so the depthwise conv sees image tokens in raster order and
    point tokens by azimuth.
    """

    dim: int
    expansion: int = 4
    kernel_size: int = 3
    axis_name: str | None = None
    bn_momentum: float = 0.9  # BatchNorm running statistics, Flax convention
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        """`[B, T, D]` -> `[B, T, D]`."""
        hidden = self.expansion * self.dim

        def bn(name):
            return nn.BatchNorm(
                use_running_average=not train,
                momentum=self.bn_momentum,
                axis_name=self.axis_name,
                name=name,
            )

        h = bn("bn1")(
            nn.gelu(
                Dense(hidden, name="fc1", **layer_init(self.init_scheme, self.dim))(x),
                approximate=False,
            )
        )
        conv = DepthwiseConv1D(self.kernel_size, self.init_scheme, name="dwconv")
        h = nn.gelu(h + conv(h), approximate=False)
        fc2 = Dense(self.dim, use_bias=False, name="fc2", **layer_init(self.init_scheme, hidden))
        bn2, bn3 = bn("bn2"), bn("bn3")
        if not train and not self.is_initializing():
            # Eval: bn2 and bn3 folded into fc2's kernel (models/batch_norm.py). (bn1 is not:
            # the depthwise conv's zero padding sits between it and any product.)
            w, offset = fold_affine_before(*bn_affine(bn2), fc2.variables["params"]["kernel"])
            a3, b3 = bn_affine(bn3)
            return x + (h @ (w * a3) + (offset * a3 + b3))
        return x + bn3(fc2(bn2(h)))
