"""build_model: config.model -> a Linen module, through an explicit name -> builder table."""

from collections.abc import Callable

import flax.linen as nn
import ml_collections

from lcpr_jax.errors import ConfigError
from lcpr_jax.models.added_keys import model_value
from lcpr_jax.models.baselines.build import (
    BASELINE_CLASSES,
    baseline_descriptor_dim,
    build_baseline,
)
from lcpr_jax.models.init import training_fields
from lcpr_jax.models.lcpr import BRANCH_WEIGHTINGS, BRANCHES, FUSION_STAGES, LCPRNet
from lcpr_jax.models.turns import checked_point_turns


def _branches(model_config) -> tuple[str, ...]:
    branches = tuple(model_config.branches)
    bad = [b for b in branches if b not in BRANCHES]
    if not branches or bad or len(set(branches)) != len(branches):
        raise ConfigError(
            f"model.branches={branches!r}: expected a non-empty subset of {list(BRANCHES)} "
            "without repeats"
        )
    return branches


# LCPR's width and count fields: at least 1 (a zero width fails deep inside the first
# forward pass, in an initialiser's fan computation); depth 0 is the no-transformer ablation.
_POSITIVE_FIELDS = (
    "conv_channels",
    "patch_size",
    "token_dim",
    "num_heads",
    "mlp_ratio",
    "vlad_expansion",
    "vlad_groups",
    "vlad_clusters",
    "vlad_output_dim",
)


def _check_sizes(m) -> None:
    for key in _POSITIVE_FIELDS:
        if int(m[key]) < 1:
            raise ConfigError(f"model.{key}={m[key]}: expected 1 or more")
    if int(m.depth) < 0:
        raise ConfigError(f"model.depth={m.depth}: expected 0 (no transformer layers) or more")
    widths = [int(d) for d in m.point_mlp_dims] + [int(d) for s in m.stage_dims for d in s]
    if min(widths, default=1) < 1:
        raise ConfigError(
            f"model.point_mlp_dims={tuple(m.point_mlp_dims)}, model.stage_dims="
            f"{tuple(tuple(s) for s in m.stage_dims)}: expected widths of 1 or more"
        )
    if not 0.0 <= float(m.dropout) < 1.0:
        raise ConfigError(f"model.dropout={m.dropout}: expected a rate in [0, 1)")


def _build_lcpr(model_config, axis_name: str | None) -> LCPRNet:
    m = model_config
    _check_sizes(m)
    if m.fusion_stage not in FUSION_STAGES:
        raise ConfigError(
            f"model.fusion_stage={m.fusion_stage!r}: expected one of {list(FUSION_STAGES)}"
        )
    stage_dims = tuple(tuple(int(d) for d in dims) for dims in m.stage_dims)
    if len(stage_dims) != len(m.num_centres):
        raise ConfigError(
            f"model.stage_dims has {len(stage_dims)} stages but model.num_centres has "
            f"{len(m.num_centres)}: expected one MLP per sample-and-group stage"
        )
    if stage_dims[-1][-1] != m.token_dim:
        raise ConfigError(
            f"model.stage_dims ends with width {stage_dims[-1][-1]}: expected model.token_dim="
            f"{m.token_dim}, the width of the point tokens"
        )
    if m.token_dim % m.num_heads:
        raise ConfigError(
            f"model.token_dim={m.token_dim} is not divisible by model.num_heads={m.num_heads}"
        )
    if (m.vlad_expansion * m.token_dim) % m.vlad_groups:
        raise ConfigError(
            f"model.vlad_groups={m.vlad_groups} does not divide vlad_expansion * token_dim = "
            f"{m.vlad_expansion * m.token_dim}"
        )
    branch_weighting = str(model_value(m, "branch_weighting"))
    if branch_weighting not in BRANCH_WEIGHTINGS:
        raise ConfigError(
            f"model.branch_weighting={branch_weighting!r}: expected one of "
            f"{list(BRANCH_WEIGHTINGS)}"
        )
    point_turns = checked_point_turns(m)
    return LCPRNet(
        branches=_branches(m),
        conv_channels=int(m.conv_channels),
        patch_size=int(m.patch_size),
        token_dim=int(m.token_dim),
        num_heads=int(m.num_heads),
        depth=int(m.depth),
        mlp_ratio=int(m.mlp_ratio),
        dropout=float(m.dropout),
        point_mlp_dims=tuple(int(d) for d in m.point_mlp_dims),
        num_centres=tuple(int(s) for s in m.num_centres),
        num_neighbours=int(m.num_neighbours),
        stage_dims=stage_dims,
        fps_start_index=int(m.fps_start_index),
        interaction=bool(m.interaction),
        fusion_stage=str(m.fusion_stage),
        vlad_expansion=int(m.vlad_expansion),
        vlad_groups=int(m.vlad_groups),
        vlad_clusters=int(m.vlad_clusters),
        vlad_output_dim=int(m.vlad_output_dim),
        image_standardise=bool(model_value(m, "image_standardise")),
        branch_weighting=branch_weighting,
        point_turns=point_turns,
        axis_name=axis_name,
        **training_fields(m),
    )


# Explicit table so "go to definition" works; baselines add their builders here.
MODEL_BUILDERS: dict[str, Callable[[ml_collections.ConfigDict, str | None], nn.Module]] = {
    "lcpr": _build_lcpr,
    # Baselines (lcpr_jax/models/baselines): fields from model.baseline.
    "netvlad": build_baseline,
    "pointnetvlad": build_baseline,
    "overlap_transformer": build_baseline,
    "late_fusion": build_baseline,
    "projection_fusion": build_baseline,
}


def build_model(model_config: ml_collections.ConfigDict, axis_name: str | None = None) -> nn.Module:
    """The network `config.model` describes.

    `module.init(rng, images, points, train=False)`;
    `module.apply(variables, images, points, train=False)` -> float32 `[B, D]`
    L2-normalised, images `[B, H, W, 3]` standardised, points `[B, N, 3]` scaled;
    `method="branch_descriptors"` -> {"image" | "points" | "fusion": `[B, d]`}.
    `axis_name` goes to every BatchNorm (cross-replica statistics under pmap/shard_map).
    Raises ConfigError for an unknown `model.name` or inconsistent sizes.
    """
    name = model_config.get("name", "lcpr")
    if name not in MODEL_BUILDERS:
        raise ConfigError(f"model.name={name!r}: expected one of {sorted(MODEL_BUILDERS)}")
    return MODEL_BUILDERS[name](model_config, axis_name)


def descriptor_dim(model_config: ml_collections.ConfigDict) -> int:
    """Width D of the global descriptor `build_model(model_config)` returns."""
    name = model_config.get("name", "lcpr")
    if name not in MODEL_BUILDERS:
        raise ConfigError(f"model.name={name!r}: expected one of {sorted(MODEL_BUILDERS)}")
    if name in BASELINE_CLASSES:
        return baseline_descriptor_dim(model_config)
    return len(_branches(model_config)) * int(model_config.vlad_output_dim)
