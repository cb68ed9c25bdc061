"""embed_sequence: frame order, padding of the last batch, one compilation, dict outputs."""

import jax
import numpy as np
import pytest

from configs.default import get_config
from lcpr_jax.data.cache import write_sequence_cache
from lcpr_jax.data.preprocess import model_inputs
from lcpr_jax.embed import embed_sequence, make_forward
from lcpr_jax.errors import DataError
from tests.evaluation.toy import ToyNet


@pytest.fixture
def cache(tmp_path):
    data = get_config("tiny").data
    rng = np.random.default_rng(0)
    n = 11
    h, w = data.image_size
    return data, write_sequence_cache(
        tmp_path / "c",
        rng.integers(0, 255, (n, h, w, 3), dtype=np.uint8),
        rng.normal(0, 20, (n, data.num_points, 3)).astype(np.float32),
        rng.normal(size=(n, 3)),
        np.arange(n, dtype=np.float64),
        {"sequence": "t"},
    )


def test_embed_matches_per_frame_forward(cache):
    data, c = cache
    model = ToyNet()
    imgs, pts = model_inputs(c.images[:1], c.points[:1], data.point_scale)
    variables = model.init(jax.random.key(0), imgs, pts)
    out = embed_sequence(model, variables, c, data, batch_size=4, progress=False)
    assert out.shape == (11, 8) and out.dtype == np.float32
    imgs, pts = model_inputs(c.images[:], c.points[:], data.point_scale)
    want = np.asarray(model.apply(variables, imgs, pts))
    np.testing.assert_allclose(out, want, rtol=1e-5, atol=1e-6)


def test_embed_compiles_once_and_returns_dicts(cache):
    data, c = cache
    model = ToyNet()
    imgs, pts = model_inputs(c.images[:1], c.points[:1], data.point_scale)
    variables = model.init(jax.random.key(0), imgs, pts)
    fwd = make_forward(model, method="branch_descriptors")
    out = embed_sequence(None, variables, c, data, batch_size=4, progress=False, forward=fwd)
    assert fwd._cache_size() == 1
    assert set(out) == {"image", "points", "fusion"} and out["points"].shape == (11, 3)
    last = model_inputs(c.images[-1:], c.points[-1:], data.point_scale)[1][0].mean(0)
    np.testing.assert_allclose(out["points"][-1], last / np.linalg.norm(last), rtol=1e-4)


def test_embed_rejects_cache_of_other_size(cache):
    data, c = cache
    other = get_config().data
    with pytest.raises(DataError, match="image_size"):
        embed_sequence(lambda v, i, p: i.mean((1, 2)), {}, c, other, progress=False)


# ~12 s a variant (six small compiles): the variant without interaction only with the slow tests.
@pytest.mark.parametrize(
    "variant", ["tiny", pytest.param("tiny+no_interaction", marks=pytest.mark.slow)]
)
def test_branch_parallel_forward_equals_the_plain_forward(variant):
    from lcpr_jax.embed import BranchParallelForward
    from lcpr_jax.models import build_model
    from tests.models.helpers import random_inputs, random_variables

    config = get_config(variant)
    model = build_model(config.model)
    assert BranchParallelForward.applies_to(model)
    assert not BranchParallelForward.applies_to(build_model(get_config("tiny+concat").model))
    turned = get_config("tiny")
    turned.model.point_turns = 2  # its parts describe one turn: the plain forward serves
    assert not BranchParallelForward.applies_to(build_model(turned.model))
    images, points = random_inputs(config, 2, seed=0)
    variables = random_variables(model, images[:1], points[:1], seed=0)
    plain_forward, parallel_forward = make_forward(model), BranchParallelForward(model)
    plain = np.asarray(plain_forward(variables, images, points))
    parallel = np.asarray(parallel_forward(variables, images, points))
    np.testing.assert_allclose(parallel, plain, rtol=1e-6, atol=1e-6)
    # One image for two draws of the points (the loop detector's): its part runs once.
    # (The same shapes as above, so only the one-row image part compiles again.)
    repeated = np.repeat(images[:1], 2, axis=0)
    want = np.asarray(plain_forward(variables, repeated, points))
    once = parallel_forward(variables, repeated, points, one_image=True)
    np.testing.assert_allclose(np.asarray(once), want, rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="no extra inputs"):
        BranchParallelForward(model)(variables, images, points, range_images=images)
