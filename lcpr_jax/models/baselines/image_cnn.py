"""A ResNet-18-style image CNN for the fusion baselines, trained from scratch."""

from collections.abc import Sequence

import flax.linen as nn
import jax

from lcpr_jax.models.init import layer_init


class BasicBlock(nn.Module):
    """Two 3x3 conv + BN, identity or 1x1 shortcut, ReLU. `[B, H, W, C]` -> `[B, H/s, W/s, dim]`."""

    dim: int
    stride: int = 1
    axis_name: str | None = None
    bn_momentum: float = 0.9  # BatchNorm running statistics, Flax convention
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        bn = lambda name: nn.BatchNorm(  # noqa: E731
            use_running_average=not train,
            momentum=self.bn_momentum,
            axis_name=self.axis_name,
            name=name,
        )
        s = (self.stride, self.stride)
        h = nn.Conv(
            self.dim,
            (3, 3),
            strides=s,
            use_bias=False,
            name="conv1",
            **layer_init(self.init_scheme, 9 * x.shape[-1]),
        )(x)
        h = nn.relu(bn("bn1")(h))
        init = layer_init(self.init_scheme, 9 * self.dim)
        h = nn.Conv(self.dim, (3, 3), use_bias=False, name="conv2", **init)(h)
        h = bn("bn2")(h)
        if self.stride != 1 or x.shape[-1] != self.dim:
            x = bn("bn_short")(
                nn.Conv(
                    self.dim,
                    (1, 1),
                    strides=s,
                    use_bias=False,
                    name="short",
                    **layer_init(self.init_scheme, x.shape[-1]),
                )(x)
            )
        return nn.relu(x + h)


class ImageCNN(nn.Module):
    """7x7/2 stem + 3x3/2 max pool, then one stage of `blocks_per_stage` basic blocks per
    entry of `stage_dims` (stride 2 from the second stage on), then a 1x1 conv to
    `out_dim`. `[B, H, W, 3]` -> `[B, H / 2^(1 + len(stage_dims)), ..., out_dim]`.

    MinkLoc++ uses ImageNet-pretrained ResNet-18 layers 1-3 the same way; no weights can
    be downloaded here, so this one starts from scratch.
    """

    stem_dim: int = 64
    stage_dims: Sequence[int] = (64, 128, 256)
    blocks_per_stage: int = 2
    out_dim: int = 128
    axis_name: str | None = None
    bn_momentum: float = 0.9  # BatchNorm running statistics, Flax convention
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, images: jax.Array, train: bool = False) -> jax.Array:
        x = nn.Conv(
            self.stem_dim,
            (7, 7),
            strides=(2, 2),
            use_bias=False,
            name="stem",
            **layer_init(self.init_scheme, 49 * images.shape[-1]),
        )(images)
        x = nn.BatchNorm(
            use_running_average=not train,
            momentum=self.bn_momentum,
            axis_name=self.axis_name,
            name="stem_bn",
        )(x)
        x = nn.max_pool(nn.relu(x), (3, 3), strides=(2, 2), padding="SAME")
        for s, dim in enumerate(self.stage_dims):
            for b in range(self.blocks_per_stage):
                stride = 2 if s > 0 and b == 0 else 1
                x = BasicBlock(
                    dim,
                    stride,
                    self.axis_name,
                    self.bn_momentum,
                    self.init_scheme,
                    name=f"stage{s}_block{b}",
                )(x, train)
        init = layer_init(self.init_scheme, x.shape[-1])
        return nn.Conv(self.out_dim, (1, 1), name="head", **init)(x)
