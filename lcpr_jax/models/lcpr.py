"""LCPRNet: image, point and fusion branches, each aggregated by NeXtVLAD, concatenated."""

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from lcpr_jax.models.conv_patch_embed import ConvPatchEmbed
from lcpr_jax.models.cross_attention import SequenceInteraction
from lcpr_jax.models.fusion_stage import IRFFN
from lcpr_jax.models.netvlad import NeXtVLAD, l2_normalize
from lcpr_jax.models.point_embed import PointEmbed, azimuth_order
from lcpr_jax.models.transformer import TransformerEncoder
from lcpr_jax.models.turns import copies_over_turns, mean_over_turns, turned_copies

BRANCHES = ("image", "points", "fusion")
FUSION_STAGES = ("irffn", "concat")
# How the branches weigh in the global descriptor: "learned" (the paper's: raw descriptors
# concatenated, so each branch counts as much as its scale after NeXtVLAD's last BN and
# gating) or "equal" (each branch L2-normalised first: the global cosine similarity is the
# mean of the branches' cosine similarities).
BRANCH_WEIGHTINGS = ("learned", "equal")


def standardise_per_image(images: jax.Array, eps: float = 1e-6) -> jax.Array:
    """`[B, H, W, C]` -> each image and channel shifted to mean 0 and scaled to std 1
    (`eps` keeps a uniform frame, such as a black one, finite)."""
    mean = jnp.mean(images, axis=(1, 2), keepdims=True)
    var = jnp.var(images, axis=(1, 2), keepdims=True)
    return (images - mean) * jax.lax.rsqrt(var + eps)


class LCPRNet(nn.Module):
    """The three-branch camera-LiDAR place descriptor (paper Fig. 2, DESIGN.md section 1).

    Sizes are fields (see `lcpr_jax.models.build_model` for the config keys).
    `branches` picks which sub-descriptors make up the global descriptor; the
    fusion branch needs both encoders, which run whenever any branch needs them.
    """

    branches: Sequence[str] = BRANCHES
    conv_channels: int = 16
    patch_size: int = 8
    token_dim: int = 256
    num_heads: int = 4
    depth: int = 2
    mlp_ratio: int = 4
    dropout: float = 0.0
    point_mlp_dims: Sequence[int] = (64, 64)
    num_centres: Sequence[int] = (512, 256)
    num_neighbours: int = 32
    stage_dims: Sequence[Sequence[int]] = ((128, 128), (256, 256))
    fps_start_index: int = 0
    interaction: bool = True
    fusion_stage: str = "irffn"
    vlad_expansion: int = 2
    vlad_groups: int = 8
    vlad_clusters: int = 64
    vlad_output_dim: int = 256
    # Standardise each image per channel over its pixels before the image branch (not in the
    # paper), so a change of exposure or white balance between passes does not reach it.
    image_standardise: bool = False
    # One of BRANCH_WEIGHTINGS (not in the paper: "equal"); no parameter depends on it, so a
    # run trained with one can be evaluated with the other.
    branch_weighting: str = "learned"
    # Describe the point cloud turned by 0, 360 / point_turns, ... degrees about the sensor
    # and average the point and fusion branches' descriptors over the turns (not in the
    # paper): with 2, a revisit driven the other way (the cloud turned by 180 degrees) gets
    # the same point and fusion descriptors. The point side then runs point_turns times.
    point_turns: int = 1
    axis_name: str | None = None
    bn_momentum: float = 0.9  # every BatchNorm's running statistics, Flax convention
    init_scheme: str = "flax"  # Dense/Conv initialisers: "flax" | "torch" (models/init.py)

    # models/inputs.py: the arrays the forward reads (a subset of `branches` may ignore one).
    inputs = ("images", "points")

    @nn.nowrap
    def inputs_read(self) -> tuple[str, ...]:
        """What these branches read (models/inputs.py): points alone for ("points",)."""
        needs_images = any(b in self.branches for b in ("image", "fusion"))
        needs_points = any(b in self.branches for b in ("points", "fusion"))
        return tuple(
            name for name, needed in (("images", needs_images), ("points", needs_points)) if needed
        )

    def setup(self):
        use_image = any(b in self.branches for b in ("image", "fusion"))
        use_points = any(b in self.branches for b in ("points", "fusion"))
        encoder = lambda: TransformerEncoder(  # noqa: E731
            self.token_dim,
            self.num_heads,
            self.depth,
            self.mlp_ratio,
            self.dropout,
            init_scheme=self.init_scheme,
        )
        vlad = lambda: NeXtVLAD(  # noqa: E731
            self.vlad_expansion,
            self.vlad_groups,
            self.vlad_clusters,
            self.vlad_output_dim,
            self.axis_name,
            self.bn_momentum,
            self.init_scheme,
        )
        if use_image:
            self.image_embed = ConvPatchEmbed(
                self.conv_channels,
                self.patch_size,
                self.token_dim,
                self.axis_name,
                self.bn_momentum,
                self.init_scheme,
            )
            self.image_encoder = encoder()
        if use_points:
            self.point_embed = PointEmbed.from_fields(self)
            self.point_encoder = encoder()
        if "image" in self.branches:
            self.image_vlad = vlad()
        if "points" in self.branches:
            self.point_vlad = vlad()
        if "fusion" in self.branches:
            if self.interaction:
                self.interaction_stage = SequenceInteraction(
                    self.token_dim,
                    self.num_heads,
                    self.mlp_ratio,
                    self.dropout,
                    init_scheme=self.init_scheme,
                )
            if self.fusion_stage == "irffn":
                self.fusion = IRFFN(
                    self.token_dim,
                    self.mlp_ratio,
                    axis_name=self.axis_name,
                    bn_momentum=self.bn_momentum,
                    init_scheme=self.init_scheme,
                )
            self.fusion_vlad = vlad()

    def __call__(self, images: jax.Array, points: jax.Array, train: bool = False) -> jax.Array:
        """images `[B, H, W, 3]`, points `[B, N, 3]` -> L2-normalised `[B, D]`.

        D = len(branches) * vlad_output_dim: the concatenated branch descriptors.
        """
        return self._global(self._raw_descriptors(images, points, train))

    def branch_descriptors(
        self, images: jax.Array, points: jax.Array, train: bool = False
    ) -> dict[str, jax.Array]:
        """Same inputs -> {branch: L2-normalised `[B, vlad_output_dim]`}, enabled branches."""
        raw = self._raw_descriptors(images, points, train)
        return {name: l2_normalize(v) for name, v in raw.items()}

    def descriptor_and_branches(
        self, images: jax.Array, points: jax.Array, train: bool = False
    ) -> tuple[jax.Array, dict[str, jax.Array]]:
        """(global descriptor, branch_descriptors) from one forward pass, so training can add
        a loss on each branch (`train.branch_loss_weight`) at no extra cost."""
        raw = self._raw_descriptors(images, points, train)
        return self._global(raw), {name: l2_normalize(v) for name, v in raw.items()}

    def descriptor_of_branches(
        self, images: jax.Array, points: jax.Array, branches: Sequence[str], train: bool = False
    ) -> jax.Array:
        """The global descriptor made of `branches` alone (a subset of `self.branches`, in
        their order), so a trained network can be scored without a branch (eval.branches)
        from its own weights: the descriptor a network of those branches would give."""
        return self._global(self._raw_descriptors(images, points, train), branches)

    def _global(self, raw: dict[str, jax.Array], branches: Sequence[str] = ()) -> jax.Array:
        """The global descriptor: the raw descriptors of `branches` (default all of this
        network's; each L2-normalised first with `branch_weighting="equal"`) concatenated,
        L2-normalised."""
        parts = [raw[name] for name in (branches or self.branches)]
        if self.branch_weighting == "equal":
            parts = [l2_normalize(part) for part in parts]
        return l2_normalize(jnp.concatenate(parts, axis=-1))

    def _raw_descriptors(self, images, points, train):
        out = {}
        image_tokens = point_seq = None
        if hasattr(self, "image_embed"):
            image_tokens, raw = self.image_part(images, train)
            out.update(raw)
        turns = self.point_turns
        if hasattr(self, "point_embed"):
            turned = turned_copies(points, turns)
            point_tokens, point_seq = self.point_sequence_part(turned, train)
            raw = self.point_raw_part(point_tokens, train)
            out.update({name: mean_over_turns(v, turns) for name, v in raw.items()})
        if "fusion" in self.branches:
            image_seq = copies_over_turns(image_tokens, turns)
            out["fusion"] = mean_over_turns(self.fusion_part(image_seq, point_seq, train), turns)
        return out

    # The forward's parts, for embed.BranchParallelForward, which runs the independent ones
    # at the same time: the image part beside the point part, then the two interaction
    # blocks (and the point NeXtVLAD) beside each other, then the fusion tail.
    def image_part(self, images, train: bool = False):
        """images -> (image tokens `[B, Ti, D]`, {"image": raw descriptor} if that branch is on)."""
        if self.image_standardise:
            images = standardise_per_image(images)
        image_tokens = self.image_encoder(self.image_embed(images, train), train)
        raw = {"image": self.image_vlad(image_tokens, train)} if "image" in self.branches else {}
        return image_tokens, raw

    def point_sequence_part(self, points, train: bool = False):
        """points -> (point tokens `[B, Tp, D]` in FPS order, the same in azimuth order, or
        None without the fusion branch)."""
        point_tokens, centres = self.point_embed(points, train)
        point_tokens = self.point_encoder(point_tokens, train)
        if "fusion" not in self.branches:
            return point_tokens, None
        # Azimuth order gives the fusion stage's depthwise conv spatial neighbours;
        # every other block is permutation-equivariant, so sorting here is enough.
        order = azimuth_order(centres)
        return point_tokens, jnp.take_along_axis(point_tokens, order[..., None], axis=1)

    def point_raw_part(self, point_tokens, train: bool = False) -> dict:
        """{"points": raw descriptor} if that branch is on, else {}."""
        return {"points": self.point_vlad(point_tokens, train)} if "points" in self.branches else {}

    def interaction_part(self, tokens, other, direction: str, train: bool = False):
        """One interaction block: "image_to_points" (image tokens attend to the point
        sequence) or "points_to_image"."""
        return getattr(self.interaction_stage, direction)(tokens, other, train)

    def fusion_tail_part(self, image_seq, point_seq, train: bool = False):
        """The fusion branch's raw descriptor from the (interacted) token sequences."""
        fused = jnp.concatenate([image_seq, point_seq], axis=1)  # [B, Ti + Tp, D]
        if self.fusion_stage == "irffn":
            fused = self.fusion(fused, train)
        return self.fusion_vlad(fused, train)

    def fusion_part(self, image_tokens, point_seq, train: bool = False):
        """The fusion branch's raw descriptor `[B, vlad_output_dim]` from both parts' tokens."""
        image_seq = image_tokens
        if self.interaction:
            image_seq, point_seq = self.interaction_stage(image_seq, point_seq, train)
        return self.fusion_tail_part(image_seq, point_seq, train)

    def global_descriptor(self, raw: dict):
        """The L2-normalised global descriptor from the branches' raw descriptors."""
        return self._global(raw)
