"""The eval-mode shortcuts of the point stages: BatchNorm folded into its Dense, max by halves."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lcpr_jax.models.batch_norm import fold_batch_norm
from lcpr_jax.models.point_embed import max_by_halves


@pytest.mark.parametrize("n", [1, 2, 5, 32, 33])
def test_max_by_halves_is_the_max(n):
    x = jnp.asarray(np.random.default_rng(n).standard_normal((3, n, 7)), jnp.float32)
    np.testing.assert_array_equal(max_by_halves(x, axis=1), jnp.max(x, axis=1))
    np.testing.assert_array_equal(max_by_halves(x, axis=2), jnp.max(x, axis=2))


class _DenseBn(nn.Module):
    @nn.compact
    def __call__(self, x, fold: bool = False):
        dense = nn.Dense(6, use_bias=False, name="fc")
        bn = nn.BatchNorm(use_running_average=True, name="bn")
        if fold and not self.is_initializing():
            kernel, offset = fold_batch_norm(dense.variables["params"]["kernel"], bn)
            return x @ kernel + offset
        return bn(dense(x))


def test_folded_batch_norm_matches_dense_then_batch_norm():
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.standard_normal((40, 5)), jnp.float32)
    m = _DenseBn()
    variables = m.init(jax.random.key(0), x)
    # Negative and small slopes, a non-trivial mean: the fold must keep every sign.
    variables = {
        "params": {
            "fc": variables["params"]["fc"],
            "bn": {
                "scale": jnp.asarray([-1.5, 0.5, 2.0, -0.1, 1.0, 3.0], jnp.float32),
                "bias": jnp.asarray(rng.standard_normal(6), jnp.float32),
            },
        },
        "batch_stats": {
            "bn": {
                "mean": jnp.asarray(rng.standard_normal(6), jnp.float32),
                "var": jnp.asarray(rng.uniform(0.2, 2.0, 6), jnp.float32),
            }
        },
    }
    plain = m.apply(variables, x)
    folded = m.apply(variables, x, fold=True)
    np.testing.assert_allclose(folded, plain, rtol=1e-5, atol=1e-5)
    assert np.any(np.asarray(plain) < 0)  # the slopes' signs matter here


def test_small_matmul_and_affine_fold_match_the_plain_products():
    from lcpr_jax.models.batch_norm import fold_affine_before, small_matmul

    rng = np.random.default_rng(1)
    x = jnp.asarray(rng.standard_normal((2, 50, 3)), jnp.float32)
    kernel = jnp.asarray(rng.standard_normal((3, 8)), jnp.float32)
    np.testing.assert_allclose(small_matmul(x, kernel), x @ kernel, rtol=1e-5, atol=1e-6)
    h = jnp.asarray(rng.standard_normal((40, 5)), jnp.float32)
    a = jnp.asarray([-1.5, 0.5, 2.0, -0.1, 1.0], jnp.float32)
    b = jnp.asarray(rng.standard_normal(5), jnp.float32)
    w = jnp.asarray(rng.standard_normal((5, 4)), jnp.float32)
    folded, offset = fold_affine_before(a, b, w)
    np.testing.assert_allclose(h @ folded + offset, (h * a + b) @ w, rtol=1e-5, atol=1e-5)
