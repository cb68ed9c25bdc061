"""Conv-Patch Embedding: three 3x3 convolutions, then PxP patches projected to D tokens."""

import flax.linen as nn
import jax
from jax import lax

from lcpr_jax.models.batch_norm import fold_batch_norm
from lcpr_jax.models.dense import Dense
from lcpr_jax.models.init import layer_init


class ConvPatchEmbed(nn.Module):
    """Image -> patch tokens (paper III-A.1; no position embedding).

    Attributes:
      channels: C, channels of the three convolutions (16 in the paper).
      patch_size: P, side of the non-overlapping patches of the stride-2 feature map.
      token_dim: D, width of the output tokens.
      axis_name: passed to every BatchNorm for cross-replica statistics.
      bn_momentum: running-statistics momentum of every BatchNorm (Flax convention).
      init_scheme: "flax" or "torch" initialisers (lcpr_jax.models.init).
    """

    channels: int = 16
    patch_size: int = 8
    token_dim: int = 256
    axis_name: str | None = None
    bn_momentum: float = 0.9
    init_scheme: str = "flax"

    @nn.compact
    def __call__(self, images: jax.Array, train: bool = False) -> jax.Array:
        """float32 `[B, H, W, 3]` -> tokens `[B, (H/2/P) * (W/2/P), D]` in raster order."""
        x = images
        fold = not train and not self.is_initializing()
        for i, stride in enumerate((2, 1, 1)):
            # Explicit padding 1 (not "SAME") so stride 2 pads like PyTorch's padding=1.
            conv = nn.Conv(
                self.channels,
                (3, 3),
                strides=(stride, stride),
                padding=((1, 1), (1, 1)),
                use_bias=False,
                name=f"conv{i}",
                **layer_init(self.init_scheme, 9 * x.shape[-1]),
            )
            bn = nn.BatchNorm(
                use_running_average=not train,
                momentum=self.bn_momentum,
                axis_name=self.axis_name,
                name=f"bn{i}",
            )
            if fold:  # eval: the BatchNorm folded into the kernel (models/batch_norm.py)
                kernel, offset = fold_batch_norm(conv.variables["params"]["kernel"], bn)
                x = lax.conv_general_dilated(
                    x,
                    kernel,
                    (stride, stride),
                    ((1, 1), (1, 1)),
                    dimension_numbers=("NHWC", "HWIO", "NHWC"),
                )
                x = nn.relu(x + offset)
            else:
                x = nn.relu(bn(conv(x)))
        b, h, w, c = x.shape
        p = self.patch_size
        if h % p or w % p:
            raise ValueError(f"ConvPatchEmbed: feature map {h}x{w} is not divisible by P={p}")
        # [B, h/P, P, w/P, P, C] -> [B, h/P, w/P, P, P, C]: each patch flattened row-major.
        x = x.reshape(b, h // p, p, w // p, p, c).transpose(0, 1, 3, 2, 4, 5)
        x = x.reshape(b, (h // p) * (w // p), p * p * c)
        return Dense(self.token_dim, name="proj", **layer_init(self.init_scheme, x.shape[-1]))(x)


def stem_feature_map(image_size) -> tuple[int, int]:
    """(h, w) of the feature map the patches tile for an `(H, W)` image: the stride-2
    convolution (kernel 3, padding 1) gives ceil(H / 2) x ceil(W / 2)."""
    height, width = (int(s) for s in image_size)
    return (height + 1) // 2, (width + 1) // 2


def num_patches(image_size, patch_size: int) -> int:
    """Tokens ConvPatchEmbed makes from an `(H, W)` image."""
    map_h, map_w = stem_feature_map(image_size)
    return (map_h // patch_size) * (map_w // patch_size)


__all__ = ["ConvPatchEmbed", "num_patches", "stem_feature_map"]
