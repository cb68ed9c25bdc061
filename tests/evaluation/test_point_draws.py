"""eval.point_draws: every network row describes a frame by the mean of K draws of its
points (evaluate and the loop detector alike); draw k is the cache of data.seed + k."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from configs.default import get_config
from lcpr_jax.data.preprocess import RESAMPLE_SEED, model_inputs, resample_points
from lcpr_jax.embed import embed_sequence
from lcpr_jax.errors import ConfigError
from lcpr_jax.evaluation.loop_detector import LoopDetector
from lcpr_jax.evaluation.point_draws import average, draw_data_config, point_draws
from lcpr_jax.evaluation.run import evaluate, random_variables
from lcpr_jax.retrieval import metrics
from tests.data.test_lidar_only import lidar_config, write_lidar_only_sequence
from tests.evaluation.toy import ToyNet


@pytest.mark.parametrize("bad", [0, -2, True])  # a float or a string: ConfigDict refuses
def test_point_draws_must_be_a_positive_integer(bad):
    e = get_config("tiny").eval
    e.point_draws = bad
    with pytest.raises(ConfigError, match="eval.point_draws"):
        point_draws(e)


def test_draw_k_is_the_cache_of_the_next_seeds_and_leaves_the_config_alone():
    data = get_config("tiny").data
    data.seed = 4
    assert draw_data_config(data, 3).seed == 7
    assert data.seed == 4


def test_average_is_the_normalised_mean_of_each_key():
    rng = np.random.default_rng(0)
    draws = [{"s": {"full": rng.normal(size=(5, 8)), "points": rng.normal(size=(5, 4))}}]
    draws.append({"s": {k: rng.normal(size=v.shape) for k, v in draws[0]["s"].items()}})
    out = average(draws)
    for key in ("full", "points"):
        mean = (draws[0]["s"][key] + draws[1]["s"][key]) / 2
        want = mean / np.linalg.norm(mean, axis=1, keepdims=True)
        np.testing.assert_allclose(out["s"][key], want, rtol=1e-6)
        assert out["s"][key].dtype == np.float32


class PointToy(nn.Module):
    """A LiDAR-only toy network (compiles in a second): points -> L2-normalised `[B, 8]`."""

    inputs = ("points",)

    @nn.compact
    def __call__(self, images, points, train=False):
        out = nn.Dense(8)(jnp.concatenate([points.max(axis=1), points.mean(axis=1)], -1))
        return out / jnp.linalg.norm(out, axis=-1, keepdims=True)


def test_evaluate_averages_the_draws_caches(tmp_path):
    """The untrained row with 3 draws scores what the mean of the three caches' descriptors
    (seeds 0, 1, 2, each prepared on the way) scores."""
    from lcpr_jax.data.pipeline import ensure_caches

    write_lidar_only_sequence(tmp_path)
    config = lidar_config(tmp_path)
    config.eval.point_draws = 3
    config.eval.scan_context = False
    model = PointToy()
    results = evaluate(config, tmp_path / "run", checkpoint="none", progress=False, model=model)
    assert results["point_draws"] == 3
    assert "mean of 3 random draws" in results["table"]
    made = sorted(p.name for p in (tmp_path / "cache").glob("00_*"))
    assert [name.rpartition("_seed")[2] for name in made[1:]] == ["1", "2"], made

    variables = random_variables(model, config.data, int(config.seed))
    per_draw = []
    for k in range(3):
        (cache,) = ensure_caches(draw_data_config(config.data, k), ["00"], progress=False)
        per_draw.append(embed_sequence(model, variables, cache, config.data, 4, progress=False))
    assert not np.allclose(per_draw[0], per_draw[1])  # the draws differ
    mean = np.mean(per_draw, axis=0)
    mean /= np.linalg.norm(mean, axis=1, keepdims=True)
    want = metrics.loop_closure_pr(mean, cache.positions, config.eval.d_pos, config.eval.min_gap)
    got = results["methods"]["LCPR (untrained)"]["00"]
    assert got["max_f1"] == pytest.approx(want.max_f1)
    assert got["threshold_at_max_f1"] == pytest.approx(want.threshold_at_max_f1, rel=1e-5)


def test_loop_detector_describes_a_frame_by_the_mean_of_its_draws():
    config = get_config("tiny")
    d = config.data
    model = ToyNet()
    h, w = d.image_size
    variables = model.init(
        jax.random.key(0),
        np.zeros((1, h, w, 3), np.float32),
        np.zeros((1, d.num_points, 3), np.float32),
    )
    rng = np.random.default_rng(1)
    image = rng.integers(0, 255, (40, 60, 3), dtype=np.uint8)
    scan = rng.normal(0, 15, (3 * d.num_points, 3)).astype(np.float32)
    one = LoopDetector(model, variables, d)
    three = LoopDetector(model, variables, d, point_draws=3)
    images, points = three.preprocess(image, scan)
    assert images.shape[0] == points.shape[0] == 3
    # Draw 0 is the single-draw detector's frame; the others are other subsets.
    np.testing.assert_array_equal(points[0], one.preprocess(image, scan)[1][0])
    assert not np.allclose(points[0], points[1])
    want_points = resample_points(scan, d.num_points, np.random.default_rng([RESAMPLE_SEED, 2]))
    np.testing.assert_array_equal(points[2], model_inputs(None, want_points, d.point_scale)[1])
    rows = np.asarray(model.apply(variables, images, points, train=False), np.float64)
    mean = rows.mean(axis=0)
    np.testing.assert_allclose(
        three.describe(image, scan), mean / np.linalg.norm(mean), rtol=1e-5, atol=1e-6
    )
    with pytest.raises(ConfigError, match="point_draws"):
        LoopDetector(model, variables, d, point_draws=0)
