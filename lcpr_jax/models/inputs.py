"""What each network takes: every model class declares `inputs`, the arrays its forward reads.

Every model is called as `apply(variables, images, points, train=..., **extra)`; `extra`
holds what the data supplies beyond images and points (`RANGE_IMAGES`), and a model
accepts it only when it declares it. Training, embedding and the loop detector ask here
what a model takes; the data modules say only what they supply.
"""

from __future__ import annotations

from collections.abc import Mapping

from lcpr_jax.errors import ConfigError

IMAGES = "images"  # float32 [B, H, W, 3] standardised
POINTS = "points"  # float32 [B, N, 3] / data.point_scale
RANGE_IMAGES = "range_images"  # float32 [B, H', W'] metres of the full scans, -1 empty
POSITIONAL = (IMAGES, POINTS)  # always passed, even to a model that ignores one


def model_inputs(model) -> tuple[str, ...]:
    """The inputs `model` (a Linen module or its class) declares in its `inputs`."""
    declared = getattr(model, "inputs", None)
    if declared is None:
        raise TypeError(f"{type(model).__name__}: a model must declare the `inputs` it takes")
    return tuple(declared)


def inputs_read(model) -> tuple[str, ...]:
    """The inputs this configured `model` instance reads: its declared `inputs`, narrowed by
    its `inputs_read()` where its settings leave one unread (LCPR's `lidar_only` variant,
    branches ("points",), reads no images)."""
    narrow = getattr(model, "inputs_read", None)
    if callable(narrow):
        return tuple(narrow())
    # A module that declares nothing (a test's toy network) is passed both, as always.
    return model_inputs(model) if getattr(model, "inputs", None) is not None else POSITIONAL


def reads_images(model) -> bool:
    """Whether the configured `model` needs camera images (else it runs LiDAR-only)."""
    return IMAGES in inputs_read(model)


def lidar_only_models() -> list[str]:
    """The config variants that read no images: LCPR's `lidar_only` and every baseline
    that declares no `images` input."""
    from lcpr_jax.models.baselines.build import BASELINE_CLASSES

    return ["lidar_only"] + [n for n, cls in BASELINE_CLASSES.items() if IMAGES not in cls.inputs]


def check_lidar_only(model, sequence: str, model_name: str | None = None) -> None:
    """ConfigError when `model` needs images and `sequence` is LiDAR-only (has none)."""
    if not reads_images(model):
        return
    who = f"model.name={model_name!r}" if model_name else f"model {type(model).__name__}"
    branches = getattr(model, "branches", None)
    if branches is not None:
        who += f" with branches {tuple(branches)}"
    raise ConfigError(
        f"sequence {sequence!r} is LiDAR-only (no images) but {who} needs images; the "
        f"variants that would run on it: {', '.join(lidar_only_models())} (e.g. "
        "configs/default.py:lidar_only), or Scan Context"
    )


def takes(model, name: str) -> bool:
    """Whether `model` reads the input `name` (e.g. `RANGE_IMAGES`)."""
    return name in model_inputs(model)


def models_taking(name: str) -> list[str]:
    """The `model.name`s whose networks read the input `name`."""
    from lcpr_jax.models.baselines.build import BASELINE_CLASSES
    from lcpr_jax.models.lcpr import LCPRNet

    classes = {"lcpr": LCPRNet, **BASELINE_CLASSES}
    return [n for n, cls in classes.items() if takes(cls, name)]


def check_inputs(model, supplied: Mapping[str, str], model_name: str | None = None) -> None:
    """ConfigError when the data supplies an input beyond images and points that `model`
    does not read.

    Args:
      supplied: {input name: the setting that asks for it}, e.g. {"range_images":
        "data.range_image.height=64"} (`lcpr_jax.data.range_cache.supplied_extras`).
      model_name: the config's `model.name`, for the message (default: the class name).
    """
    who = f"model.name={model_name!r}" if model_name else f"model {type(model).__name__}"
    for name, asked_by in supplied.items():
        if name in POSITIONAL or takes(model, name):
            continue
        takers = " and ".join(models_taking(name)) or "no model"
        raise ConfigError(
            f"{asked_by}: {who} takes no {name.replace('_', ' ')} (only {takers} does); set it to 0"
        )
