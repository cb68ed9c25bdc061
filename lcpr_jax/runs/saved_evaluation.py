"""What evaluate.py recorded for a run's checkpoint in `workdir/eval/results.json`: the
max-F1 thresholds, the number of point draws, the branch weighting, the branches of the
descriptor (eval.branches) and the whitening. The loop detector and the export read them,
so that a detector runs the descriptor its threshold was found with."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from lcpr_jax.errors import CheckpointError, ConfigError
from lcpr_jax.retrieval.whitening import WHITENED_ROW


def results_file(workdir) -> Path:
    """Where evaluate.py records a run's results: `workdir/eval/results.json`."""
    return Path(workdir) / "eval" / "results.json"


def _malformed(workdir, key: str, value, expected: str) -> CheckpointError:
    """The one sentence for a value of results.json that evaluate.py does not write."""
    shown = repr(value) if len(repr(value)) <= 60 else repr(value)[:57] + "..."
    return CheckpointError(
        f'{results_file(workdir)}: "{key}" is {shown}, expected {expected}; run evaluate.py '
        "again (it writes the file anew)"
    )


def saved_results(workdir) -> dict:
    """`workdir/eval/results.json`, or {} when there is none; CheckpointError when it is
    there but unreadable (read as none, a detector would take every best match for a loop,
    with no threshold)."""
    file = results_file(workdir)
    if not file.is_file():
        return {}
    try:
        results = json.loads(file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(
            f"{file}: unreadable ({type(err).__name__}); run evaluate.py again (it writes the "
            "file anew) or delete it"
        ) from err
    if not isinstance(results, dict):
        raise CheckpointError(f"{file}: not the results evaluate.py writes (a JSON object)")
    return results


def saved_results_of(workdir, which: str) -> dict:
    """saved_results when evaluate.py recorded them for checkpoint `which`, else {}."""
    results = saved_results(workdir)
    return results if str(results.get("checkpoint")) == str(which) else {}


def saved_threshold(workdir, whitened: bool = False) -> float | None:
    """The full descriptor's max-F1 threshold in `workdir/eval/results.json`, if evaluated
    (`whitened`: its "+ whitening" row's)."""
    results = saved_results(workdir)
    try:
        primary = results["primary"] + (WHITENED_ROW if whitened else "")
        values = [
            r["threshold_at_max_f1"]
            for r in results["methods"][primary].values()
            if r.get("threshold_at_max_f1") is not None
        ]
    except (KeyError, TypeError, AttributeError):
        return None
    bad = [v for v in values if isinstance(v, bool) or not isinstance(v, (int, float))]
    if bad:  # np.mean of a string was a traceback from the detector or the export
        raise _malformed(workdir, "threshold_at_max_f1", bad[0], "a number")
    return float(np.mean(values)) if values else None


def saved_point_draws(workdir, which: str) -> int:
    """The eval.point_draws evaluate.py used for checkpoint `which` of `workdir` (1 when
    it evaluated another checkpoint, or none); CheckpointError naming the file when the
    recorded value is not a count."""
    draws = saved_results_of(workdir, which).get("point_draws", 1)
    if isinstance(draws, bool) or not isinstance(draws, int) or draws < 1:
        raise _malformed(workdir, "point_draws", draws, "an integer >= 1")
    return draws


def saved_branch_weighting(workdir, which: str) -> str | None:
    """The model.branch_weighting evaluate.py recorded for checkpoint `which` of `workdir`
    (None when it recorded none); CheckpointError naming the file when it is not one the
    model knows (checked here: the model's own check would blame config.json)."""
    from lcpr_jax.models.lcpr import BRANCH_WEIGHTINGS

    weighting = saved_results_of(workdir, which).get("branch_weighting")
    if weighting is not None and weighting not in BRANCH_WEIGHTINGS:
        raise _malformed(
            workdir, "branch_weighting", weighting, f"one of {list(BRANCH_WEIGHTINGS)}"
        )
    return weighting


def with_saved_branch_weighting(config, workdir, which: str):
    """`config` (a run's, changed in place and returned) with the model.branch_weighting
    evaluate.py used for checkpoint `which` of `workdir`, when it recorded one: its
    thresholds and whitening are for that descriptor (errors: saved_branch_weighting)."""
    weighting = saved_branch_weighting(workdir, which)
    if weighting is not None:
        config.model.branch_weighting = weighting
    return config


def saved_descriptor_branches(workdir, which: str) -> tuple[str, ...]:
    """The eval.branches evaluate.py scored checkpoint `which` of `workdir` with: () for the
    network's own descriptor (or no record); CheckpointError naming the file when the
    record is not a list of the network's branch names."""
    from lcpr_jax.models.lcpr import BRANCHES

    branches = saved_results_of(workdir, which).get("descriptor_branches") or []
    if not isinstance(branches, list) or not all(b in BRANCHES for b in branches):
        raise _malformed(
            workdir, "descriptor_branches", branches, f"a list of names among {list(BRANCHES)}"
        )
    return tuple(branches)


def with_saved_descriptor(config, variables, workdir, which: str):
    """(config, variables) describing with the descriptor evaluate.py scored checkpoint
    `which` of `workdir` with, since its thresholds and whitening are for that descriptor:
    with eval.branches recorded, model.branches narrowed to those branches (config changed
    in place) and the checkpoint's modules that only the left-out branches use dropped, so
    that the network built from the config is that descriptor's; else both unchanged."""
    branches = saved_descriptor_branches(workdir, which)
    if not branches:
        return config, variables
    from lcpr_jax.models import build_model
    from lcpr_jax.runs.checkpoint_fit import modules_of

    config.model.branches = branches
    keep = modules_of(build_model(config.model), config.data)
    narrowed = {
        kind: {name: tree for name, tree in trees.items() if name in keep.get(kind, ())}
        for kind, trees in variables.items()
    }
    return config, narrowed


def has_saved_whitening(workdir, which: str) -> bool:
    """Whether evaluate.py fitted a whitening for checkpoint `which` of `workdir`."""
    return "whitening" in saved_results_of(workdir, which)


def saved_whitening_file(workdir, which: str) -> Path:
    """The whitening.npz evaluate.py fitted for checkpoint `which` of `workdir`; ConfigError
    naming the file when there is none, or when it was fitted for another checkpoint, and
    CheckpointError when results.json does not name it."""
    file = results_file(workdir)
    results = saved_results(workdir)
    if "whitening" not in results:
        raise ConfigError(
            f"{file}: no whitening was fitted; run evaluate.py --workdir {workdir} "
            f"--checkpoint {which} --config.eval.whiten_power=-0.25 first"
        )
    if str(results.get("checkpoint")) != str(which):
        raise ConfigError(
            f"{file}: the whitening was fitted for checkpoint {results.get('checkpoint')}, "
            f"not {which}; evaluate checkpoint {which} with eval.whiten_power set"
        )
    entry = results["whitening"]
    name = entry.get("file") if isinstance(entry, dict) else None
    if not isinstance(name, str) or not name:
        raise CheckpointError(
            f'{file}: "whitening" names no "file" (expected the name of its .npz beside '
            "results.json); run evaluate.py again (it writes the file anew)"
        )
    return Path(workdir) / "eval" / name


def saved_whitening(workdir, which: str):
    """The Whitening of saved_whitening_file (same errors)."""
    from lcpr_jax.retrieval.whitening import load_whitening

    return load_whitening(saved_whitening_file(workdir, which))
