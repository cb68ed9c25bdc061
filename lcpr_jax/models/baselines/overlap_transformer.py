"""The `overlap_transformer` baseline (Ma et al. 2022): range image, height-collapsing
convolutions, a transformer over the columns, NetVLAD; invariant to yaw steps of 360/width deg."""

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from lcpr_jax.models.baselines.netvlad import NetVLAD
from lcpr_jax.models.baselines.pooling import l2_normalize
from lcpr_jax.models.init import layer_init
from lcpr_jax.ops.range_image import project_jnp


class EncoderLayer(nn.Module):
    """PyTorch's default TransformerEncoderLayer: post-LayerNorm, ReLU MLP, no dropout.

    No position embedding, so it is equivariant to a permutation of the tokens.
    `[B, S, D]` -> `[B, S, D]`.
    """

    num_heads: int = 4
    mlp_dim: int = 1024
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        h = nn.MultiHeadDotProductAttention(num_heads=self.num_heads, name="attn")(x, x)
        x = nn.LayerNorm(epsilon=1e-5, name="ln1")(x + h)
        # The attention keeps Flax's init (torch's nn.MultiheadAttention has its own, xavier).
        h = nn.Dense(self.mlp_dim, name="fc1", **layer_init(self.init_scheme, x.shape[-1]))(x)
        init = layer_init(self.init_scheme, self.mlp_dim)
        h = nn.Dense(x.shape[-1], name="fc2", **init)(nn.relu(h))
        return nn.LayerNorm(epsilon=1e-5, name="ln2")(x + h)


class OverlapTransformer(nn.Module):
    """Range image `[B, height, width]` (given, or computed inside from the points), then:
    convolutions with kernel (k, 1) and stride (s, 1) that collapse the height while
    keeping every column, a max over what height is left -> `[B, width, C]` column
    tokens; Dense to `token_dim`; a transformer over the columns; concat(tokens,
    transformer output) -> Dense `vlad_input_dim`, L2 per column; NetVLAD; L2.

    Yaw invariance: rotating the scan by m * 360/width degrees rolls the range image
    by m columns; every layer acts on columns alone or symmetrically over all of them
    (kernel width 1, attention without position embedding, NetVLAD sums), so the
    descriptor does not change.

    Same call as LCPR: `(images, points [B, N, 3] / point_scale, train)` -> float32
    `[B, output_dim]`, L2-normalised; the images are ignored.
    """

    point_scale: float = 50.0
    fov_up: float = 3.0
    fov_down: float = -25.0
    height: int = 64
    width: int = 900
    max_range: float = 50.0
    conv_dims: Sequence[int] = (16, 16, 32, 64, 64, 128, 128)
    conv_kernels: Sequence[int] = (5, 5, 3, 3, 3, 3, 1)
    conv_strides: Sequence[int] = (1, 2, 2, 2, 2, 2, 2)
    token_dim: int = 256
    num_heads: int = 4
    mlp_dim: int = 1024
    depth: int = 1
    vlad_input_dim: int = 1024
    num_clusters: int = 64
    output_dim: int = 256
    axis_name: str | None = None
    bn_momentum: float = 0.9  # BatchNorm running statistics, Flax convention
    init_scheme: str = "flax"  # lcpr_jax.models.init

    def range_image(self, points: jax.Array) -> jax.Array:
        """float32 `[B, N, 3]` scaled points -> `[B, height, width]` range in metres, -1 empty."""
        return project_jnp(
            points * self.point_scale,
            self.fov_up,
            self.fov_down,
            self.height,
            self.width,
            self.max_range,
        )

    # models/inputs.py: the data pipeline passes `range_images` (of the full scans) when
    # data.range_image asks; without them the model projects the given points.
    inputs = ("points", "range_images")

    def __call__(
        self, images: jax.Array, points: jax.Array, train: bool = False, range_images=None
    ) -> jax.Array:
        return self.branch_descriptors(images, points, train, range_images)["points"]

    @nn.compact
    def branch_descriptors(self, images, points, train: bool = False, range_images=None) -> dict:
        """{"points": float32 `[B, output_dim]`}, L2-normalised.

        range_images: float32 `[B, height, width]` (metres, -1 empty) of the full scans, as
        OverlapTransformer reads them; None projects the given `points` instead.
        """
        if range_images is None:
            range_images = self.range_image(points)
        elif range_images.shape[1:] != (self.height, self.width):
            raise ValueError(
                f"range images {range_images.shape[1:]}: expected ({self.height}, {self.width}) "
                "from the model's height and width"
            )
        x = range_images[..., None]  # [B, H, W, 1]
        for i, (dim, k, s) in enumerate(
            zip(self.conv_dims, self.conv_kernels, self.conv_strides, strict=True)
        ):
            # Padding in height only; kernel width 1 keeps the columns independent.
            x = nn.Conv(
                dim,
                (k, 1),
                strides=(s, 1),
                padding=((k // 2, (k - 1) // 2), (0, 0)),
                use_bias=False,
                name=f"conv{i}",
                **layer_init(self.init_scheme, k * x.shape[-1]),
            )(x)
            x = nn.BatchNorm(
                use_running_average=not train,
                momentum=self.bn_momentum,
                axis_name=self.axis_name,
                name=f"bn{i}",
            )(x)
            x = nn.relu(x)
        tokens = jnp.max(x, axis=1)  # [B, W, C]
        tokens = nn.relu(
            nn.Dense(
                self.token_dim,
                use_bias=False,
                name="proj",
                **layer_init(self.init_scheme, tokens.shape[-1]),
            )(tokens)
        )
        h = tokens
        for i in range(self.depth):
            h = EncoderLayer(self.num_heads, self.mlp_dim, self.init_scheme, name=f"encoder{i}")(h)
        init = layer_init(self.init_scheme, 2 * self.token_dim)
        feats = nn.Dense(self.vlad_input_dim, use_bias=False, name="fuse", **init)(
            jnp.concatenate([tokens, h], axis=-1)
        )
        feats = l2_normalize(nn.relu(feats))
        desc = NetVLAD(
            self.num_clusters,
            self.output_dim,
            gating=True,
            batch_norm=False,
            axis_name=self.axis_name,
            bn_momentum=self.bn_momentum,
            init_scheme=self.init_scheme,
            name="vlad",
        )(feats, train)
        return {"points": l2_normalize(desc)}
