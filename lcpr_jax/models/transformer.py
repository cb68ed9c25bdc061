"""Internal Transformer: pre-LayerNorm encoder layers of multi-head self-attention and an MLP."""

import flax.linen as nn
import jax

from lcpr_jax.models.dense import Dense
from lcpr_jax.models.init import layer_init

LN_EPS = 1e-6


def split_heads(x: jax.Array, num_heads: int) -> jax.Array:
    """`[B, T, D]` -> `[B, T, H, D/H]`."""
    b, t, d = x.shape
    return x.reshape(b, t, num_heads, d // num_heads)


def attend(q: jax.Array, k: jax.Array, v: jax.Array) -> jax.Array:
    """Softmax attention per head: q `[B, T, H, d]`, k and v `[B, S, H, d]` -> `[B, T, H*d]`."""
    # jax.nn.dot_product_attention picks XLA's fused path; it scales by 1/sqrt(d).
    out = jax.nn.dot_product_attention(q, k, v)
    b, t, h, d = out.shape
    return out.reshape(b, t, h * d)


class SelfAttention(nn.Module):
    """Multi-head self-attention with separate W_q, W_k, W_v and an output projection W_o."""

    dim: int
    num_heads: int = 4
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """`[B, T, D]` -> `[B, T, D]`."""
        init = layer_init(self.init_scheme, x.shape[-1])
        q = split_heads(Dense(self.dim, name="query", **init)(x), self.num_heads)
        # No key bias: q.b_k is the same for every key, so softmax cancels it (zero gradient).
        k = split_heads(Dense(self.dim, use_bias=False, name="key", **init)(x), self.num_heads)
        v = split_heads(Dense(self.dim, name="value", **init)(x), self.num_heads)
        return Dense(self.dim, name="out", **layer_init(self.init_scheme, self.dim))(
            attend(q, k, v)
        )


class Mlp(nn.Module):
    """Dense D -> hidden, GELU, Dense hidden -> D."""

    dim: int
    hidden_dim: int
    dropout: float = 0.0
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        h = nn.gelu(
            Dense(self.hidden_dim, name="fc1", **layer_init(self.init_scheme, x.shape[-1]))(x),
            approximate=False,
        )
        h = nn.Dropout(self.dropout, deterministic=not train)(h)
        return Dense(self.dim, name="fc2", **layer_init(self.init_scheme, self.hidden_dim))(h)


class EncoderLayer(nn.Module):
    """x + Attn(LN(x)), then x + MLP(LN(x))."""

    dim: int
    num_heads: int = 4
    mlp_ratio: int = 4
    dropout: float = 0.0
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        h = SelfAttention(self.dim, self.num_heads, self.init_scheme, name="attn")(
            nn.LayerNorm(LN_EPS, name="ln1")(x)
        )
        x = x + nn.Dropout(self.dropout, deterministic=not train)(h)
        h = Mlp(self.dim, self.mlp_ratio * self.dim, self.dropout, self.init_scheme, name="mlp")(
            nn.LayerNorm(LN_EPS, name="ln2")(x), train
        )
        return x + nn.Dropout(self.dropout, deterministic=not train)(h)


class TransformerEncoder(nn.Module):
    """`depth` encoder layers and a final LayerNorm (paper III-B).

    The final LayerNorm gives the External Transformer normalised tokens of both
    modalities, since its cross-attention blocks have no norm of their own.
    """

    dim: int
    num_heads: int = 4
    depth: int = 2
    mlp_ratio: int = 4
    dropout: float = 0.0
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        """`[B, T, D]` -> `[B, T, D]`."""
        for i in range(self.depth):
            x = EncoderLayer(
                self.dim,
                self.num_heads,
                self.mlp_ratio,
                self.dropout,
                self.init_scheme,
                name=f"layer{i}",
            )(x, train)
        return nn.LayerNorm(LN_EPS, name="ln_out")(x)


__all__ = ["EncoderLayer", "Mlp", "SelfAttention", "TransformerEncoder", "attend", "split_heads"]
