"""A run's config in its workdir: `config.json` written at the start and read back for
inference and resuming, and the fingerprint of the values a resumed run must share."""

from __future__ import annotations

import json
import os
from pathlib import Path

import ml_collections

from lcpr_jax.errors import CheckpointError

CONFIG_FILE = "config.json"

# Config values a checkpoint cannot survive a change of: they fix the shapes of the
# parameters and optimiser state, or what the saved data iterator position means.
_COMPAT_TRAIN_KEYS = ("optimizer", "batch_size", "momentum", "weight_decay", "schedule")
_COMPAT_DATA_KEYS = ("image_size", "num_points", "num_negatives", "train_sequences")


def _flatten(tree, prefix: str = "") -> dict:
    out = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + "."))
        else:
            out[name] = value
    return out


def jsonable(value):
    """`value` as JSON gives it back (tuples become lists, keys strings)."""
    return json.loads(json.dumps(value))


def config_fingerprint(config) -> dict:
    """Flat {"model.token_dim": 64, ...} of the values a resumed run must share."""
    d = config.to_dict()
    flat = {f"model.{k}": v for k, v in _flatten(d["model"]).items()}
    flat.update({f"train.{k}": d["train"].get(k) for k in _COMPAT_TRAIN_KEYS})
    flat.update({f"data.{k}": d["data"].get(k) for k in _COMPAT_DATA_KEYS})
    flat["seed"] = d.get("seed")
    return jsonable(flat)


def write_config(workdir: str | os.PathLike, config) -> Path:
    """Writes the resolved config to `workdir/config.json` (atomically)."""
    path = Path(workdir) / CONFIG_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(config.to_dict(), indent=2, sort_keys=True))
    tmp.replace(path)
    return path


def read_config(workdir: str | os.PathLike) -> ml_collections.ConfigDict:
    """The config a run saved in `workdir/config.json` (tuples come back as tuples)."""
    path = Path(workdir) / CONFIG_FILE
    try:
        raw = json.loads(path.read_text())
    except FileNotFoundError as err:
        raise CheckpointError(f"{path}: missing; is {workdir} a training workdir?") from err
    except (OSError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{path}: unreadable ({err})") from err

    def tuples(value):
        if isinstance(value, dict):
            return {k: tuples(v) for k, v in value.items()}
        if isinstance(value, list):
            return tuple(tuples(v) for v in value)
        return value

    return ml_collections.ConfigDict(tuples(raw))
