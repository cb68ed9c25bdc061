"""Baselines through build_model and the config variants: output shape == descriptor_dim."""

import jax
import jax.numpy as jnp
import pytest

from configs import default
from lcpr_jax.errors import ConfigError
from lcpr_jax.models import build_model, descriptor_dim

CONFIG = default
NAMES = sorted(CONFIG.BASELINES)


@pytest.mark.parametrize("size", ["tiny", "", "paper"])
@pytest.mark.parametrize("name", NAMES)
def test_variant_builds_a_model_of_its_descriptor_dim(name, size):
    config = CONFIG.get_config("+".join(p for p in (size, name) if p))
    config.lock()
    assert config.model.name == name
    model = build_model(config.model, axis_name=None)
    h, w = config.data.image_size
    images = jax.ShapeDtypeStruct((2, h, w, 3), jnp.float32)
    points = jax.ShapeDtypeStruct((2, config.data.num_points, 3), jnp.float32)

    def forward(key, images, points):
        variables = model.init(key, images, points, train=False)
        parts = model.apply(variables, images, points, train=False, method="branch_descriptors")
        return model.apply(variables, images, points, train=False), parts

    # Shapes only (no compilation), so paper sizes cost a trace each.
    out, parts = jax.eval_shape(forward, jax.random.key(0), images, points)
    assert out.shape == (2, descriptor_dim(config.model)) and out.dtype == jnp.float32
    # model.branches names what branch_descriptors returns (evaluation's per-branch rows).
    assert sorted(parts) == sorted(config.model.branches)


def test_paper_sizes_follow_the_papers():
    c = CONFIG.get_config
    assert c("paper+netvlad").model.baseline.num_clusters == 64
    assert tuple(c("paper+pointnetvlad").model.baseline.mlp_dims) == (64, 64, 64, 128, 1024)
    ot = c("paper+overlap_transformer").model.baseline
    assert (ot.height, ot.width, ot.output_dim) == (64, 900, 256)
    assert descriptor_dim(c("paper+late_fusion").model) == 128 + 256  # MinkLoc++


def test_point_scale_follows_the_data_config():
    config = CONFIG.get_config("tiny+overlap_transformer")
    config.data.point_scale = 20.0
    assert config.model.baseline.point_scale == 20.0


def test_unknown_field_or_two_baselines_are_errors_naming_them():
    config = CONFIG.get_config("tiny+pointnetvlad")
    config.model.baseline.num_clustrs = 8
    with pytest.raises(ConfigError, match="num_clustrs"):
        build_model(config.model)
    with pytest.raises(ValueError, match="variant"):
        CONFIG.get_config("netvlad+pointnetvlad")


@pytest.mark.parametrize("name", NAMES)
def test_batch_norm_statistics_can_cross_replicas(name):
    # Under vmap with the axis name every BatchNorm must find "data" (a psum of its stats).
    config = CONFIG.get_config(f"tiny+{name}")
    model = build_model(config.model, axis_name="data")
    h, w = config.data.image_size
    images = jax.ShapeDtypeStruct((2, 2, h, w, 3), jnp.float32)
    points = jax.ShapeDtypeStruct((2, 2, config.data.num_points, 3), jnp.float32)
    plain = build_model(config.model)

    def train_forward(images, points):
        variables = plain.init(jax.random.key(0), images, points, train=False)
        out, _ = model.apply(variables, images, points, train=True, mutable=["batch_stats"])
        return out

    jaxpr = str(jax.make_jaxpr(jax.vmap(train_forward, axis_name="data"))(images, points))
    frame = (jax.ShapeDtypeStruct(images.shape[1:], images.dtype),)
    frame += (jax.ShapeDtypeStruct(points.shape[1:], points.dtype),)
    stats = jax.eval_shape(lambda i, p: plain.init(jax.random.key(0), i, p), *frame)
    num_bn = len(jax.tree.leaves(stats["batch_stats"])) // 2  # mean and var per layer
    assert jaxpr.count("psum") >= num_bn > 0


# (baseline, key, value, words the sentence must hold); each was a ZeroDivisionError or an
# AssertionError from the first forward pass, or a zero-width descriptor accepted.
BAD_SIZES = [
    ("netvlad", "num_clusters", 0, ["model.baseline.num_clusters=0", "1 or more"]),
    ("netvlad", "output_dim", 0, ["model.baseline.output_dim=0"]),
    ("pointnetvlad", "mlp_dims", (16, 0, 16, 32, 64), ["model.baseline.mlp_dims=(16, 0,"]),
    ("overlap_transformer", "num_heads", 3, ["token_dim=32", "num_heads=3"]),
    ("overlap_transformer", "conv_kernels", (5, 3), ["conv_kernels 2", "conv_dims 5"]),
    ("overlap_transformer", "max_range", 0.0, ["model.baseline.max_range=0.0"]),
    ("late_fusion", "stage_dims", ((64, 64), (0, 64)), ["model.baseline.stage_dims"]),
    ("late_fusion", "image_stage_dims", (), ["image_stage_dims=()"]),
    ("projection_fusion", "blocks_per_stage", -1, ["blocks_per_stage=-1", "0 or more"]),
]


@pytest.mark.parametrize("name, key, value, words", BAD_SIZES)
def test_a_size_a_baseline_cannot_have_is_named(name, key, value, words):
    config = CONFIG.get_config(f"tiny+{name}")
    config.model.baseline[key] = value
    with pytest.raises(ConfigError) as caught:
        build_model(config.model)
    assert all(w in str(caught.value) for w in words), str(caught.value)


def test_physical_values_and_zero_counts_are_not_sizes():
    """Whole numbers in a camera matrix and an ablation's 0 blocks are built as given."""
    config = CONFIG.get_config("tiny+projection_fusion")
    config.model.baseline.blocks_per_stage = 0
    config.model.baseline.projection = (700, 0, 600, 45, 0, 700, 185, 0, 0, 0, 1, 0)
    assert build_model(config.model).projection[1] == 0
    config = CONFIG.get_config("tiny+overlap_transformer")
    config.model.baseline.depth = 0
    assert build_model(config.model).depth == 0
