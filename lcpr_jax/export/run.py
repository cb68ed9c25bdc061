"""`export_checkpoint`: a run's checkpoint -> descriptor.jaxexport, descriptor.onnx, model.json."""

from __future__ import annotations

import os
import shutil
import sys
import time
from pathlib import Path

import jax

from lcpr_jax.errors import CheckpointError, ConfigError, OutputError
from lcpr_jax.export.descriptor import DescriptorSpec, descriptor_function
from lcpr_jax.export.jax_artifact import JAX_FILE, PLATFORMS, export_jax, write_jax
from lcpr_jax.export.model_card import build_card, write_card
from lcpr_jax.export.onnx_artifact import ONNX_FILE, OPSET, export_onnx
from lcpr_jax.export.substitute import SUBSTITUTED
from lcpr_jax.retrieval.whitening import WHITENING_FILE

# Imported from where it lives today (another change moves it to a lower package).
from lcpr_jax.runs.checkpoints import BEST_DIR, LATEST_DIR, load_variables
from lcpr_jax.runs.saved_evaluation import (
    has_saved_whitening,
    results_file,
    saved_branch_weighting,
    saved_descriptor_branches,
    saved_point_draws,
    saved_results_of,
    saved_threshold,
    saved_whitening,
    saved_whitening_file,
    with_saved_branch_weighting,
    with_saved_descriptor,
)

FORMATS = ("jax", "onnx")


def checked_formats(formats) -> tuple[str, ...]:
    """`formats` as a tuple when it is a non-empty subset of FORMATS, else ConfigError."""
    formats = tuple(formats)
    if not formats or any(f not in FORMATS for f in formats):
        raise ConfigError(f"export formats {list(formats)}: expected a subset of {list(FORMATS)}")
    return formats


def source_folders(workdir, which: str) -> list[Path]:
    """The folders an export of checkpoint `which` of `workdir` reads from: its evaluation,
    its checkpoint folders and, for a step folder, the folder holding it."""
    workdir = Path(workdir)
    folders = [results_file(workdir).parent, workdir / BEST_DIR, workdir / LATEST_DIR]
    if which not in ("best", "latest"):
        folders.append(Path(which).parent)
    return folders


def check_out(workdir, which: str, out: Path) -> None:
    """OutputError when `out` is `workdir` itself or lies in a folder the export reads from
    (whitening.npz would be copied onto itself, a checkpoint could be overwritten)."""
    target = out.resolve()
    default = Path(workdir) / "export"
    if target == Path(workdir).resolve():
        raise OutputError(
            f"--out {out}: is the workdir itself; name a folder of its own such as {default}"
        )
    for folder in source_folders(workdir, which):
        source = folder.resolve()
        if target == source or source in target.parents:
            raise OutputError(
                f"--out {out}: lies in {folder}, which the export reads from; name another "
                f"folder such as {default}"
            )


def checkpoint_step(workdir: str | os.PathLike, which: str) -> int:
    """The step `load_variables(workdir, which)` restores (same choice of folder)."""
    if which not in ("best", "latest"):
        return int(Path(which).name)
    workdir = Path(workdir)
    for sub in (BEST_DIR, LATEST_DIR) if which == "best" else (LATEST_DIR,):
        steps = [int(e.name) for e in (workdir / sub).glob("*") if e.name.isdigit()]
        if steps:
            return max(steps)
    raise CheckpointError(f"{workdir}: no checkpoint found; train first or check --workdir")


def evaluation_section(workdir, which: str) -> dict | None:
    """model.json's "evaluation" section from what evaluate.py recorded for checkpoint
    `which` of `workdir` (None when it scored another checkpoint, or none). It only reads:
    a whitening it names is loaded (CheckpointError naming the file when that fails), so
    that copy_whitening copies only a file the detector can read."""
    results = saved_results_of(workdir, which)
    if not results:
        return None
    whitening = None
    if has_saved_whitening(workdir, which):
        whitening = {
            "file": WHITENING_FILE,
            "threshold": saved_threshold(workdir, whitened=True),
            "power": saved_whitening(workdir, which).power,
            "format": "numpy .npz: x -> normalise((x - mean) @ projection)",
        }
    return {
        "point_draws": saved_point_draws(workdir, which),
        "threshold": saved_threshold(workdir),
        "whitening": whitening,
        "results": str((Path(workdir) / "eval" / "results.json").absolute()),
    }


def copy_whitening(workdir, which: str, out: Path) -> None:
    """Copies the whitening evaluation_section named into `out`, so that the export is
    whole without the workdir."""
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(saved_whitening_file(workdir, which), out / WHITENING_FILE)


def export_variables(
    config, variables, out, checkpoint: dict, formats=FORMATS, evaluation: dict | None = None
) -> dict:
    """Writes the artefacts of `formats` and model.json into `out`; returns model.json's dict
    (with "seconds": the time each artefact took). evaluation: model.json's section of it
    (evaluation_section)."""
    formats = checked_formats(formats)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec = DescriptorSpec.from_config(config)
    fn = descriptor_function(config, variables)
    files, seconds = {}, {}
    if "jax" in formats:
        start = time.perf_counter()
        write_jax(export_jax(fn, spec), out / JAX_FILE)
        seconds["jax"] = time.perf_counter() - start
        files["jax"] = {
            "file": JAX_FILE,
            "platforms": list(PLATFORMS),
            "batch": "symbolic b",
            "jax_version": jax.__version__,
        }
    if "onnx" in formats:
        from importlib.metadata import version

        start = time.perf_counter()
        export_onnx(fn, spec, out / ONNX_FILE)
        seconds["onnx"] = time.perf_counter() - start
        files["onnx"] = {
            "file": ONNX_FILE,
            "opset": OPSET,
            "batch": "symbolic b",
            "converter": f"jax2onnx {version('jax2onnx')}",
            "rewritten_for_export": SUBSTITUTED,
        }
    card = build_card(config, spec, checkpoint, files, evaluation)
    write_card(card, out)
    return card | {"seconds": seconds}


def export_checkpoint(workdir, which: str = "best", out=None, formats=FORMATS) -> dict:
    """Restores `workdir`'s checkpoint (train.checkpoints.load_variables) and exports it to
    `out` (default `workdir/export`). The arguments and what evaluate.py recorded are
    checked before the checkpoint is restored or anything is written."""
    formats = checked_formats(formats)
    out = Path(workdir) / "export" if out is None else Path(out)
    check_out(workdir, which, out)
    # Before the fallback below: evaluate.py records the checkpoint as it was asked for.
    evaluation = evaluation_section(workdir, which)
    saved_branch_weighting(workdir, which)  # checked here, applied once restored
    saved_descriptor_branches(workdir, which)  # likewise
    config, variables = load_variables(workdir, which)
    # The exported descriptor is the one the evaluation's thresholds and whitening are for.
    with_saved_branch_weighting(config, workdir, which)
    config, variables = with_saved_descriptor(config, variables, workdir, which)
    step = checkpoint_step(workdir, which)
    if evaluation and evaluation["whitening"]:
        copy_whitening(workdir, which, out)
    if which == "best" and not any(Path(workdir, BEST_DIR).glob("[0-9]*")):
        which = "latest"  # load_variables fell back (and said so)
    checkpoint = {"workdir": str(Path(workdir).absolute()), "which": which, "step": step}
    card = export_variables(config, variables, out, checkpoint, formats, evaluation)
    print(f"exported step {step} of {workdir} to {out}: {sorted(card['files'])}", file=sys.stderr)
    return card
