"""Whether a model config's sizes fit the data's input sizes, checked before any data exists.

`build_model` checks what the model config says of itself (token width against heads,
NeXtVLAD groups); what it cannot see is the data: the image size the patch embedding
tiles, the number of points the sample-and-group stages draw from. A mismatch used to
surface as a ValueError traceback from inside the first forward pass, after the synthetic
world had been generated and cached. `check_inputs_fit` names the config keys instead.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from lcpr_jax.errors import ConfigError
from lcpr_jax.models.conv_patch_embed import stem_feature_map
from lcpr_jax.models.inputs import IMAGES, POINTS, inputs_read


def _check_patches(model_config, image_size) -> None:
    patch = int(model_config.patch_size)
    map_h, map_w = stem_feature_map(image_size)
    if patch < 1 or map_h < patch or map_w < patch or map_h % patch or map_w % patch:
        common = math.gcd(map_h, map_w)
        divisors = [p for p in range(1, common + 1) if common % p == 0]
        raise ConfigError(
            f"model.patch_size={patch} does not tile the {map_h}x{map_w} feature map of "
            f"data.image_size={tuple(image_size)} (the image halved by the stride-2 stem): "
            f"expected one of {divisors}"
        )


def _check_point_stages(model_config, num_points: int) -> None:
    centres = [int(c) for c in model_config.num_centres]
    k = int(model_config.num_neighbours)
    start = int(model_config.get("fps_start_index", 0))
    if not 0 <= start < num_points:
        raise ConfigError(
            f"model.fps_start_index={start}: expected an index into the data.num_points="
            f"{num_points} points"
        )
    available, source = num_points, f"data.num_points={num_points}"
    for stage, count in enumerate(centres):
        # Each stage samples its centres from the previous stage's (the first: the scan's
        # points) and groups each centre's k nearest among them.
        if not 1 <= count <= available:
            raise ConfigError(
                f"model.num_centres={tuple(centres)}: stage {stage + 1} samples {count} centres "
                f"from {available} points ({source}); expected 1 to {available}"
            )
        if not 1 <= k <= available:
            raise ConfigError(
                f"model.num_neighbours={k}: stage {stage + 1} groups neighbours among "
                f"{available} points ({source}); expected 1 to {available}"
            )
        available, source = count, f"model.num_centres[{stage}]"


def check_inputs_fit(model, model_config, data_config) -> None:
    """ConfigError naming the keys when `model` (built from `model_config`) cannot run on
    `data_config`'s images (`image_size`) and scans (`num_points`).

    The LCPR network's sizes are checked by rule; for every model a shape-only trace of
    its initialisation (`jax.eval_shape`: no compute, no compilation) then catches what
    the rules do not know, in one sentence with the sizes involved.
    """
    name = model_config.get("name", "lcpr")
    image_size = tuple(int(s) for s in data_config.image_size)
    num_points = int(data_config.num_points)
    if num_points < 1 or len(image_size) != 2 or min(image_size) < 1:
        raise ConfigError(
            f"data.num_points={num_points}, data.image_size={image_size}: expected a positive "
            "number of points and a positive (height, width)"
        )
    read = inputs_read(model)
    images_read = IMAGES in read
    if name == "lcpr":
        if images_read:
            _check_patches(model_config, image_size)
        if POINTS in read:
            _check_point_stages(model_config, num_points)
    images = jax.ShapeDtypeStruct((2, *image_size, 3), jnp.float32) if images_read else None
    points = jax.ShapeDtypeStruct((2, num_points, 3), jnp.float32)
    try:
        jax.eval_shape(
            lambda r, i, p: model.init(r, i, p, train=False), jax.random.PRNGKey(0), images, points
        )
    except (ValueError, TypeError) as err:  # a shape our rules above do not know
        raise ConfigError(
            f"model.name={name!r} cannot run on data.image_size={image_size} and "
            f"data.num_points={num_points}: {err}"
        ) from err
