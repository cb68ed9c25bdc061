"""A run's config in its workdir: `config.json` written at the start and read back for
inference and resuming, and the fingerprint of the values a resumed run must share."""

from __future__ import annotations

import difflib
import json
import os
from pathlib import Path

import ml_collections

from lcpr_jax.errors import CheckpointError

CONFIG_FILE = "config.json"
# The recipes of a source checkout (pip install -e), beside the package: what a saved
# config's keys are compared with. Absent (an installed wheel), the comparison is skipped.
_DEFAULT_RECIPE = Path(__file__).resolve().parents[2] / "configs" / "default.py"

# Config values a checkpoint cannot survive a change of: they fix the shapes of the
# parameters and optimiser state, or what the saved data iterator position means.
_COMPAT_TRAIN_KEYS = (
    "optimizer",
    "batch_size",
    "momentum",
    "weight_decay",
    "schedule",
    "lr_scales",
)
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
    # A key the config lacks (saved by an earlier release) is left out, so the defaults of
    # runs/checkpoints.py stand for it on both sides of the comparison.
    flat.update({f"train.{k}": d["train"][k] for k in _COMPAT_TRAIN_KEYS if k in d["train"]})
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

    if isinstance(raw, dict):
        _check_key_names(raw, path)
    return ml_collections.ConfigDict(tuples(raw))


def _misspelt_keys(saved: dict, reference: dict, prefix: str = "") -> list[tuple[str, str]]:
    """(saved key, reference key) pairs where `saved` has a key the reference lacks and lacks
    a close spelling of it that the reference has: a renamed key, not one of an older or
    newer release (those are only added or only dropped)."""
    pairs = []
    unknown = [k for k in saved if k not in reference]
    lacking = [k for k in reference if k not in saved]
    for key in unknown:
        close = difflib.get_close_matches(key, lacking, n=1, cutoff=0.75)
        if close:
            pairs.append((prefix + key, prefix + close[0]))
    for key, value in saved.items():
        if isinstance(value, dict) and isinstance(reference.get(key), dict):
            pairs += _misspelt_keys(value, reference[key], f"{prefix}{key}.")
    return pairs


def _check_key_names(saved: dict, path: Path) -> None:
    """CheckpointError naming a key of a hand-edited `path` that the code would not find
    (it would stop later with a traceback where the setting is read)."""
    if not _DEFAULT_RECIPE.is_file():
        return
    from lcpr_jax.config_file import load_config

    pairs = _misspelt_keys(saved, load_config(str(_DEFAULT_RECIPE), "").to_dict())
    if pairs:
        found, meant = pairs[0]
        raise CheckpointError(
            f"{path}: has {found} where the code reads {meant}, which it lacks (edited by "
            f"hand?); rename it back"
        )
