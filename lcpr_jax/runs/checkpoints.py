"""Orbax checkpoints of a run: the last N train states, the best by validation max F1,
and `load_variables` for inference.

Layout of a workdir:
  config.json               the resolved config of the run
  checkpoints/<step>/       variables (params, batch_stats), train (step, opt_state),
                            meta (data iterator position, RNG key, best max F1, config
                            fingerprint); the last `train.keep_checkpoints` steps
  best/<step>/              variables and meta of the step with the best validation max F1
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp

from lcpr_jax.errors import CheckpointError, ConfigError
from lcpr_jax.lr_scales_spec import canonical_lr_scales
from lcpr_jax.models.added_keys import KEYS_ADDED_LATER
from lcpr_jax.runs.config_store import config_fingerprint, jsonable, read_config

LATEST_DIR = "checkpoints"
BEST_DIR = "best"
# A fingerprint without one of these keys means the value runs saved before it trained.
_FINGERPRINT_DEFAULTS = {
    **{f"model.{key}": value for key, value in KEYS_ADDED_LATER.items()},
    "train.lr_scales": "",
}
_TMP_MARK = ".orbax-checkpoint-tmp"


def _manager(directory: Path, keep: int) -> ocp.CheckpointManager:
    # Synchronous saves: a step directory appears (atomic rename) only once complete,
    # so a process killed at any moment leaves the previous checkpoints intact.
    options = ocp.CheckpointManagerOptions(
        max_to_keep=keep, create=True, enable_async_checkpointing=False
    )
    return ocp.CheckpointManager(directory.absolute(), options=options)


def _check_entries(directory: Path) -> None:
    """A checkpoint folder may hold step folders and Orbax's unfinished tmp folders only."""
    if not directory.is_dir():
        return
    odd = sorted(
        e.name for e in directory.iterdir() if not e.name.isdigit() and _TMP_MARK not in e.name
    )
    if odd:
        raise CheckpointError(
            f"checkpoint folder {directory} holds {odd[:3]}, which are not Orbax step folders; "
            "it is corrupt or not a checkpoint folder (use another --workdir)"
        )


def _comparable(fingerprint: dict) -> dict:
    """`fingerprint` with the defaults of keys added later and its scales spelled one way
    (a fingerprint keeps `train.lr_scales` as typed), so the saved and the resuming one
    compare by value."""
    out = {**_FINGERPRINT_DEFAULTS, **fingerprint}
    out["train.lr_scales"] = canonical_lr_scales(out["train.lr_scales"])
    return out


class Checkpoints:
    """The checkpoint managers of one workdir (see module docstring)."""

    def __init__(self, workdir: str | os.PathLike, config):
        self.workdir = Path(workdir).absolute()
        self.fingerprint = config_fingerprint(config)
        for sub in (LATEST_DIR, BEST_DIR):
            _check_entries(self.workdir / sub)
        self.latest = _manager(self.workdir / LATEST_DIR, int(config.train.keep_checkpoints))
        self.best = _manager(self.workdir / BEST_DIR, 1)

    def latest_step(self) -> int | None:
        return self.latest.latest_step()

    def save(self, step: int, state, meta: dict, latest: bool = True, best: bool = False) -> None:
        """Saves `state` (a host-readable TrainState) at `step` among the latest and/or as best."""
        meta = jsonable({**meta, "step": int(step), "fingerprint": self.fingerprint})
        variables = {"params": state.params, "batch_stats": state.batch_stats}
        # A resumed run redoes the steps after its checkpoint; a step saved before is kept.
        if best and step not in self.best.all_steps():
            self.best.save(
                step,
                args=ocp.args.Composite(
                    variables=ocp.args.StandardSave(variables), meta=ocp.args.JsonSave(meta)
                ),
            )
        if latest and step not in self.latest.all_steps():
            train = {"step": state.step, "opt_state": state.opt_state}
            self.latest.save(
                step,
                args=ocp.args.Composite(
                    variables=ocp.args.StandardSave(variables),
                    train=ocp.args.StandardSave(train),
                    meta=ocp.args.JsonSave(meta),
                ),
            )

    def check_compatible(self) -> dict | None:
        """Meta of the latest checkpoint (None without one); CheckpointError when it was
        written by an incompatible config or is unreadable."""
        step = self.latest.latest_step()
        if step is None:
            return None
        path = self.workdir / LATEST_DIR / str(step)
        meta = _restore_meta(self.latest, step, path)
        try:
            saved = _comparable(meta.get("fingerprint", {}))
        except ConfigError as err:  # only a hand edit of the meta can make one
            raise CheckpointError(
                f"checkpoint {path} has a config fingerprint this version cannot read ({err}); "
                "it was edited or is corrupt (use another --workdir)"
            ) from err
        mine = _comparable(self.fingerprint)
        diff = sorted(k for k in set(saved) | set(mine) if saved.get(k) != mine.get(k))
        if diff:
            key = diff[0]
            raise CheckpointError(
                f"checkpoint {path} was written with {key}={saved.get(key)!r} but this config has "
                f"{mine.get(key)!r} ({len(diff)} incompatible value(s)); use the same config to "
                "resume or another --workdir"
            )
        return meta

    def restore(self, state):
        """Restores the latest checkpoint into the structure of `state`.

        Returns (state, meta), or (None, None) when there is no checkpoint yet.
        Raises CheckpointError when it is unreadable or from an incompatible config.
        """
        meta = self.check_compatible()
        if meta is None:
            return None, None
        step = self.latest.latest_step()
        path = self.workdir / LATEST_DIR / str(step)
        variables = {"params": state.params, "batch_stats": state.batch_stats}
        train = {"step": state.step, "opt_state": state.opt_state}
        try:
            restored = self.latest.restore(
                step,
                args=ocp.args.Composite(
                    variables=ocp.args.StandardRestore(variables),
                    train=ocp.args.StandardRestore(train),
                ),
            )
        except Exception as err:  # Orbax raises many types for damaged files
            raise CheckpointError(
                f"checkpoint {path}: cannot be restored ({_reason(err)}); it is corrupt or "
                f"incompatible (other steps on disk: {_other_steps(path)}; delete it to resume "
                "from the latest of them, or use another --workdir)"
            ) from err
        _check_finite(restored["variables"], path)
        # Fresh uncommitted arrays, like those of a new run: Orbax's arrays are committed to
        # a device, which changes the jit signature and would recompile every step function.
        fresh = lambda tree: jax.tree.map(lambda x: jax.numpy.asarray(np.asarray(x)), tree)  # noqa: E731
        v, t = fresh(restored["variables"]), fresh(restored["train"])
        state = state.replace(
            step=t["step"],
            params=v["params"],
            batch_stats=v["batch_stats"],
            opt_state=t["opt_state"],
        )
        return state, meta

    def close(self) -> None:
        self.latest.close()
        self.best.close()


def _restore_meta(manager, step: int, path: Path) -> dict:
    try:
        return dict(
            manager.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
        )
    except Exception as err:
        raise CheckpointError(
            f"checkpoint {path}: its meta item is unreadable ({type(err).__name__}); it is "
            "corrupt (delete it or use another --workdir)"
        ) from err


def load_variables(workdir: str | os.PathLike, which: str = "best"):
    """(config, variables) of a trained run, for inference.

    Args:
      workdir: the training workdir (holding config.json).
      which: "best" (highest validation max F1; falls back to "latest" with a note
        on stderr when the run never validated), "latest", or the PATH of one step
        folder such as `runs/demo/checkpoints/1200` (its workdir is two levels up).
    Returns:
      (ConfigDict, {"params": ..., "batch_stats": ...}) with arrays on the default device.
    Raises:
      CheckpointError when the config or checkpoint is missing, corrupt or unreadable.
    """
    workdir = Path(workdir).absolute()
    if which in ("best", "latest"):
        sub = BEST_DIR if which == "best" else LATEST_DIR
        if (
            which == "best"
            and not _has_steps(workdir / BEST_DIR)
            and _has_steps(workdir / LATEST_DIR)
        ):
            print(
                f"note: {workdir}: no best checkpoint (never validated); using the latest",
                file=sys.stderr,
            )
            sub = LATEST_DIR
        directory = workdir / sub
        if not _has_steps(directory):
            raise CheckpointError(
                f"{directory}: no checkpoint found; train first or check --workdir"
            )
        _check_entries(directory)
        step = max(int(e.name) for e in directory.iterdir() if e.name.isdigit())
    else:
        path = Path(which).absolute()
        if not path.is_dir() or not path.name.isdigit():
            raise CheckpointError(
                f"checkpoint {which}: expected 'best', 'latest' or a step folder such as "
                f"{workdir / LATEST_DIR / '1200'}"
            )
        directory, step = path.parent, int(path.name)
        workdir = directory.parent
    config = read_config(workdir)
    path = directory / str(step)
    try:
        manager = ocp.CheckpointManager(
            directory,
            options=ocp.CheckpointManagerOptions(
                read_only=True, create=False, save_interval_steps=0
            ),
        )
        restored = manager.restore(
            step,
            args=ocp.args.Composite(
                variables=ocp.args.StandardRestore(_local_target(path / "variables"))
            ),
        )
        variables = dict(restored["variables"])
    except Exception as err:
        raise CheckpointError(
            f"checkpoint {path}: cannot be restored ({_reason(err)}); it is corrupt or not an "
            f"lcpr_jax checkpoint (other steps on disk: {_other_steps(path)})"
        ) from err
    if "params" not in variables:
        raise CheckpointError(f"checkpoint {path}: has no params; not an lcpr_jax checkpoint")
    _check_finite(variables, path)
    variables.setdefault("batch_stats", {})
    variables = jax.tree.map(jax.numpy.asarray, variables)
    return config, variables


def _reason(err: Exception) -> str:
    """The exception's type and first words (Orbax and TensorStore messages run for lines)."""
    text = str(err).splitlines()[0] if str(err) else ""
    if len(text) > 100:
        text = text[:100].rsplit(" ", 1)[0] + " ..."
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def _other_steps(path: Path) -> str:
    """The other step folders beside the checkpoint `path` ("none" when there are none)."""
    steps = sorted(int(e.name) for e in path.parent.iterdir() if e.name.isdigit())
    others = [str(s) for s in steps if str(s) != path.name]
    return "step " + ", ".join(others) if others else "none"


def _check_finite(variables, path: Path) -> None:
    """CheckpointError naming the first array of `variables` holding NaN or inf: damaged
    bytes restore without error as such values (training never saves them: it stops on a
    non-finite loss or gradient first)."""
    leaves = jax.tree_util.tree_flatten_with_path(variables)[0]
    for key_path, leaf in leaves:
        if not np.isfinite(np.asarray(leaf)).all():
            name = "/".join(str(getattr(k, "key", k)) for k in key_path)
            raise CheckpointError(
                f"checkpoint {path}: {name} holds NaN or inf values; its files are damaged "
                f"(other steps on disk: {_other_steps(path)})"
            )


def _local_target(item: Path):
    """Shapes and dtypes of a saved item, placed on this process's first device.

    Without a target Orbax restores onto the saved devices, and a checkpoint written
    over several devices or processes could not be read on one device.
    """
    metadata = ocp.StandardCheckpointer().metadata(item).item_metadata
    device = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    return jax.tree.map(lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype, sharding=device), metadata)


def _has_steps(directory: Path) -> bool:
    return directory.is_dir() and any(e.name.isdigit() for e in directory.iterdir())
