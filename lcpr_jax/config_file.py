"""Loading a config file named on a command line: `configs/default.py:tiny` style specs.

The recipes are plain Python files with `get_config(variant)`, as ml_collections'
config_flags reads them; scripts and tests that take such a spec use these functions
rather than importing the file by hand.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
from types import ModuleType

from lcpr_jax.errors import ConfigError


def split_spec(spec: str, root: str | os.PathLike = ".") -> tuple[Path, str]:
    """`"configs/default.py:tiny"` -> (root / "configs/default.py", "tiny"); a spec that
    names an existing file as it is (or has no ':') has the variant ""."""
    whole = Path(root) / spec
    if whole.is_file() or ":" not in spec:
        return whole, ""
    path, _, variant = spec.rpartition(":")
    return Path(root) / path, variant


def load_module(path: str | os.PathLike) -> ModuleType:
    """The config file at `path` as a module (for its tables, e.g. `BASELINES`)."""
    path = Path(path)
    spec = importlib.util.spec_from_file_location(f"lcpr_config_{path.stem}", path)
    if spec is None or not path.is_file():
        raise ConfigError(f"config file {path}: not found, expected e.g. configs/default.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def load_config(spec: str, variant: str | None = None, root: str | os.PathLike = "."):
    """`get_config(variant)` of the file `spec` names, relative to `root`; `variant` None
    takes the one after the spec's ':' (config_flags' spelling)."""
    path, spec_variant = split_spec(spec, root)
    return load_module(path).get_config(spec_variant if variant is None else variant)


def override_key(arg: str) -> str:
    """ "train.max_steps" of a `--config.train.max_steps=3` argument (or of the flag alone,
    its value the next argument)."""
    return arg.removeprefix("--config.").split("=", 1)[0]


def dotted_value(config, dotted: str):
    """config["a"]["b"] for "a.b" (KeyError or AttributeError where a key is not there)."""
    for key in dotted.split("."):
        config = config[key]
    return config
