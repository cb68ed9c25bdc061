"""NetVLAD equals PointNetVLAD's PyTorch NetVLADLoupe (with GatingContext) given its weights."""

import math

import jax
import numpy as np
import pytest
import torch

from lcpr_jax.models.baselines import NetVLAD

F = torch.nn.functional

B, N, D, K, OUT = 3, 40, 8, 4, 6


class GatingContext(torch.nn.Module):
    def __init__(self, dim, add_batch_norm):
        super().__init__()
        self.add_batch_norm = add_batch_norm
        self.gating_weights = torch.nn.Parameter(torch.randn(dim, dim) / math.sqrt(dim))
        if add_batch_norm:
            self.bn1 = torch.nn.BatchNorm1d(dim)
        else:
            self.gating_biases = torch.nn.Parameter(torch.randn(dim) / math.sqrt(dim))

    def forward(self, x):
        gates = x @ self.gating_weights
        gates = self.bn1(gates) if self.add_batch_norm else gates + self.gating_biases
        return x * torch.sigmoid(gates)


class NetVLADLoupe(torch.nn.Module):
    """PointNetVLAD's layer (input already `[B, N, D]`)."""

    def __init__(self, add_batch_norm):
        super().__init__()
        self.add_batch_norm = add_batch_norm
        s = 1 / math.sqrt(D)
        self.cluster_weights = torch.nn.Parameter(torch.randn(D, K) * s)
        self.cluster_weights2 = torch.nn.Parameter(torch.randn(1, D, K) * s)
        self.hidden1_weights = torch.nn.Parameter(torch.randn(K * D, OUT) * s)
        if add_batch_norm:
            self.bn1 = torch.nn.BatchNorm1d(K)
        else:
            self.cluster_biases = torch.nn.Parameter(torch.randn(K) * s)
        self.bn2 = torch.nn.BatchNorm1d(OUT)
        self.context_gating = GatingContext(OUT, add_batch_norm)

    def forward(self, x):
        activation = x @ self.cluster_weights
        if self.add_batch_norm:
            activation = self.bn1(activation.view(-1, K)).view(-1, N, K)
        else:
            activation = activation + self.cluster_biases
        activation = torch.softmax(activation, dim=-1)
        a = activation.sum(-2, keepdim=True) * self.cluster_weights2
        vlad = torch.transpose(torch.transpose(activation, 2, 1) @ x, 2, 1)  # [B, D, K]
        vlad = F.normalize(vlad - a, dim=1, p=2).reshape(-1, K * D)
        vlad = F.normalize(vlad, dim=1, p=2) @ self.hidden1_weights
        return self.context_gating(self.bn2(vlad))


def _convert(ref, add_batch_norm):
    """torch weights -> our params; the VLAD vector is flattened [K, D] here, [D, K] there."""
    t = lambda p: p.detach().numpy()  # noqa: E731
    hidden = t(ref.hidden1_weights).reshape(D, K, OUT).transpose(1, 0, 2).reshape(K * D, OUT)
    params = {
        "assign": {"kernel": t(ref.cluster_weights)},
        "centres": t(ref.cluster_weights2)[0].T,
        "reduce": {"kernel": hidden},
        "bn": {"scale": t(ref.bn2.weight), "bias": t(ref.bn2.bias)},
        "gating": {"gate": {"kernel": t(ref.context_gating.gating_weights)}},
    }
    if add_batch_norm:
        params["assign_bn"] = {"scale": t(ref.bn1.weight), "bias": t(ref.bn1.bias)}
        g = ref.context_gating.bn1
        params["gating"]["bn"] = {"scale": t(g.weight), "bias": t(g.bias)}
    else:
        params["assign"]["bias"] = t(ref.cluster_biases)
        params["gating"]["gate"]["bias"] = t(ref.context_gating.gating_biases)
    return params


@pytest.mark.parametrize("add_batch_norm", [True, False])
def test_matches_netvladloupe_in_training_mode(add_batch_norm):
    torch.manual_seed(0)
    ref = NetVLADLoupe(add_batch_norm)
    with torch.no_grad():  # non-trivial BN affine parameters
        for m in ref.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                m.weight.uniform_(0.5, 1.5)
                m.bias.uniform_(-0.5, 0.5)
    x = np.random.default_rng(0).normal(size=(B, N, D)).astype(np.float32)
    expected = ref.train()(torch.from_numpy(x)).detach().numpy()

    layer = NetVLAD(num_clusters=K, output_dim=OUT, gating=True, batch_norm=add_batch_norm)
    variables = jax.eval_shape(layer.init, jax.random.key(0), x)
    params = _convert(ref, add_batch_norm)
    assert jax.tree.structure(params) == jax.tree.structure(variables["params"])
    stats = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), variables.get("batch_stats", {}))
    with jax.default_matmul_precision("highest"):
        got, _ = jax.jit(lambda v, x: layer.apply(v, x, train=True, mutable=["batch_stats"]))(
            {"params": params, "batch_stats": stats}, x
        )
    np.testing.assert_allclose(got, expected, atol=1e-5, rtol=1e-5)
