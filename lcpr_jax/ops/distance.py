"""Squared distances rounded as NumPy rounds `dx*dx + dy*dy + dz*dz` (no fused multiply-add)."""

import jax
import jax.numpy as jnp
from jax import lax


def _product(a: jax.Array) -> jax.Array:
    # XLA's CPU loop emitter may contract `p*p + s` into one fused multiply-add, which rounds
    # differently from NumPy; clearing the sign bit of the square (a no-op on it, NaN kept)
    # sits between the multiply and the add so every product is rounded on its own. It costs
    # less than the `max(p*p, 0)` used before (kNN's distance pass: 0.75 against 1.1 ms a
    # cloud); `abs` would not do, LLVM folds it away.
    bits = lax.bitcast_convert_type(a * a, jnp.int32) & 0x7FFFFFFF
    return lax.bitcast_convert_type(bits, jnp.float32)


def squared_distance(dx: jax.Array, dy: jax.Array, dz: jax.Array) -> jax.Array:
    """`dx*dx + dy*dy + dz*dz`, each product and sum rounded to float32 as NumPy does.

    Args:
      dx, dy, dz: float32 coordinate differences of one shape.
    Returns:
      float32 of that shape, bit-identical to the NumPy expression.
    """
    return _product(dx) + _product(dy) + _product(dz)
