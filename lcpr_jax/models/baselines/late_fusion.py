"""The `late_fusion` baseline (MinkLoc++ style): an image CNN and a point branch, each
GeM-pooled, concatenated; `branch_descriptors` lets training add a loss per branch."""

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from lcpr_jax.models.baselines.image_cnn import ImageCNN
from lcpr_jax.models.baselines.pooling import GeM, l2_normalize
from lcpr_jax.models.init import layer_init
from lcpr_jax.models.point_embed import PointEmbed
from lcpr_jax.models.turns import mean_over_turns, turned_copies


class LateFusion(nn.Module):
    """Image: ImageCNN (ResNet-18 style) -> GeM -> `image_dim`. Points: the project's
    PointEmbed (shared MLPs, two FPS + kNN grouping stages; it stands in for MinkLoc3D's
    sparse 3D convolutions, which have no JAX equivalent here) -> Dense + BN + ReLU to
    `point_dim` -> GeM. Descriptor: L2(concat(L2(image), L2(points))), `[B, image_dim +
    point_dim]` (MinkLoc++: 128 + 256).
    """

    stem_dim: int = 64
    image_stage_dims: Sequence[int] = (64, 128, 256)
    blocks_per_stage: int = 2
    image_dim: int = 128
    point_mlp_dims: Sequence[int] = (64, 64)
    num_centres: Sequence[int] = (512, 256)
    num_neighbours: int = 32
    stage_dims: Sequence[Sequence[int]] = ((128, 128), (256, 256))
    token_dim: int = 256
    fps_start_index: int = 0
    point_dim: int = 256
    point_turns: int = 1  # model.point_turns (models/turns.py)
    axis_name: str | None = None
    bn_momentum: float = 0.9  # BatchNorm running statistics, Flax convention
    init_scheme: str = "flax"  # lcpr_jax.models.init

    def setup(self):
        self.image_cnn = ImageCNN(
            self.stem_dim,
            tuple(self.image_stage_dims),
            self.blocks_per_stage,
            self.image_dim,
            self.axis_name,
            self.bn_momentum,
            self.init_scheme,
        )
        self.image_gem = GeM()
        self.point_embed = PointEmbed.from_fields(self)
        self.point_proj = nn.Dense(
            self.point_dim, use_bias=False, **layer_init(self.init_scheme, self.token_dim)
        )
        self.point_bn = nn.BatchNorm(momentum=self.bn_momentum, axis_name=self.axis_name)
        self.point_gem = GeM()

    inputs = ("images", "points")  # models/inputs.py: the arrays the forward reads

    def __call__(self, images: jax.Array, points: jax.Array, train: bool = False) -> jax.Array:
        """float32 images `[B, H, W, 3]`, points `[B, N, 3]` -> `[B, image_dim + point_dim]`."""
        return self.descriptor_and_branches(images, points, train)[0]

    def descriptor_and_branches(self, images, points, train: bool = False):
        """(fused descriptor, branch_descriptors) from one forward pass, so training can add
        MinkLoc++'s per-branch losses (`train.branch_loss_weight`) at no extra cost."""
        parts = self.branch_descriptors(images, points, train)
        fused = l2_normalize(jnp.concatenate([parts["image"], parts["points"]], axis=-1))
        return fused, parts

    def branch_descriptors(self, images, points, train: bool = False) -> dict:
        """{"image": `[B, image_dim]`, "points": `[B, point_dim]`}, each L2-normalised (points:
        the mean over point_turns turns of the cloud when that is > 1, models/turns.py)."""
        image = self.image_gem(self.image_cnn(images, train))
        tokens, _ = self.point_embed(turned_copies(points, self.point_turns), train)
        h = self.point_bn(self.point_proj(tokens), use_running_average=not train)
        pts = mean_over_turns(self.point_gem(nn.relu(h)), self.point_turns)
        return {"image": l2_normalize(image), "points": l2_normalize(pts)}
