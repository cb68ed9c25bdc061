"""The `pointnetvlad` baseline (Uy and Lee 2018): PointNet features, NetVLAD, context gating."""

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from lcpr_jax.models.baselines.netvlad import NetVLAD
from lcpr_jax.models.baselines.pooling import l2_normalize
from lcpr_jax.models.init import layer_init
from lcpr_jax.models.turns import mean_over_turns, turned_copies


class SharedMLP(nn.Module):
    """Per-point Dense + BatchNorm (+ ReLU) layers. `[B, N, C]` -> `[B, N, dims[-1]]`."""

    dims: Sequence[int]
    last_relu: bool = True
    axis_name: str | None = None
    bn_momentum: float = 0.9  # BatchNorm running statistics, Flax convention
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        for i, dim in enumerate(self.dims):
            init = layer_init(self.init_scheme, x.shape[-1])
            x = nn.Dense(dim, use_bias=False, name=f"fc{i}", **init)(x)
            x = nn.BatchNorm(
                use_running_average=not train,
                momentum=self.bn_momentum,
                axis_name=self.axis_name,
                name=f"bn{i}",
            )(x)
            if self.last_relu or i < len(self.dims) - 1:
                x = nn.relu(x)
        return x


class TNet(nn.Module):
    """PointNet's alignment network: `[B, N, k]` -> a `[B, k, k]` transform, identity at init.

    Attributes:
      dims: shared-MLP widths, then (after max pooling) the fully connected widths.
    """

    k: int
    dims: Sequence[int] = (64, 128, 1024, 512, 256)
    axis_name: str | None = None
    bn_momentum: float = 0.9  # BatchNorm running statistics, Flax convention
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        h = SharedMLP(
            self.dims[:3],
            axis_name=self.axis_name,
            bn_momentum=self.bn_momentum,
            init_scheme=self.init_scheme,
            name="mlp",
        )(x, train)
        h = jnp.max(h, axis=1)
        for i, dim in enumerate(self.dims[3:]):
            init = layer_init(self.init_scheme, h.shape[-1])
            h = nn.Dense(dim, use_bias=False, name=f"fc{i}", **init)(h)
            h = nn.BatchNorm(
                use_running_average=not train,
                momentum=self.bn_momentum,
                axis_name=self.axis_name,
                name=f"bn{i}",
            )(h)
            h = nn.relu(h)
        # Zero-initialised last layer: training starts from the identity transform.
        h = nn.Dense(self.k * self.k, kernel_init=nn.initializers.zeros, name="out")(h)
        return h.reshape(-1, self.k, self.k) + jnp.eye(self.k, dtype=h.dtype)


class PointNetVLAD(nn.Module):
    """PointNet shared MLPs (64-64-64-128-1024), NetVLAD (K=64), context gating, 256-d.

    Same call as LCPR: `(images, points [B, N, 3], train)` -> float32 `[B, output_dim]`,
    L2-normalised; the images are ignored. Invariant to the order of the points: every
    per-point layer is shared, and T-Net and NetVLAD pool over the point axis.

    Attributes:
      mlp_dims: shared MLP widths; the feature transform acts after the first two.
      input_transform / feature_transform: PointNet's 3x3 and 64x64 T-Nets.
      tnet_dims: T-Net widths (shared MLP x3, then fully connected x2).
    """

    mlp_dims: Sequence[int] = (64, 64, 64, 128, 1024)
    input_transform: bool = True
    feature_transform: bool = True
    tnet_dims: Sequence[int] = (64, 128, 1024, 512, 256)
    num_clusters: int = 64
    output_dim: int = 256
    point_turns: int = 1  # model.point_turns (models/turns.py)
    axis_name: str | None = None
    bn_momentum: float = 0.9  # BatchNorm running statistics, Flax convention
    init_scheme: str = "flax"  # lcpr_jax.models.init

    def setup(self):
        fields = dict(bn_momentum=self.bn_momentum, init_scheme=self.init_scheme)
        if self.input_transform:
            self.tnet_input = TNet(3, self.tnet_dims, self.axis_name, **fields)
        if self.feature_transform:
            self.tnet_feature = TNet(self.mlp_dims[1], self.tnet_dims, self.axis_name, **fields)
        self.mlp1 = SharedMLP(self.mlp_dims[:2], axis_name=self.axis_name, **fields)
        # PointNetVLAD's last layer has BatchNorm but no ReLU before NetVLAD.
        self.mlp2 = SharedMLP(
            self.mlp_dims[2:], last_relu=False, axis_name=self.axis_name, **fields
        )
        self.vlad = NetVLAD(
            self.num_clusters, self.output_dim, gating=True, axis_name=self.axis_name, **fields
        )

    inputs = ("points",)  # models/inputs.py: the arrays the forward reads

    def __call__(self, images: jax.Array, points: jax.Array, train: bool = False) -> jax.Array:
        return self.branch_descriptors(images, points, train)["points"]

    def branch_descriptors(self, images, points, train: bool = False) -> dict:
        """{"points": float32 `[B, output_dim]`}, L2-normalised (the mean over point_turns
        turns of the cloud when that is > 1, models/turns.py)."""
        x = turned_copies(points, self.point_turns)
        if self.input_transform:
            x = jnp.einsum("bnc,bcd->bnd", x, self.tnet_input(x, train))
        x = self.mlp1(x, train)
        if self.feature_transform:
            x = jnp.einsum("bnc,bcd->bnd", x, self.tnet_feature(x, train))
        x = self.mlp2(x, train)
        return {"points": l2_normalize(mean_over_turns(self.vlad(x, train), self.point_turns))}
