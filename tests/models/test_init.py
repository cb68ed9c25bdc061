"""model.init="torch" draws every Dense and Conv the way PyTorch initialises the reference."""

import jax
import numpy as np
import pytest
import torch

from lcpr_jax.errors import ConfigError
from lcpr_jax.models import build_model
from lcpr_jax.models.init import layer_init
from tests.models.helpers import get_config
from tests.models.test_parity_blocks import CASES
from tests.reference.convert import _flatten, _to_torch

LAYERS = (torch.nn.Linear, torch.nn.Conv1d, torch.nn.Conv2d)


def _pairs(scheme: str, cases):
    """[(path, torch bound 1/sqrt(fan_in), Linen values in torch layout, torch's own values)]
    for every weight and bias of the Linear and Conv layers of each reference block
    (the parity test's blocks: every kind of layer of LCPR, small)."""
    out = []
    for case in cases:
        block, make_ref, inputs, _ = CASES[case]
        variables = block.clone(init_scheme=scheme).init(jax.random.key(0), *inputs)
        linen = _flatten(variables["params"])
        torch.manual_seed(0)
        for name, module in make_ref().named_modules():
            if not isinstance(module, LAYERS):
                continue
            fan_in, _ = torch.nn.init._calculate_fan_in_and_fan_out(module.weight)
            bound = 1.0 / np.sqrt(fan_in)
            path = tuple(name.split("."))
            for leaf, tensor in (("kernel", module.weight), ("bias", module.bias)):
                if tensor is None:
                    continue
                _, value = _to_torch(module, leaf, np.asarray(linen[(*path, leaf)]))
                assert value.shape == tuple(tensor.shape), name  # same layout, same fan-in
                out.append((f"{case}/{name}.{leaf}", bound, value, tensor.detach().numpy()))
    return out


# Conv2d, Linear with and without bias and the depthwise Conv1d; the slow test adds
# every other block of the network (the point stem's [features; xyz] input among them).
FAST_CASES = ("conv_patch_embed", "irffn")


def _check_torch_scheme(pairs):
    for name, bound, ours, theirs in pairs:
        for label, w in (("linen", ours), ("torch", theirs)):
            assert np.abs(w).max() <= bound * (1 + 1e-6), f"{label} {name} exceeds 1/sqrt(fan_in)"
            # U(-b, b): std b/sqrt(3); the sample std of n draws is off by ~0.45/sqrt(n).
            rel = abs(w.std() / (bound / np.sqrt(3)) - 1)
            assert rel < 5 * 0.45 / np.sqrt(w.size) + 0.01, f"{label} {name}: std off by {rel:.2f}"
            assert abs(w.mean()) < 5 * bound / np.sqrt(3 * w.size), f"{label} {name}: mean"
    # All layers pooled, in units of their bound: the same U(-1, 1) on both sides.
    ours = np.concatenate([w.ravel() / b for _, b, w, _ in pairs])
    theirs = np.concatenate([w.ravel() / b for _, b, _, w in pairs])
    np.testing.assert_allclose(ours.std(), theirs.std(), rtol=0.02)
    np.testing.assert_allclose(np.abs(ours).max(), np.abs(theirs).max(), rtol=0.01)


def test_torch_scheme_matches_pytorch_bounds_and_spread():
    pairs = _pairs("torch", FAST_CASES)
    assert len(pairs) >= 8  # every weight and bias of those blocks' Linear/Conv layers
    _check_torch_scheme(pairs)


@pytest.mark.slow
def test_torch_scheme_matches_pytorch_in_every_block():
    _check_torch_scheme(_pairs("torch", sorted(CASES)))


def test_flax_scheme_differs_from_pytorch():
    # Lecun normal kernels have std 1/sqrt(fan_in) and exceed the torch bound; biases are 0.
    pairs = _pairs("flax", ("irffn",))
    kernels = [(b, w) for name, b, w, _ in pairs if name.endswith("kernel") and w.size > 100]
    pooled = np.concatenate([w.ravel() / b for b, w in kernels])
    assert pooled.std() > 0.9 and np.abs(pooled).max() > 1.5
    assert all(not np.any(w) for name, _, w, _ in pairs if name.endswith("bias"))


def test_unknown_scheme_is_a_config_error():
    with pytest.raises(ConfigError, match="model.init='kaiming'"):
        layer_init("kaiming", 8)
    cfg = get_config("tiny")
    cfg.model.init = "xavier"
    with pytest.raises(ConfigError, match="model.init"):
        build_model(cfg.model)


def test_bad_bn_momentum_is_a_config_error():
    cfg = get_config("tiny")
    cfg.model.bn_momentum = 1.5
    with pytest.raises(ConfigError, match="model.bn_momentum=1.5"):
        build_model(cfg.model)
