"""Each block of the network alone against its PyTorch reference (float32, highest precision)."""

import jax
import numpy as np
import pytest
import torch

from lcpr_jax.models import (
    IRFFN,
    ConvPatchEmbed,
    CrossAttention,
    NeXtVLAD,
    PointEmbed,
    SequenceInteraction,
    TransformerEncoder,
)
from tests.models.helpers import random_variables
from tests.models.torch_helpers import t
from tests.reference import lcpr_torch as ref
from tests.reference.convert import load_linen_variables

TOL = dict(rtol=1e-5, atol=1e-5)
RNG = np.random.default_rng(7)
TOKENS = RNG.standard_normal((4, 24, 32)).astype(np.float32)
# Batch 4: descriptor-level BatchNorm over 2 samples would amplify rounding.
OTHER = RNG.standard_normal((4, 40, 32)).astype(np.float32)
IMAGES = RNG.standard_normal((2, 32, 64, 3)).astype(np.float32)
POINTS = RNG.uniform(-1, 1, (2, 512, 3)).astype(np.float32)

# (Linen block, torch block, inputs, takes `train`)
CASES = {
    "conv_patch_embed": (
        ConvPatchEmbed(8, 4, 32),
        lambda: ref.ConvPatchEmbed(8, 4, 32),
        (IMAGES,),
        True,
    ),
    "point_embed": (
        PointEmbed((16, 16), (64, 32), 8, ((24, 24), (32, 32)), 32, fps_start_index=5),
        lambda: ref.PointEmbed((16, 16), (64, 32), 8, ((24, 24), (32, 32)), 32, 5),
        (POINTS,),
        False,  # train-mode BN of the point stem: test_parity_network's train test
    ),
    "transformer": (
        TransformerEncoder(32, num_heads=4, depth=2, mlp_ratio=2),
        lambda: ref.TransformerEncoder(32, 4, 2, 2),
        (TOKENS,),
        True,
    ),
    "cross_attention": (
        CrossAttention(32, num_heads=4),
        lambda: ref.CrossAttention(32, 4),
        (TOKENS, OTHER),
        False,
    ),
    "sequence_interaction": (
        SequenceInteraction(32, num_heads=4, mlp_ratio=2),
        lambda: ref.SequenceInteraction(32, 4, 2),
        (TOKENS, OTHER),
        True,
    ),
    "irffn": (IRFFN(32, expansion=3), lambda: ref.IRFFN(32, 3), (OTHER,), True),
    "nextvlad": (
        NeXtVLAD(expansion=2, groups=4, clusters=8, output_dim=16),
        lambda: ref.NeXtVLAD(32, 2, 4, 8, 16),
        (OTHER,),
        True,
    ),
}


def _variables(block, inputs):
    # random_variables traces `init(rng, images, points)`; blocks take their own inputs.
    return random_variables(block, *inputs, seed=1) if len(inputs) == 2 else _one(block, inputs)


def _one(block, inputs):
    class Wrap:  # random_variables wants two positional inputs
        def init(self, rng, x, _unused):
            return block.init(rng, x)

    return random_variables(Wrap(), inputs[0], None, seed=1)


PAIRS = [(n, tr) for n in sorted(CASES) for tr in (False, True) if CASES[n][3] or not tr]


@pytest.mark.parametrize(
    "name, train", PAIRS, ids=[f"{n}-{'train' if tr else 'eval'}" for n, tr in PAIRS]
)
def test_block_matches_torch(name, train):
    block, make_ref, inputs, takes_train = CASES[name]
    variables = _variables(block, inputs)
    kwargs = {"train": train} if takes_train or name == "point_embed" else {}
    mutable = ["batch_stats"] if train and "batch_stats" in variables else False
    with jax.default_matmul_precision("highest"):
        out = jax.jit(lambda v, *x: block.apply(v, *x, **kwargs, mutable=mutable))(
            variables, *inputs
        )
    if mutable:
        out = out[0]
    module = load_linen_variables(make_ref(), variables).train(train)
    with torch.no_grad():
        expected = module(*(t(x) for x in inputs))
    out = jax.tree.leaves(out)
    expected = [expected] if isinstance(expected, torch.Tensor) else list(expected)
    assert len(out) == len(expected)
    for got, want in zip(out, expected, strict=True):
        assert got.shape == tuple(want.shape)
        np.testing.assert_allclose(got, want.numpy(), **TOL)


# Blocks with BatchNorm, built at a given model.bn_momentum (Flax convention) on both sides.
MOMENTUM_CASES = {
    "conv_patch_embed": (
        lambda m: ConvPatchEmbed(8, 4, 32, bn_momentum=m),
        lambda m: ref.ConvPatchEmbed(8, 4, 32, bn_momentum=m),
        (IMAGES,),
    ),
    "irffn": (
        lambda m: IRFFN(32, expansion=3, bn_momentum=m),
        lambda m: ref.IRFFN(32, 3, bn_momentum=m),
        (OTHER,),
    ),
    "nextvlad": (
        lambda m: NeXtVLAD(expansion=2, groups=4, clusters=8, output_dim=16, bn_momentum=m),
        lambda m: ref.NeXtVLAD(32, 2, 4, 8, 16, bn_momentum=m),
        (OTHER,),
    ),
}


@pytest.mark.parametrize("momentum", [0.9, 0.99])
@pytest.mark.parametrize("name", sorted(MOMENTUM_CASES))
def test_running_statistics_after_one_step_match_torch(name, momentum):
    make, make_ref, inputs = MOMENTUM_CASES[name]
    block = make(momentum)
    variables = _variables(block, inputs)
    with jax.default_matmul_precision("highest"):
        _, updates = block.apply(variables, *inputs, train=True, mutable=["batch_stats"])
    module = load_linen_variables(make_ref(momentum), variables).train()
    counts = {}  # BatchNorm -> values per channel it normalised
    for layer in updates["batch_stats"]:
        bn = module.get_submodule(layer)
        bn.register_forward_hook(
            lambda mod, args, _out, layer=layer: counts.update(
                {layer: args[0].numel() // mod.num_features}
            )
        )
    with torch.no_grad():
        module(*(t(x) for x in inputs))
    for layer, stats in updates["batch_stats"].items():
        bn = module.get_submodule(layer)
        assert bn.momentum == pytest.approx(1 - momentum)
        old_mean = np.asarray(variables["batch_stats"][layer]["mean"])
        np.testing.assert_allclose(stats["mean"], bn.running_mean.numpy(), **TOL, err_msg=layer)
        # The step moved the statistics by (1 - momentum) of the way to the batch's.
        assert not np.allclose(stats["mean"], old_mean, atol=1e-3 * (1 - momentum)), layer
        # torch folds in the unbiased batch variance, Flax the biased one (n values a
        # channel): the same update once the batch variance is rescaled by n / (n - 1).
        old_var = np.asarray(variables["batch_stats"][layer]["var"])
        batch_var = (np.asarray(stats["var"]) - momentum * old_var) / (1 - momentum)
        n = counts[layer]
        expected = momentum * old_var + (1 - momentum) * batch_var * n / (n - 1)
        np.testing.assert_allclose(expected, bn.running_var.numpy(), rtol=1e-4, err_msg=layer)
