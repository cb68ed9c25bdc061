"""`train.branch_loss_weight`: late_fusion's loss on the fused descriptor plus one per branch."""

import functools

import jax
import numpy as np
import pytest

from configs import default
from lcpr_jax.errors import ConfigError
from lcpr_jax.losses import get_loss
from lcpr_jax.models import build_model
from lcpr_jax.train import state, steps


@functools.cache
def _setup(weight: float):
    config = default.get_config("tiny+late_fusion")
    config.train.branch_loss_weight = weight
    config.train.optimizer, config.train.learning_rate = "adam", 3e-3
    model = build_model(config.model)
    variables = state.init_variables(
        model, jax.random.PRNGKey(0), config.data.image_size, config.data.num_points
    )
    rng = np.random.default_rng(0)
    b, t = 2, 2 + config.data.num_negatives
    h, w = config.data.image_size
    batch = {
        "images": rng.normal(size=(b, t, h, w, 3)).astype(np.float32),
        "points": rng.normal(0, 0.2, size=(b, t, config.data.num_points, 3)).astype(np.float32),
    }
    train_step = jax.jit(steps.make_train_step(config, state.make_schedule(config.train, 10)))
    train_state = state.create_train_state(model, variables, state.make_optimizer(config.train, 10))
    return config, model, variables, batch, train_step, train_state


def _loss_of(config, model, variables, batch, method=None):
    """The configured loss on one descriptor of the model, computed apart from the step."""
    images = batch["images"].reshape((-1,) + batch["images"].shape[2:])
    points = batch["points"].reshape((-1,) + batch["points"].shape[2:])

    @jax.jit
    def forward(variables, images, points):
        out, _ = model.apply(variables, images, points, train=True, mutable=["batch_stats"])
        parts, _ = model.apply(
            variables, images, points, train=True, mutable=["batch_stats"],
            method="branch_descriptors",
        )  # fmt: skip
        return out, parts

    out, parts = forward(variables, images, points)
    b, t = batch["images"].shape[:2]
    loss_fn = get_loss(config.train.loss)
    margin = float(config.train.margin)
    losses = {"fused": loss_fn(out.reshape(b, t, -1), margin)[0]}
    losses.update({k: loss_fn(v.reshape(b, t, -1), margin)[0] for k, v in parts.items()})
    return {k: float(v) for k, v in losses.items()}


def test_late_fusion_recipe_weights_each_branch():
    assert default.get_config("late_fusion").train.branch_loss_weight == 0.5
    assert default.get_config("").train.branch_loss_weight == 0.0
    assert default.get_config("netvlad").train.branch_loss_weight == 0.0


def test_loss_is_fused_plus_weighted_branch_losses():
    config, model, variables, batch, train_step, train_state = _setup(0.5)
    _, metrics = train_step(train_state, batch, jax.random.PRNGKey(1))
    expected = _loss_of(config, model, variables, batch)
    np.testing.assert_allclose(float(metrics["loss_image"]), expected["image"], rtol=1e-5)
    np.testing.assert_allclose(float(metrics["loss_points"]), expected["points"], rtol=1e-5)
    total = expected["fused"] + 0.5 * (expected["image"] + expected["points"])
    np.testing.assert_allclose(float(metrics["loss"]), total, rtol=1e-5)
    assert expected["image"] > 0 and expected["points"] > 0  # the branch terms are active


def test_branch_losses_change_the_update_and_training_lowers_them():
    *_, batch, step_weighted, train_state = _setup(0.5)
    *_, step_plain, _ = _setup(0.0)
    key = jax.random.PRNGKey(1)
    weighted, first = step_weighted(train_state, batch, key)
    plain, plain_metrics = step_plain(train_state, batch, key)
    assert "loss_image" not in plain_metrics
    moved = jax.tree.map(lambda a, b: float(np.abs(a - b).max()), weighted.params, plain.params)
    assert max(jax.tree.leaves(moved)) > 1e-4
    s = weighted
    for _ in range(5):
        s, metrics = step_weighted(s, batch, key)
    assert float(metrics["loss"]) < float(first["loss"])


def test_weight_on_a_model_without_branch_descriptors_is_named():
    config = default.get_config("tiny+netvlad")
    config.train.branch_loss_weight = 0.5
    with pytest.raises(ConfigError, match=r"branch_loss_weight=0.5.*'netvlad'"):
        steps.make_train_step(config, state.make_schedule(config.train, 10))
    config.train.branch_loss_weight = -1.0
    with pytest.raises(ConfigError, match="expected 0 or more"):
        steps.make_train_step(config, state.make_schedule(config.train, 10))


def test_lcpr_descriptor_and_branches_is_its_descriptor_and_its_branches():
    """LCPR takes branch losses too: one pass gives the same global and branch descriptors
    as the two methods apart."""
    config = default.get_config("tiny")
    model = build_model(config.model)
    variables = state.init_variables(
        model, jax.random.PRNGKey(0), config.data.image_size, config.data.num_points
    )
    rng = np.random.default_rng(0)
    h, w = config.data.image_size
    images = rng.uniform(size=(2, h, w, 3)).astype(np.float32)
    points = rng.normal(0, 0.2, size=(2, config.data.num_points, 3)).astype(np.float32)

    @jax.jit  # all three in one compiled call: op by op, the tiny network takes half a minute
    def three_ways(variables, images, points):
        both = model.apply(variables, images, points, method="descriptor_and_branches")
        alone = model.apply(variables, images, points)
        apart = model.apply(variables, images, points, method="branch_descriptors")
        return both, alone, apart

    (fused, parts), alone, apart = three_ways(variables, images, points)
    np.testing.assert_allclose(fused, alone, atol=1e-6)
    assert sorted(parts) == ["fusion", "image", "points"]
    for name in parts:
        np.testing.assert_allclose(parts[name], apart[name], atol=1e-6)
