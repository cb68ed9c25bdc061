"""models.batch_norm.batch_norm_relu_max against flax's BatchNorm + ReLU + max over k."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from lcpr_jax.models.batch_norm import batch_norm_relu_max
from lcpr_jax.models.point_embed import GroupMaxBatchNorm


def _plain(x, scale, bias):
    bn = nn.BatchNorm(use_running_average=False, momentum=0.9)
    variables = {
        "params": {"scale": scale, "bias": bias},
        "batch_stats": {"mean": jnp.zeros_like(scale), "var": jnp.ones_like(scale)},
    }
    y, new = bn.apply(variables, x, mutable=["batch_stats"])
    return jnp.max(nn.relu(y), axis=2), new["batch_stats"]


def _inputs():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((2, 5, 6, 8)).astype(np.float32)
    x[0, 1, 3] = x[0, 1, 0]  # exact ties over k (a repeated neighbour)
    x[1, 2, :, 4] = 0.25  # a column equal over all k
    scale = rng.uniform(0.5, 1.5, 8).astype(np.float32)
    scale[[2, 5]] *= -1  # falling maps: the min over k is taken
    bias = (0.3 * rng.standard_normal(8)).astype(np.float32)
    w = rng.standard_normal((2, 5, 8)).astype(np.float32)
    return jnp.asarray(x), jnp.asarray(scale), jnp.asarray(bias), jnp.asarray(w)


def test_forward_and_statistics_are_flax_batch_norm_relu_max_bit_for_bit():
    x, scale, bias, _ = _inputs()
    out, mean, var = jax.jit(batch_norm_relu_max, static_argnums=3)(x, scale, bias, 1e-5)
    want, _ = jax.jit(_plain)(x, scale, bias)
    np.testing.assert_array_equal(out, want)
    np.testing.assert_allclose(mean, x.mean((0, 1, 2)), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(var, x.var((0, 1, 2)), rtol=1e-5, atol=1e-6)


def test_gradients_match_autodiff_of_the_plain_modules():
    x, scale, bias, w = _inputs()

    def loss(f):
        # The statistics enter the loss too, as the running averages' inputs would if used.
        def run(x, scale, bias):
            out, mean, var = f(x, scale, bias)
            return (out * w).sum() + (mean * w[0, 0]).sum() + 0.5 * (var * w[1, 1]).sum()

        return jax.jit(jax.grad(run, argnums=(0, 1, 2)))

    def plain(x, scale, bias):
        out, _ = _plain(x, scale, bias)
        mean = x.mean((0, 1, 2))
        return out, mean, jnp.maximum(0.0, (x * x).mean((0, 1, 2)) - mean * mean)

    got = loss(lambda x, s, b: batch_norm_relu_max(x, s, b, 1e-5))(x, scale, bias)
    want = loss(plain)(x, scale, bias)
    for g, h in zip(got, want, strict=True):
        np.testing.assert_allclose(g, h, rtol=1e-5, atol=1e-6)
    assert float(jnp.abs(got[0]).max()) > 0.1  # the gradient is not trivially zero


def test_module_updates_running_statistics_as_flax_batch_norm():
    x, scale, bias, _ = _inputs()
    module = GroupMaxBatchNorm(momentum=0.9)
    variables = module.init(jax.random.key(0), x)
    assert jax.tree.map(jnp.shape, variables) == jax.tree.map(
        jnp.shape, nn.BatchNorm(use_running_average=False).init(jax.random.key(0), x)
    )
    variables = {"params": {"scale": scale, "bias": bias}, "batch_stats": variables["batch_stats"]}
    out, new = module.apply(variables, x, mutable=["batch_stats"])
    want, want_stats = _plain(x, scale, bias)
    np.testing.assert_array_equal(out, want)
    for name in ("mean", "var"):
        np.testing.assert_allclose(new["batch_stats"][name], want_stats[name], rtol=1e-6, atol=1e-7)
