"""rows_matmul: the plain product forward, its gradients equal to the plain ones up to rounding."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lcpr_jax.ops import matmul
from lcpr_jax.ops.matmul import dense_dot_general, rows_matmul, weight_grad


@pytest.mark.parametrize("rows", [7, 8192, 8192 * 2 + 5])
def test_weight_grad_matches_plain_product(rows):
    rng = np.random.default_rng(rows)
    x = rng.standard_normal((rows, 5)).astype(np.float32)
    g = rng.standard_normal((rows, 3)).astype(np.float32)
    got = np.asarray(weight_grad(jnp.asarray(x), jnp.asarray(g)))
    np.testing.assert_allclose(got, x.astype(np.float64).T @ g, rtol=1e-4, atol=1e-3)


def test_rows_matmul_value_and_gradients_match_plain(monkeypatch):
    monkeypatch.setattr(matmul, "_ROWS", 16)  # several chunks and a padded last one
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.standard_normal((3, 25, 6)).astype(np.float32))
    w = jnp.asarray(rng.standard_normal((6, 4)).astype(np.float32))
    t = jnp.asarray(rng.standard_normal((3, 25, 4)).astype(np.float32))

    def loss(f):
        return lambda x, w: jnp.sum(jnp.sin(f(x, w)) * t)

    np.testing.assert_array_equal(rows_matmul(x, w), x @ w)
    got = jax.grad(loss(rows_matmul), argnums=(0, 1))(x, w)
    want = jax.grad(loss(lambda a, b: a @ b), argnums=(0, 1))(x, w)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)


def test_dense_with_dense_dot_general_is_dense():
    x = jnp.asarray(np.random.default_rng(1).standard_normal((2, 9, 5)).astype(np.float32))
    plain, fast = nn.Dense(7), nn.Dense(7, dot_general=dense_dot_general)
    params = plain.init(jax.random.key(0), x)
    np.testing.assert_array_equal(fast.apply(params, x), plain.apply(params, x))
    g_fast = jax.grad(lambda p: jnp.sum(fast.apply(p, x) ** 2))(params)
    g_plain = jax.grad(lambda p: jnp.sum(plain.apply(p, x) ** 2))(params)
    for a, b in zip(jax.tree.leaves(g_fast), jax.tree.leaves(g_plain), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
