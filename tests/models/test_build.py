"""build_model's contract: shapes, normalisation, branch descriptors, ablations, config errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lcpr_jax.errors import ConfigError
from lcpr_jax.models import build_model, descriptor_dim
from tests.models.helpers import get_config, random_inputs, random_variables


def test_forward_shape_and_unit_norm(tiny_net, tiny_forward):
    cfg, *_ = tiny_net
    _, out = tiny_forward
    assert out.shape == (4, descriptor_dim(cfg.model)) == (4, 96) and out.dtype == jnp.float32
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, rtol=1e-5)
    assert not np.allclose(out[0], out[1], atol=1e-3), "different frames gave the same descriptor"


def test_init_gives_a_working_tree():
    cfg = get_config("tiny+image_only")
    model = build_model(cfg.model)
    images, points = random_inputs(cfg, batch=2, seed=4)
    variables = jax.jit(model.init)(jax.random.key(0), images, points)
    assert set(variables) == {"params", "batch_stats"}
    out = jax.jit(model.apply)(variables, images, points)
    assert out.shape == (2, descriptor_dim(cfg.model)) and np.all(np.isfinite(out))


def test_dropout_draws_from_the_dropout_rng():
    cfg = get_config("tiny+image_only")
    cfg.model.dropout = 0.5
    model = build_model(cfg.model)
    images, points = random_inputs(cfg, batch=2, seed=1)
    variables = random_variables(model, images, points, seed=1)

    @jax.jit
    def run(key):
        return model.apply(
            variables, images, points, train=True, mutable=["batch_stats"], rngs={"dropout": key}
        )[0]

    a, b, a2 = run(jax.random.key(1)), run(jax.random.key(2)), run(jax.random.key(1))
    assert not np.allclose(a, b)
    np.testing.assert_array_equal(a, a2)


@pytest.mark.parametrize(
    "variant, parts",
    [
        ("", ("image", "points", "fusion")),
        ("image_only", ("image",)),
        ("lidar_only", ("points",)),
        ("fusion_only", ("fusion",)),
        ("concat", ("image", "points")),
        ("points_fusion", ("points", "fusion")),
        ("no_interaction", ("image", "points", "fusion")),
        ("concat_fusion", ("image", "points", "fusion")),
    ],
)
def test_ablation_descriptor_sizes(variant, parts):
    # Shapes only (jax.eval_shape traces without compiling), to keep the suite fast.
    cfg = get_config("+".join(p for p in ("tiny", variant) if p))
    model = build_model(cfg.model)
    images, points = random_inputs(cfg, batch=3, seed=2)
    variables = jax.eval_shape(model.init, jax.random.key(0), images, points)
    out = jax.eval_shape(model.apply, variables, images, points)
    assert (
        out.shape == (3, len(parts) * cfg.model.vlad_output_dim) == (3, descriptor_dim(cfg.model))
    )
    branch = jax.eval_shape(
        lambda v, i, p: model.apply(v, i, p, method="branch_descriptors"), variables, images, points
    )
    assert sorted(branch) == sorted(parts)
    assert all(v.shape == (3, cfg.model.vlad_output_dim) for v in branch.values())
    names = set(variables["params"])
    has_fusion = "fusion" in parts
    assert ("interaction_stage" in names) == (has_fusion and variant != "no_interaction")
    assert ("fusion" in names) == (has_fusion and variant != "concat_fusion")
    assert ("image_vlad" in names) == ("image" in parts)
    assert ("point_embed" in names) == ("points" in parts or has_fusion)


def test_paper_descriptor_is_768():
    cfg = get_config("paper")
    assert descriptor_dim(cfg.model) == 768
    model = build_model(cfg.model)
    images, points = random_inputs(cfg, batch=1, seed=0)
    variables = jax.eval_shape(model.init, jax.random.key(0), images, points)
    assert jax.eval_shape(model.apply, variables, images, points).shape == (1, 768)


def test_branch_descriptors_are_unit_parts(tiny_branches):
    assert sorted(tiny_branches) == ["fusion", "image", "points"]
    for v in tiny_branches.values():
        np.testing.assert_allclose(np.linalg.norm(v, axis=-1), 1.0, rtol=1e-5)


@pytest.mark.parametrize(
    "key, value, needle",
    [
        ("name", "pointnetvlad++", "model.name"),
        ("branches", (), "model.branches"),
        ("branches", ("image", "lidar"), "model.branches"),
        ("branches", ("image", "image"), "model.branches"),
        ("fusion_stage", "sum", "model.fusion_stage"),
        ("branch_weighting", "equal weights", "model.branch_weighting"),
        ("num_heads", 5, "model.num_heads"),
        ("stage_dims", ((32, 32), (64, 48)), "model.stage_dims"),
    ],
)
def test_bad_model_config_raises_config_error(key, value, needle):
    cfg = get_config("tiny")
    cfg.model[key] = value
    with pytest.raises(ConfigError, match=needle):
        build_model(cfg.model)


def test_axis_name_gives_cross_replica_batch_statistics():
    # vmap with an axis name stands in for pmap/shard_map: BN must average over replicas,
    # so two replicas of 2 frames give exactly the single-device result on all 4 frames.
    cfg = get_config("tiny+image_only")
    images, points = random_inputs(cfg, batch=4, seed=5)
    plain = build_model(cfg.model)
    replicated = build_model(cfg.model, axis_name="data")
    variables = random_variables(plain, images, points, seed=5)

    def train_forward(model, v, i, p):
        out, upd = model.apply(v, i, p, train=True, mutable=["batch_stats"])
        return out, upd["batch_stats"]

    with jax.default_matmul_precision("highest"):
        want, want_stats = jax.jit(lambda v, i, p: train_forward(plain, v, i, p))(
            variables, images, points
        )
        split = lambda x: x.reshape(2, 2, *x.shape[1:])  # noqa: E731
        got, got_stats = jax.jit(
            jax.vmap(lambda i, p: train_forward(replicated, variables, i, p), axis_name="data")
        )(split(images), split(points))
    # float32 sums in another order: 1.6e-5 on an AVX-512 AMD EPYC (under 1e-5 on the
    # machines the suite ran on before); per-replica statistics would differ by 0.5.
    np.testing.assert_allclose(got.reshape(want.shape), want, rtol=1e-4, atol=5e-5)
    for a, b in zip(jax.tree.leaves(got_stats), jax.tree.leaves(want_stats), strict=True):
        np.testing.assert_allclose(a[0], b, rtol=1e-4, atol=1e-5)
