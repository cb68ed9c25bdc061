"""NetVLAD aggregation (Arandjelovic et al. 2016) and the `netvlad` image baseline."""

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from lcpr_jax.models.baselines.pooling import ContextGating, l2_normalize
from lcpr_jax.models.init import layer_init

# VGG-16 conv1-conv5: convolution widths per block; max pooling after blocks 1-4.
VGG16_WIDTHS = ((64, 64), (128, 128), (256, 256, 256), (512, 512, 512), (512, 512, 512))


class NetVLAD(nn.Module):
    """Soft-assignment VLAD over a set of local descriptors (PointNetVLAD's NetVLADLoupe).

    `[B, N, D]` -> `[B, output_dim]` (not normalised; callers L2-normalise), or the
    L2-normalised `[B, num_clusters * D]` VLAD vector when `output_dim` is 0.
    The result does not depend on the order of the N descriptors.

    Attributes:
      num_clusters: K.
      output_dim: width of the Dense reduction after the VLAD vector; 0 keeps K*D.
      gating: context gating after the reduction (PointNetVLAD, OverlapTransformer).
      batch_norm: BatchNorm on the assignment logits and in the gating (NetVLADLoupe's
        add_batch_norm); without it both have a bias instead. The reduction is always
        Dense (no bias) + BatchNorm, as in NetVLADLoupe.
    """

    num_clusters: int = 64
    output_dim: int = 256
    gating: bool = True
    batch_norm: bool = True
    axis_name: str | None = None
    bn_momentum: float = 0.9  # BatchNorm running statistics, Flax convention
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        dim = x.shape[-1]
        logits = nn.Dense(
            self.num_clusters,
            use_bias=not self.batch_norm,
            name="assign",
            **layer_init(self.init_scheme, dim),
        )(x)
        if self.batch_norm:
            logits = nn.BatchNorm(
                use_running_average=not train,
                momentum=self.bn_momentum,
                axis_name=self.axis_name,
                name="assign_bn",
            )(logits)
        assign = nn.softmax(logits, axis=-1)  # [B, N, K]
        centres = self.param(
            "centres", nn.initializers.normal(dim**-0.5), (self.num_clusters, dim), jnp.float32
        )
        # sum_n a_nk (x_n - c_k) without materialising [B, N, K, D].
        vlad = jnp.einsum("bnk,bnd->bkd", assign, x) - assign.sum(axis=1)[..., None] * centres
        vlad = l2_normalize(vlad, axis=-1)  # intra-normalisation
        vlad = l2_normalize(vlad.reshape(vlad.shape[0], -1))
        if not self.output_dim:
            return vlad
        # NetVLADLoupe normalises the reduction with BatchNorm whatever add_batch_norm says.
        init = layer_init(self.init_scheme, vlad.shape[-1])
        out = nn.Dense(self.output_dim, use_bias=False, name="reduce", **init)(vlad)
        out = nn.BatchNorm(
            use_running_average=not train,
            momentum=self.bn_momentum,
            axis_name=self.axis_name,
            name="bn",
        )(out)
        if self.gating:
            out = ContextGating(
                self.batch_norm, self.axis_name, self.bn_momentum, self.init_scheme, name="gating"
            )(out, train)
        return out


class VGGBackbone(nn.Module):
    """VGG-16 conv1-conv5 layout (3x3 convolutions, 2x2 max pooling after blocks 1-4).

    `[B, H, W, 3]` -> `[B, H/16, W/16, widths[-1][-1]]`, conv5_3 before its ReLU as
    NetVLAD crops it. BatchNorm after each convolution (vgg16_bn) because there are no
    ImageNet weights to start from here.
    """

    widths: Sequence[Sequence[int]] = VGG16_WIDTHS
    batch_norm: bool = True
    axis_name: str | None = None
    bn_momentum: float = 0.9  # BatchNorm running statistics, Flax convention
    init_scheme: str = "flax"  # lcpr_jax.models.init

    @nn.compact
    def __call__(self, images: jax.Array, train: bool = False) -> jax.Array:
        x = images
        for b, block in enumerate(self.widths):
            if b > 0:
                x = nn.max_pool(x, (2, 2), strides=(2, 2))
            for c, width in enumerate(block):
                x = nn.Conv(
                    width,
                    (3, 3),
                    use_bias=not self.batch_norm,
                    name=f"conv{b + 1}_{c + 1}",
                    **layer_init(self.init_scheme, 9 * x.shape[-1]),
                )(x)
                if self.batch_norm:
                    x = nn.BatchNorm(
                        use_running_average=not train,
                        momentum=self.bn_momentum,
                        axis_name=self.axis_name,
                        name=f"bn{b + 1}_{c + 1}",
                    )(x)
                last = b == len(self.widths) - 1 and c == len(block) - 1
                if not last:
                    x = nn.relu(x)
        return x


class NetVLADImage(nn.Module):
    """The `netvlad` baseline: VGG-16 conv5 features, NetVLAD, Dense to `output_dim`.

    Same call as LCPR: `(images [B, H, W, 3], points [B, N, 3], train)` -> float32
    `[B, output_dim]`, L2-normalised; the points are ignored.
    """

    widths: Sequence[Sequence[int]] = VGG16_WIDTHS
    batch_norm: bool = True
    num_clusters: int = 64
    output_dim: int = 256
    axis_name: str | None = None
    bn_momentum: float = 0.9  # BatchNorm running statistics, Flax convention
    init_scheme: str = "flax"  # lcpr_jax.models.init

    def setup(self):
        self.backbone = VGGBackbone(
            self.widths, self.batch_norm, self.axis_name, self.bn_momentum, self.init_scheme
        )
        self.vlad = NetVLAD(
            self.num_clusters,
            self.output_dim,
            gating=False,
            batch_norm=False,
            axis_name=self.axis_name,
            bn_momentum=self.bn_momentum,
            init_scheme=self.init_scheme,
        )

    inputs = ("images",)  # models/inputs.py: the arrays the forward reads

    def __call__(self, images: jax.Array, points: jax.Array, train: bool = False) -> jax.Array:
        return self.branch_descriptors(images, points, train)["image"]

    def branch_descriptors(self, images, points, train: bool = False) -> dict:
        """{"image": float32 `[B, output_dim]`}, L2-normalised."""
        feats = self.backbone(images, train)
        feats = feats.reshape(feats.shape[0], -1, feats.shape[-1])
        # NetVLAD L2-normalises each local descriptor before the soft assignment.
        desc = self.vlad(l2_normalize(feats), train)
        return {"image": l2_normalize(desc)}
