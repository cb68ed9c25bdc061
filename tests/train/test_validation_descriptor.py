"""Training's validation scores the descriptor eval.branches names, so the best checkpoint
is the best for the descriptor that will be evaluated; the network's own is logged beside."""

import jax
import numpy as np

from lcpr_jax.models import build_model
from lcpr_jax.train.loop import _make_val_forward, validate
from lcpr_jax.train.state import init_variables
from tests.train.tiny_data import tiny_config


def _tiny_network():
    config = tiny_config()
    model = build_model(config.model)
    variables = init_variables(
        model, jax.random.PRNGKey(0), config.data.image_size, config.data.num_points
    )
    rng = np.random.default_rng(0)
    height, width = config.data.image_size
    images = rng.uniform(0, 1, (3, height, width, 3)).astype(np.float32)
    points = rng.normal(0, 0.3, (3, config.data.num_points, 3)).astype(np.float32)
    return config, model, variables, images, points


def test_the_global_descriptor_is_the_chosen_branches_and_all_is_the_networks():
    config, model, variables, images, points = _tiny_network()
    chosen = ("points", "fusion")
    out = _make_val_forward(model, chosen)(variables, images, points)
    own = model.apply(variables, images, points, train=False)
    of_chosen = model.apply(
        variables, images, points, chosen, train=False, method="descriptor_of_branches"
    )
    np.testing.assert_allclose(out["global"], of_chosen, atol=1e-6)
    np.testing.assert_allclose(out["all"], own, atol=1e-6)
    assert out["global"].shape[-1] == 2 * config.model.vlad_output_dim
    assert out["all"].shape[-1] == 3 * config.model.vlad_output_dim
    assert {"image", "points", "fusion"} <= set(out)
    # Without eval.branches the global descriptor is the network's own, no "all" row.
    plain = _make_val_forward(model)(variables, images, points)
    assert "all" not in plain
    np.testing.assert_allclose(plain["global"], own, atol=1e-6)


def test_validation_logs_both_and_picks_by_the_chosen_one(monkeypatch):
    import lcpr_jax.embed

    # Two laps of a route; the chosen descriptor knows the place, the network's own does not.
    x = np.arange(30, dtype=np.float64) * 3.0
    lap = np.stack([x, 0 * x, 0 * x], 1)
    cache = type("Cache", (), {"positions": np.concatenate([lap, lap + [0.5, 0, 0]])})()
    place = cache.positions[:, :2].astype(np.float32)
    noise = np.random.default_rng(1).normal(size=place.shape).astype(np.float32)
    outputs = {"global": place, "all": noise, "points": place, "fusion": noise, "image": noise}
    monkeypatch.setattr(lcpr_jax.embed, "embed_sequence", lambda *a, **k: outputs)
    config = tiny_config()
    config.eval.min_gap = 5
    scores = validate(None, None, [cache], config, forward=lambda *a: None)
    assert scores["val_max_f1"] > 0.9 > scores["val_max_f1_all"]
    assert scores["val_max_f1_points"] == scores["val_max_f1"]
