"""model.point_turns: the point and fusion branches described over turns of the cloud, averaged."""

import jax
import numpy as np
import pytest

from configs import default
from lcpr_jax.errors import ConfigError
from lcpr_jax.models import build_model
from lcpr_jax.models.turns import mean_over_turns, turned_copies
from lcpr_jax.train import state


def _frames(seed: int = 0):
    config = default.get_config("tiny")
    h, w = config.data.image_size
    rng = np.random.default_rng(seed)
    images = rng.uniform(-1, 1, size=(2, h, w, 3)).astype(np.float32)
    points = rng.normal(0, 0.3, size=(2, config.data.num_points, 3)).astype(np.float32)
    return images, points


def _network(turns: int, variant: str = "tiny"):
    config = default.get_config(variant)
    config.model.point_turns = turns
    model = build_model(config.model)
    variables = state.init_variables(
        model, jax.random.PRNGKey(0), config.data.image_size, config.data.num_points
    )
    return model, variables


def _half_turn(points):
    turned = points.copy()
    turned[..., :2] *= -1  # (x, y) -> (-x, -y): 180 degrees about the sensor
    return turned


def _turn_gap(model, variables, images, points) -> float:
    """How far the descriptors of the clouds and of their half turns lie apart (max abs)."""
    forward = jax.jit(lambda v, i, p: model.apply(v, i, p))
    return float(
        np.abs(
            forward(variables, images, points) - forward(variables, images, _half_turn(points))
        ).max()
    )


def test_half_and_quarter_turns_only_swap_and_negate_coordinates():
    _, points = _frames()
    copies = np.asarray(turned_copies(points, 4))
    b = len(points)
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    np.testing.assert_array_equal(copies[:b], points)
    np.testing.assert_array_equal(copies[b : 2 * b], np.stack([-y, x, z], -1))
    np.testing.assert_array_equal(copies[2 * b : 3 * b], np.stack([-x, -y, z], -1))
    np.testing.assert_array_equal(copies[3 * b :], np.stack([y, -x, z], -1))
    mean = np.asarray(mean_over_turns(copies, 4))
    np.testing.assert_allclose(mean[..., :2], 0.0, atol=1e-6)  # the turns cancel out
    np.testing.assert_allclose(mean[..., 2], z, atol=1e-6)


def test_two_turns_make_every_descriptor_ignore_a_half_turn_of_the_cloud():
    images, points = _frames()
    model, variables = _network(2)
    forward = jax.jit(lambda v, i, p: model.apply(v, i, p, method="descriptor_and_branches"))
    full, branches = forward(variables, images, points)
    full_t, branches_t = forward(variables, images, _half_turn(points))
    np.testing.assert_allclose(full, full_t, atol=1e-5)
    for name in ("image", "points", "fusion"):
        np.testing.assert_allclose(branches[name], branches_t[name], atol=1e-5, err_msg=name)
    # The same weights with one turn (the paper's network) tell the two apart.
    assert _turn_gap(_network(1)[0], variables, images, points) > 1e-2


# ~40 s of compiles (three networks); the invariance above stays in make test.
@pytest.mark.slow
def test_two_turns_average_the_one_turn_branches_of_both_clouds():
    """The point branch with two turns is the mean of the one-turn network's raw point
    descriptors of the cloud and of its half turn (same weights, eval mode)."""
    images, points = _frames(1)
    two, variables = _network(2)
    one, _ = _network(1)

    def raw(model):  # jitted: eager FPS and kNN loops took ~60 s here
        return jax.jit(lambda i, p: model.apply(variables, i, p, False, method="_raw_descriptors"))

    both = raw(two)(images, points)
    # Both clouds in one batch (the same images twice), so the one-turn network compiles once.
    twice = np.concatenate([images, images])
    single = raw(one)(twice, np.concatenate([points, _half_turn(points)]))
    b = len(points)
    mean = (single["points"][:b] + single["points"][b:]) / 2
    np.testing.assert_allclose(both["points"], mean, atol=1e-5)
    np.testing.assert_allclose(both["image"], single["image"][:b], atol=1e-6)


@pytest.mark.parametrize("name", ["pointnetvlad", "late_fusion"])
def test_the_point_baselines_take_turns_too(name):
    images, points = _frames(2)
    model, variables = _network(2, f"tiny+{name}")
    assert _turn_gap(model, variables, images, points) < 1e-5
    # With one turn the network tells the two clouds apart, so the invariance above is the
    # turns' doing. Checked for pointnetvlad only: late_fusion's point side is LCPR's point
    # embedding, whose one-turn gap the LCPR test above checks (a third compile, ~20 s).
    if name == "pointnetvlad":
        assert _turn_gap(_network(1, f"tiny+{name}")[0], variables, images, points) > 1e-3


@pytest.mark.parametrize("turns", [0, -1])
def test_a_bad_number_of_turns_is_named(turns):
    config = default.get_config("tiny")
    config.model.point_turns = turns
    with pytest.raises(ConfigError, match="model.point_turns"):
        build_model(config.model)


def test_a_baseline_without_turns_says_which_networks_have_them():
    config = default.get_config("tiny+projection_fusion")
    config.model.point_turns = 2
    with pytest.raises(
        ConfigError, match="projection_fusion does not .*only lcpr, pointnetvlad, late_fusion"
    ):
        build_model(config.model)
