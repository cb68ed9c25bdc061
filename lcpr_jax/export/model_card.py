"""`model.json`: what a user of the exported files needs besides the files themselves."""

from __future__ import annotations

import json
import os
from pathlib import Path

import ml_collections

from lcpr_jax.data.preprocess import IMAGE_MEAN, IMAGE_STD, RESAMPLE_SEED
from lcpr_jax.data.range_cache import range_image_params
from lcpr_jax.errors import DataError
from lcpr_jax.export.descriptor import DescriptorSpec
from lcpr_jax.models import build_model
from lcpr_jax.models.inputs import reads_images
from lcpr_jax.runs.config_store import config_fingerprint

CARD_FILE = "model.json"
FORMAT = "lcpr_jax descriptor export 1"
# The data keys the online detector reads (LoopDetector.preprocess / lidar_extras).
_DATA_KEYS = ("image_size", "num_points", "point_scale", "max_range", "ground_normalise")


def preprocessing(config) -> dict:
    """The steps from a raw frame to the inputs, in the terms of lcpr_jax.data.preprocess."""
    d = config.data
    height, width = (int(s) for s in d.image_size)
    return {
        "image": {
            "input": "uint8 RGB [h, w, 3]",
            "resize": [height, width],
            "interpolation": "cv2.resize to (W, H): INTER_AREA when h > H, else INTER_LINEAR; "
            "none when (h, w) == (H, W)",
            "scale": 1.0 / 255.0,
            "mean": [float(v) for v in IMAGE_MEAN],
            "std": [float(v) for v in IMAGE_STD],
            "formula": "(image / 255 - mean) / std, float32 [H, W, 3]",
        },
        "points": {
            "input": "float [n, >=3]: x, y, z metres in the sensor frame, then any columns",
            "keep": "rows with finite x, y, z and x*x + y*y + z*z <= max_range^2 "
            "(max_range 0: no range limit)",
            "max_range": float(d.get("max_range", 0.0)),
            "num_points": int(d.num_points),
            "resampling": "idx = numpy.random.default_rng(seed).choice(n_kept, num_points, "
            "replace=n_kept < num_points); idx sorted when replace is False",
            "seed": RESAMPLE_SEED,
            "ground_normalise": bool(d.get("ground_normalise", False)),
            "ground": "when ground_normalise: z -= numpy.percentile(z, 5) of the resampled points",
            "point_scale": float(d.point_scale),
            "formula": "resampled x, y, z / point_scale, float32 [num_points, 3]",
        },
        "range_image": range_image_params(d),
    }


# The "evaluation" section of an export whose checkpoint evaluate.py never scored.
NOT_EVALUATED = {"point_draws": 1, "threshold": None, "whitening": None, "results": None}


def build_card(
    config, spec: DescriptorSpec, checkpoint: dict, files: dict, evaluation: dict | None = None
) -> dict:
    """The model.json contents for an export of `config` (checkpoint: step and source;
    evaluation: what evaluate.py found for it, as NOT_EVALUATED's keys)."""
    inputs = [{"name": s.name, "shape": ["b", *s.shape], "dtype": s.dtype} for s in spec.inputs]
    return {
        "format": FORMAT,
        "model": str(config.model.get("name", "lcpr")),
        "variant": str(config.get("variant", "")),
        # The branches whose descriptors make up the exported one: model.branches, or
        # the fewer that evaluate.py scored the checkpoint with (eval.branches).
        "branches": [str(b) for b in config.model.get("branches", ()) or ()],
        "inputs": inputs,
        # False (LCPR's lidar_only, pointnetvlad, ...): the images input is there, unread;
        # feed zeros (LoopDetector.from_export does).
        "reads_images": reads_images(build_model(config.model)),
        "output": {
            "name": "descriptor",
            "shape": ["b", spec.descriptor_dim],
            "l2_normalised": True,
        },
        "descriptor_dim": spec.descriptor_dim,
        "point_scale": float(config.data.point_scale),
        "preprocessing": preprocessing(config),
        "data": {k: config.data.get(k) for k in _DATA_KEYS}
        | {"range_image": config.data.get("range_image", ml_collections.ConfigDict()).to_dict()},
        "config_fingerprint": config_fingerprint(config),
        "checkpoint": checkpoint,
        # The detector's defaults (LoopDetector.from_export): the evaluated threshold is only
        # right for the descriptor it was found with, K draws of the points averaged (draw k
        # resampled with seed [seed, k] for k >= 1) and, for the whitened one, the whitening.
        "evaluation": NOT_EVALUATED if evaluation is None else evaluation,
        "files": files,
    }


def write_card(card: dict, out: str | os.PathLike) -> Path:
    path = Path(out) / CARD_FILE
    path.write_text(json.dumps(card, indent=2, sort_keys=False, default=list) + "\n")
    return path


def export_folder(path: str | os.PathLike) -> Path:
    """The export folder `path` names: itself, or the folder of an exported file."""
    path = Path(path)
    return path if path.is_dir() else path.parent


def read_card(path: str | os.PathLike) -> dict:
    """The model.json of an export folder (or beside an exported file)."""
    path = Path(path)
    if not path.exists():
        raise DataError(
            f"{path}: no such export folder or file (python -m lcpr_jax.export writes one)"
        )
    file = export_folder(path) / CARD_FILE
    try:
        card = json.loads(file.read_text())
    except FileNotFoundError as err:
        raise DataError(
            f"{file}: missing; is {path} an export written by lcpr_jax.export?"
        ) from err
    except (OSError, json.JSONDecodeError) as err:
        raise DataError(f"{file}: unreadable ({err})") from err
    if card.get("format") != FORMAT:
        raise DataError(f"{file}: format {card.get('format')!r}, expected {FORMAT!r}")
    return card


def data_config(card: dict) -> ml_collections.ConfigDict:
    """The data section the online detector needs, rebuilt from a model.json."""
    d = dict(card["data"])
    d["image_size"] = tuple(d["image_size"])
    return ml_collections.ConfigDict(d)


def evaluated(card: dict) -> dict:
    """The card's "evaluation" section (NOT_EVALUATED for an export older than it)."""
    return {**NOT_EVALUATED, **card.get("evaluation", {})}
