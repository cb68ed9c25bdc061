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


def build_baseline(model_config, axis_name: str | None = None) -> nn.Module:
    """The baseline `model_config.name` names, built from `model_config.baseline`.

    Raises ConfigError for an unknown name or a field the class does not have.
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
