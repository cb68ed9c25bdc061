"""Point Cloud Embedding: shared MLPs, FPS + kNN sample-and-group stages, coordinate encoding."""

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
from jax import lax

from lcpr_jax.models.batch_norm import batch_norm_relu_max, fold_batch_norm, small_matmul
from lcpr_jax.models.dense import Dense
from lcpr_jax.models.init import layer_init
from lcpr_jax.ops import farthest_point_sample, gather_points, knn_indices
from lcpr_jax.ops.matmul import dense_dot_general, rows_matmul


class SampleAndGroup(nn.Module):
    """One stage: FPS centres, k nearest neighbours, `[f_q - f_s; p_q - p_s]`, MLPs, max over k.

    The first Dense is linear in its input, so W [f_q - f_s; p_q - p_s] equals
    (W [f; p])_q - (W [f; p])_s: it is applied to the N input points before the
    gather instead of to the S * k neighbours (same numbers up to rounding; the
    PyTorch reference in tests/reference computes it the plain way). In eval mode each
    BatchNorm is folded into its Dense (`_folded_eval`; training runs the plain code).
    """

    num_centres: int
    num_neighbours: int
    dims: Sequence[int]
    start_index: int = 0
    axis_name: str | None = None
    bn_momentum: float = 0.9  # BatchNorm running statistics, Flax convention
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, xyz: jax.Array, features: jax.Array, train: bool = False):
        """xyz `[B, N, 3]`, features `[B, N, C]` -> (centres `[B, S, 3]`, `[B, S, dims[-1]]`)."""
        centre_idx = farthest_point_sample(xyz, self.num_centres, self.start_index)  # [B, S]
        centres = gather_points(xyz, centre_idx)
        nbr_idx = knn_indices(centres, xyz, self.num_neighbours)  # [B, S, k]
        # Kernel rows: features first, then coordinates, as the concatenated input.
        fan_in = features.shape[-1] + 3
        inputs = jnp.concatenate([features, xyz], axis=-1)  # [B, N, C + 3]
        denses = [
            nn.Dense(
                dim,
                use_bias=False,
                dot_general=dense_dot_general,
                name=f"fc{i}",
                **layer_init(self.init_scheme, self.dims[i - 1] if i else fan_in),
            )
            for i, dim in enumerate(self.dims)
        ]
        # Train mode, one device: the last BatchNorm + ReLU + max over k as one custom-VJP
        # function (`GroupMaxBatchNorm`, the same variables as nn.BatchNorm's).
        fused_tail = train and self.axis_name is None and not self.is_initializing()
        last = len(self.dims) - 1
        bns = [
            (GroupMaxBatchNorm if fused_tail and i == last else nn.BatchNorm)(
                use_running_average=not train,
                momentum=self.bn_momentum,
                axis_name=self.axis_name,
                name=f"bn{i}",
            )
            for i in range(len(self.dims))
        ]
        if not train and not self.is_initializing():
            return centres, _folded_eval(inputs, nbr_idx, centre_idx, denses, bns)
        projected = denses[0](inputs)  # [B, N, dims[0]]
        h = gather_points(projected, nbr_idx) - gather_points(projected, centre_idx)[:, :, None, :]
        for i, (dense, bn) in enumerate(zip(denses, bns, strict=True)):
            if i > 0:
                h = dense(h)
            if fused_tail and i == last:
                return centres, bn(h)
            h = nn.relu(bn(h))
        return centres, jnp.max(h, axis=2)


class GroupMaxBatchNorm(nn.Module):
    """Train-mode `max_k relu(nn.BatchNorm(x))` over the neighbours of `[B, S, k, C]`:
    `models.batch_norm.batch_norm_relu_max` with nn.BatchNorm's variables (params scale,
    bias; batch_stats mean, var) and running-average update, for one device (no
    axis_name). Same forward as the plain modules, gradients equal up to rounding."""

    use_running_average: bool = False
    momentum: float = 0.9
    epsilon: float = 1e-5
    axis_name: str | None = None

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        if self.use_running_average or self.axis_name is not None:
            raise ValueError("GroupMaxBatchNorm: train mode on one device only")
        c = x.shape[-1]
        scale = self.param("scale", nn.initializers.ones, (c,), jnp.float32)
        bias = self.param("bias", nn.initializers.zeros, (c,), jnp.float32)
        ra_mean = self.variable("batch_stats", "mean", lambda: jnp.zeros((c,), jnp.float32))
        ra_var = self.variable("batch_stats", "var", lambda: jnp.ones((c,), jnp.float32))
        out, mean, var = batch_norm_relu_max(x, scale, bias, self.epsilon)
        if not self.is_initializing():
            ra_mean.value = self.momentum * ra_mean.value + (1 - self.momentum) * mean
            ra_var.value = self.momentum * ra_var.value + (1 - self.momentum) * var
        return out


def _folded_eval(inputs, nbr_idx, centre_idx, denses, bns):
    """SampleAndGroup's MLPs and max in eval mode, each BatchNorm folded into its Dense.

    The same function as the train-mode code with running statistics, up to rounding (the
    parity tests compare it with the PyTorch reference). With the last BatchNorm's slope in
    the kernel, `max_k relu(z_k + b) = relu(max_k z_k + b)` (adding b and ReLU are monotone),
    so the last offset and ReLU run on `[B, S, C]`, not on the `[B, S, k, C]` neighbourhood,
    and the neighbourhood's element-wise work before each product shrinks to an add and a
    ReLU. Paper size, batch 1, side by side on the shared CPU: ~10 % less CPU time a forward.
    """
    folded = [
        fold_batch_norm(d.variables["params"]["kernel"], bn)
        for d, bn in zip(denses, bns, strict=True)
    ]
    return stage_rows(rows_matmul(inputs, folded[0][0]), nbr_idx, centre_idx, folded)


def stage_rows(projected, nbr_idx, centre_idx, folded):
    """A stage's eval-mode output for the centres of `centre_idx` `[B, S']` (any subset of
    the stage's centres, with their neighbours `nbr_idx` `[B, S', k]`): `[B, S', C]`.

    projected: the stage input times the first folded kernel, `[B, N, dims[0]]`; folded:
    the (kernel, offset) pairs of the stage's BatchNorm-folded Dense layers. Each centre's
    row depends only on its own neighbourhood.
    """
    h = gather_points(projected, nbr_idx) - gather_points(projected, centre_idx)[:, :, None, :]
    for i in range(1, len(folded)):
        h = rows_matmul(nn.relu(h + folded[i - 1][1]), folded[i][0])
    return nn.relu(max_by_halves(h, axis=2) + folded[-1][1])


def max_by_halves(x: jax.Array, axis: int) -> jax.Array:
    """`jnp.max(x, axis)` as element-wise maxima of halves (the same numbers).

    A reduce right after a product makes XLA's CPU backend fuse both into one YNNPACK
    kernel, which ran the point stages' products ~20 % slower at batch 1 than a product
    alone; element-wise maxima leave the product on its own.
    """
    while x.shape[axis] > 1:
        n = x.shape[axis]
        half = lax.slice_in_dim(x, 0, n // 2, axis=axis)
        rest = lax.slice_in_dim(x, n // 2, 2 * (n // 2), axis=axis)
        top = jnp.maximum(half, rest)
        if n % 2:
            top = jnp.concatenate([top, lax.slice_in_dim(x, n - 1, n, axis=axis)], axis=axis)
        x = top
    return jnp.squeeze(x, axis)


class PointEmbed(nn.Module):
    """Points -> point tokens with their centres (paper III-A.2).

    Attributes:
      mlp_dims: widths of the shared per-point MLPs (64, 64).
      num_centres: FPS centres per stage (512, 256).
      num_neighbours: k of the kNN neighbourhoods (32).
      stage_dims: MLP widths per stage ((128, 128), (256, 256)); the last width
        must equal token_dim.
      token_dim: D; the stage-2 centre coordinates pass through Dense(3 -> D)
        and are added as the positional encoding.
      fps_start_index: index FPS takes first in each cloud.
    """

    mlp_dims: Sequence[int] = (64, 64)
    num_centres: Sequence[int] = (512, 256)
    num_neighbours: int = 32
    stage_dims: Sequence[Sequence[int]] = ((128, 128), (256, 256))
    token_dim: int = 256
    fps_start_index: int = 0
    axis_name: str | None = None
    bn_momentum: float = 0.9  # BatchNorm running statistics, Flax convention
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @classmethod
    def from_fields(cls, owner: nn.Module) -> "PointEmbed":
        """The PointEmbed of a network that declares the same point fields (point_mlp_dims,
        num_centres, num_neighbours, stage_dims, token_dim, fps_start_index, axis_name,
        bn_momentum, init_scheme),
        e.g. LCPRNet and the late_fusion baseline; call it in the owner's `setup`."""
        return cls(
            tuple(owner.point_mlp_dims),
            tuple(owner.num_centres),
            owner.num_neighbours,
            tuple(tuple(d) for d in owner.stage_dims),
            owner.token_dim,
            owner.fps_start_index,
            owner.axis_name,
            owner.bn_momentum,
            owner.init_scheme,
        )

    @nn.compact
    def __call__(self, points: jax.Array, train: bool = False):
        """float32 `[B, N, 3]` -> (tokens `[B, S2, D]`, centres `[B, S2, 3]`), in FPS order."""
        f = points
        fold = not train and not self.is_initializing()
        for i, dim in enumerate(self.mlp_dims):
            init = layer_init(self.init_scheme, f.shape[-1])
            dense = nn.Dense(
                dim, use_bias=False, dot_general=dense_dot_general, name=f"mlp{i}", **init
            )
            bn = nn.BatchNorm(
                use_running_average=not train,
                momentum=self.bn_momentum,
                axis_name=self.axis_name,
                name=f"bn{i}",
            )
            if fold:  # eval: BatchNorm folded into the kernel (models/batch_norm.py)
                f = point_features(f, [fold_batch_norm(dense.variables["params"]["kernel"], bn)])
            else:
                f = nn.relu(bn(dense(f)))
        xyz = points
        for s, (num, dims) in enumerate(zip(self.num_centres, self.stage_dims, strict=True)):
            xyz, f = SampleAndGroup(
                num,
                self.num_neighbours,
                tuple(dims),
                self.fps_start_index,
                self.axis_name,
                self.bn_momentum,
                self.init_scheme,
                name=f"stage{s}",
            )(xyz, f, train)
        pos = Dense(self.token_dim, name="pos", **layer_init(self.init_scheme, 3))
        if fold:  # the same Dense 3 -> D as multiply-adds (models/batch_norm.small_matmul)
            v = pos.variables["params"]
            return add_position(f, xyz, (v["kernel"], v["bias"])), xyz
        tokens = f + pos(xyz)
        return tokens, xyz


def azimuth_order(centres: jax.Array) -> jax.Array:
    """int32 `[B, S]` permutation sorting `[B, S, 3]` centres by atan2(y, x) (stable)."""
    angle = jnp.arctan2(centres[..., 1], centres[..., 0])
    return jnp.argsort(angle, axis=1, stable=True).astype(jnp.int32)


# PointEmbed's eval-mode pieces (BatchNorm folded), as functions of the folded weights.
def point_features(points, mlp):
    """The per-point MLPs (eval, folded `mlp` pairs): `[B, N, 3]` -> `[B, N, mlp_dims[-1]]`."""
    f = points
    for kernel, offset in mlp:
        f = small_matmul(f, kernel) if f.shape[-1] <= 4 else rows_matmul(f, kernel)
        f = nn.relu(f + offset)
    return f


def add_position(features, centres, pos):
    """The last stage's features plus the position Dense of their centres (eval)."""
    kernel, bias = pos
    return features + (small_matmul(centres, kernel) + bias)
