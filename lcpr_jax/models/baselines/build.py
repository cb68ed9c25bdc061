"""config.model -> a baseline module: `model.name` picks the class, `model.baseline` holds
its constructor fields (configs/default.py BASELINES)."""

import dataclasses

import flax.linen as nn

from lcpr_jax.errors import ConfigError
from lcpr_jax.models.baselines.late_fusion import LateFusion
from lcpr_jax.models.baselines.netvlad import NetVLADImage
from lcpr_jax.models.baselines.overlap_transformer import OverlapTransformer
from lcpr_jax.models.baselines.pointnetvlad import PointNetVLAD
from lcpr_jax.models.baselines.projection_fusion import ProjectionFusion
from lcpr_jax.models.init import training_fields
from lcpr_jax.models.turns import checked_point_turns

BASELINE_CLASSES: dict[str, type[nn.Module]] = {
    "netvlad": NetVLADImage,
    "pointnetvlad": PointNetVLAD,
    "overlap_transformer": OverlapTransformer,
    "late_fusion": LateFusion,
    "projection_fusion": ProjectionFusion,
}


def _turns(cls) -> bool:
    """Whether the baseline class takes model.point_turns (models/turns.py)."""
    return "point_turns" in {f.name for f in dataclasses.fields(cls)}


def _frozen(value):
    # JSON round trips (workdir/config.json) turn tuples into lists; module fields want tuples.
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    return value


# Physical quantities (metres, degrees, a camera's matrices), not sizes; a whole number
# there may well be 0 or negative.
_NOT_SIZES = {"point_scale", "fov_up", "fov_down", "max_range", "projection", "lidar_to_camera"}
# Counts and indices that may be 0 (an ablation without those blocks, the first point);
# every other whole number of model.baseline is a width, a count or a size, at least 1.
_MAY_BE_ZERO = {"blocks_per_stage", "depth", "fps_start_index"}
# Fields that describe one layer each, so must be as long as each other.
_PARALLEL = ("conv_dims", "conv_kernels", "conv_strides")


def _check_fields(name: str, given: dict) -> None:
    """ConfigError naming the key for a size a baseline cannot be built with; without it a
    zero width fails deep inside the first forward pass (a division by zero in an
    initialiser's fan, or an assertion in attention)."""

    def whole_numbers(value):
        if isinstance(value, (list, tuple)):
            return [n for v in value for n in whole_numbers(v)]
        return [value] if isinstance(value, int) and not isinstance(value, bool) else []

    for key, value in sorted(given.items()):
        low = 0 if key in _MAY_BE_ZERO else 1
        if isinstance(value, (list, tuple)) and not value:
            raise ConfigError(f"model.baseline.{key}=(): {name} expects at least one entry")
        if key not in _NOT_SIZES and min(whole_numbers(value), default=low) < low:
            raise ConfigError(
                f"model.baseline.{key}={_frozen(value)}: {name} expects values of {low} or more"
            )
        if key == "max_range" and not float(value) > 0:
            raise ConfigError(f"model.baseline.max_range={value}: {name} expects a range above 0")
    if "num_heads" in given and "token_dim" in given and given["token_dim"] % given["num_heads"]:
        raise ConfigError(
            f"model.baseline.token_dim={given['token_dim']} is not divisible by "
            f"model.baseline.num_heads={given['num_heads']} ({name})"
        )
    lengths = {key: len(given[key]) for key in _PARALLEL if key in given}
    if len(set(lengths.values())) > 1:
        listed = ", ".join(f"model.baseline.{k} {n}" for k, n in lengths.items())
        raise ConfigError(f"{name} takes one entry a convolution in each of: {listed}")


def build_baseline(model_config, axis_name: str | None = None) -> nn.Module:
    """The baseline `model_config.name` names, built from `model_config.baseline`.

    Raises ConfigError for an unknown name, a field the class does not have or a size it
    cannot be built with.
    """
    name = model_config.get("name")
    if name not in BASELINE_CLASSES:
        raise ConfigError(f"model.name={name!r}: expected one of {sorted(BASELINE_CLASSES)}")
    cls = BASELINE_CLASSES[name]
    # axis_name, the training fields and point_turns (LCPR's key too) come from
    # config.model, not model.baseline.
    shared = {"parent", "name", "axis_name", "bn_momentum", "init_scheme", "point_turns"}
    fields = {f.name for f in dataclasses.fields(cls)} - shared
    given = dict(model_config.get("baseline", None) or {})
    unknown = sorted(set(given) - fields)
    if unknown:
        raise ConfigError(
            f"model.baseline has {unknown} which {cls.__name__} ({name}) does not take: "
            f"expected keys among {sorted(fields)}"
        )
    _check_fields(name, given)
    turns = checked_point_turns(model_config)
    if _turns(cls):
        given["point_turns"] = turns
    elif turns != 1:
        takers = ", ".join(["lcpr"] + [n for n, c in BASELINE_CLASSES.items() if _turns(c)])
        raise ConfigError(
            f"model.point_turns={turns}: {name} does not average over turns of the cloud "
            f"(only {takers} do); set it to 1"
        )
    return cls(
        **{k: _frozen(v) for k, v in given.items()},
        axis_name=axis_name,
        **training_fields(model_config),
    )


def baseline_descriptor_dim(model_config) -> int:
    """Width D of the descriptor `build_baseline(model_config)` returns."""
    module = build_baseline(model_config)
    if isinstance(module, LateFusion):
        return int(module.image_dim + module.point_dim)
    return int(module.output_dim)
