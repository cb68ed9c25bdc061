"""A Dense layer's product whose weight gradient XLA's CPU backend runs fast."""

import jax
import jax.numpy as jnp
from jax import lax

# Rows per chunk of the weight gradient (a chunk of both operands fits in L2).
_ROWS = 8192


def weight_grad(x: jax.Array, g: jax.Array) -> jax.Array:
    """x^T g for `[R, I]` and `[R, O]` rows as a batch of per-chunk products, summed: `[I, O]`.

    One x^T g over all R rows makes XLA's CPU layout pass copy g transposed in a fused
    elementwise loop with strided reads: at paper size, batch 16, those copies took 2.6 s
    and 2.7 s of a 5.8 s point-stem backward. A batched product over row chunks needs no
    such copy (same sum, another order: equal up to rounding).
    """
    rows = x.shape[0]
    chunk = min(_ROWS, rows)
    n = -(-rows // chunk)
    pad = n * chunk - rows  # zero rows add nothing to the sum
    xs = jnp.pad(x, ((0, pad), (0, 0))).reshape(n, chunk, x.shape[1])
    gs = jnp.pad(g, ((0, pad), (0, 0))).reshape(n, chunk, g.shape[1])
    return lax.dot_general(xs, gs, (((1,), (1,)), ((0,), (0,)))).sum(axis=0)


@jax.custom_vjp
def rows_matmul(x: jax.Array, w: jax.Array) -> jax.Array:
    """`[..., I] @ [I, O]` -> `[..., O]`; its gradients are the plain product's up to rounding."""
    return x @ w


def _fwd(x, w):
    return x @ w, (x, w)


def _bwd(res, g):
    x, w = res
    dx = g @ w.T
    dw = weight_grad(x.reshape(-1, x.shape[-1]), g.reshape(-1, g.shape[-1]))
    return dx, dw.astype(w.dtype)


rows_matmul.defvjp(_fwd, _bwd)


def dense_dot_general(lhs, rhs, dimension_numbers, precision=None, preferred_element_type=None):
    """`dot_general` for `flax.linen.Dense(dot_general=...)`: Dense's product by `rows_matmul`.

    Dense contracts the input's last axis with the kernel's first, without batch axes; any
    other contraction, or an explicit precision or output type, goes to `lax.dot_general`.
    """
    (lc, rc), (lb, rb) = dimension_numbers
    plain = precision is None and preferred_element_type is None
    if plain and tuple(lc) == (lhs.ndim - 1,) and tuple(rc) == (0,) and not lb and not rb:
        if rhs.ndim == 2:
            return rows_matmul(lhs, rhs)
    return lax.dot_general(lhs, rhs, dimension_numbers, precision, preferred_element_type)
