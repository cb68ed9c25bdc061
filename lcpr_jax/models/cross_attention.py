"""Sequence-wise Interaction Stage: cross-attention with one shared W_qk per head, both ways."""

import flax.linen as nn
import jax
import jax.numpy as jnp

from lcpr_jax.models.dense import Dense
from lcpr_jax.models.init import layer_init
from lcpr_jax.models.transformer import attend, split_heads


class CrossAttention(nn.Module):
    """Tokens `x` attend to tokens `other` (paper eqs. 6-8).

    One projection W_qk maps both modalities, so queries and keys live in one
    space; W_v maps the values and W_o projects the heads back to D.
    """

    dim: int
    num_heads: int = 4
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, x: jax.Array, other: jax.Array) -> jax.Array:
        """x `[B, T, D]`, other `[B, S, D]` -> `[B, T, D]`."""
        init = layer_init(self.init_scheme, self.dim)
        w_qk = Dense(self.dim, name="qk", **init)
        q = split_heads(w_qk(x), self.num_heads)
        k = split_heads(w_qk(other), self.num_heads)
        v = split_heads(Dense(self.dim, name="value", **init)(other), self.num_heads)
        return Dense(self.dim, name="out", **init)(attend(q, k, v))


class InteractionBlock(nn.Module):
    """`x + FFN(concat(CrossAttn(x, other), x))`, FFN 2D -> mlp_ratio*D -> D."""

    dim: int
    num_heads: int = 4
    mlp_ratio: int = 4
    dropout: float = 0.0
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, x: jax.Array, other: jax.Array, train: bool = False) -> jax.Array:
        attended = CrossAttention(self.dim, self.num_heads, self.init_scheme, name="cross_attn")(
            x, other
        )
        h = jnp.concatenate([attended, x], axis=-1)
        h = nn.gelu(
            Dense(
                self.mlp_ratio * self.dim, name="fc1", **layer_init(self.init_scheme, 2 * self.dim)
            )(h),
            approximate=False,
        )
        h = nn.Dropout(self.dropout, deterministic=not train)(h)
        h = Dense(self.dim, name="fc2", **layer_init(self.init_scheme, self.mlp_ratio * self.dim))(
            h
        )
        return x + nn.Dropout(self.dropout, deterministic=not train)(h)


class SequenceInteraction(nn.Module):
    """Image tokens attend to point tokens and point tokens to image tokens, in parallel."""

    dim: int
    num_heads: int = 4
    mlp_ratio: int = 4
    dropout: float = 0.0
    init_scheme: str = "flax"  # lcpr_jax.models.init

    def setup(self):
        args = (self.dim, self.num_heads, self.mlp_ratio, self.dropout, self.init_scheme)
        self.image_to_points = InteractionBlock(*args)
        self.points_to_image = InteractionBlock(*args)

    def __call__(self, image_tokens: jax.Array, point_tokens: jax.Array, train: bool = False):
        """`[B, Ti, D]`, `[B, Tp, D]` -> the same shapes, each informed by the other modality."""
        new_image = self.image_to_points(image_tokens, point_tokens, train)
        new_points = self.points_to_image(point_tokens, image_tokens, train)
        return new_image, new_points
