"""Weight averaging of a run's last checkpoints into one network (stochastic weight averaging,
Izmailov et al. 2018, done after training from the kept step folders).

  python -m lcpr_jax.runs.average --workdir runs/kitti_bev_long --last 3 --out runs/kb_avg
  python evaluate.py --workdir runs/kb_avg --config configs/kitti_bev.py

Late in a run at a constant learning rate the checkpoints scatter around a good region
(06 max F1 of one run 0.88-0.90 from step 3000 on); their mean lies nearer its centre. On
real KITTI 06 the mean of the last three checkpoints of the long LiDAR-only run scored 0.925
and 0.900 (two seeds) against 0.882-0.896 and 0.879-0.887 for each of them
(docs/kitti_bev.md); at the demo's 200 steps it did not help. Parameters and BatchNorm running
statistics are both averaged (the statistics of the mean weights are not the mean of the
statistics, but for checkpoints this close the difference did not cost).
OUT is a run folder like any other (config.json, best/<last step>): evaluate.py, the loop
detector and the export read it as they read the run itself; WORKDIR is only read. OUT lies
outside WORKDIR and is new, empty, or exactly an earlier output of this command for the
same WORKDIR (its config.json, best/, average.json and an empty checkpoints/, nothing
else), which a rerun replaces once the new average is complete.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from lcpr_jax.errors import (
    CheckpointError,
    ConfigError,
    LcprError,
    OutputError,
    checked_count,
    replace_entries,
    writable_dir,
)
from lcpr_jax.runs.checkpoints import BEST_DIR, LATEST_DIR, Checkpoints, load_variables
from lcpr_jax.runs.config_store import CONFIG_FILE, write_config

AVERAGE_FILE = "average.json"
# Everything average_run writes (Checkpoints makes LATEST_DIR, left empty): an --out
# holding only these is an earlier output.
OUTPUT_ENTRIES = {CONFIG_FILE, BEST_DIR, AVERAGE_FILE, LATEST_DIR}


def kept_steps(workdir: str | os.PathLike) -> list[int]:
    """The step folders of `workdir/checkpoints`, ascending."""
    directory = Path(workdir) / LATEST_DIR
    if not directory.is_dir():
        raise CheckpointError(f"{directory}: no checkpoints folder; train first or check --workdir")
    return sorted(int(p.name) for p in directory.iterdir() if p.name.isdigit())


def average_variables(trees: list[dict]) -> dict:
    """The element-wise mean of variable trees of one structure (float32 leaves)."""
    import jax

    if not trees:
        raise ConfigError("weight averaging: no checkpoint to average")
    structure = jax.tree.structure(trees[0])
    for tree in trees[1:]:
        if jax.tree.structure(tree) != structure:
            raise CheckpointError("weight averaging: the checkpoints hold different variables")
    return jax.tree.map(
        lambda *leaves: np.mean([np.asarray(x, np.float64) for x in leaves], 0).astype(
            np.asarray(leaves[0]).dtype
        ),
        *trees,
    )


def _earlier_output_of(out: Path, workdir: Path) -> bool:
    """Whether `out` holds exactly what average_run wrote there from `workdir`."""
    if {p.name for p in out.iterdir()} != OUTPUT_ENTRIES or any((out / LATEST_DIR).iterdir()):
        return False
    try:
        source = json.loads((out / AVERAGE_FILE).read_text())["source"]
        return Path(source).resolve() == workdir.resolve()
    except (OSError, ValueError, TypeError, KeyError):
        return False


def check_out(workdir: Path, out: Path) -> None:
    """OutputError unless `out` can take the average of `workdir`: outside it (the run is
    only read), a folder that can be written, and new, empty or an earlier output of this
    command from the same workdir (one the user still needs is refused, not replaced)."""
    source, target = workdir.resolve(), out.resolve()
    if target == source or source in target.parents:
        raise OutputError(f"--out {out}: inside the run averaged ({workdir}), which is only read")
    writable_dir(out, "--out", create=False)
    if out.is_dir() and any(out.iterdir()) and not _earlier_output_of(out, workdir):
        raise OutputError(
            f"--out {out}: holds files and is not an earlier output of this command for "
            f"{workdir} (only {', '.join(sorted(OUTPUT_ENTRIES))}, {LATEST_DIR} empty); name a new "
            "or empty folder"
        )


def _chosen_steps(workdir: Path, steps, last) -> list[int]:
    """The kept steps to average: `steps`, else the last `last` kept ones."""
    last = checked_count(last, "--last")
    kept = kept_steps(workdir)
    chosen = [int(s) for s in steps] if steps else kept[-last:]
    missing = [s for s in chosen if s not in kept]
    if missing or not chosen:
        raise CheckpointError(
            f"{workdir / LATEST_DIR}: no step {missing[0] if missing else '(none chosen)'}; "
            f"kept steps: {', '.join(map(str, kept)) or 'none'}"
        )
    return chosen


def _write_run(folder: Path, config, mean: dict, meta: dict) -> None:
    """A run folder of `mean` as its best checkpoint at the last averaged step."""
    write_config(folder, config)
    state = argparse.Namespace(
        params=mean["params"], batch_stats=mean.get("batch_stats", {}), step=0, opt_state={}
    )
    checkpoints = Checkpoints(folder, config)
    checkpoints.save(max(meta["averaged_steps"]), state, meta, latest=False, best=True)
    checkpoints.close()
    (folder / AVERAGE_FILE).write_text(json.dumps(meta, indent=1))


def average_run(workdir, out, steps=None, last: int = 3) -> Path:
    """Writes the run folder `out` holding the mean of `workdir`'s checkpoints at `steps`
    (default: its `last` kept ones) as its best checkpoint; returns `out`. An earlier
    output there (see check_out) is replaced only once the new one is complete."""
    workdir, out = Path(workdir), Path(out)
    check_out(workdir, out)
    chosen = _chosen_steps(workdir, steps, last)
    loaded = [load_variables(workdir, str(workdir / LATEST_DIR / str(s))) for s in chosen]
    config = loaded[-1][0]
    mean = average_variables([v for _, v in loaded])
    config.variant = f"{config.get('variant', '') or 'default'} (weights of steps " + (
        "+".join(map(str, chosen)) + " averaged)"
    )
    meta = {"source": str(workdir.absolute()), "averaged_steps": chosen}
    # Written beside `out`, then moved in: an earlier output stays whole until the new one
    # is, and a rerun with the earlier last step does not keep the earlier best/<step>
    # (Checkpoints.save skips a step already saved).
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".lcpr-average-", dir=out.absolute().parent))
    try:
        new, old = staging / "new", staging / "old"
        new.mkdir()
        old.mkdir()
        _write_run(new, config, mean, meta)
        # config.json out first and in last: never beside another run's checkpoints.
        replace_entries(new, out, old, (CONFIG_FILE, AVERAGE_FILE, BEST_DIR, LATEST_DIR), "--out")
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out


def main(argv=None) -> int:
    # The whole first paragraph: its first line alone stops mid-sentence.
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--workdir", required=True, help="the run (train with keep_checkpoints >= K)")
    p.add_argument(
        "--out",
        required=True,
        help="the run folder to write, outside --workdir: new, empty, or an earlier output of "
        "this command for the same --workdir (replaced once the new average is complete)",
    )
    p.add_argument("--steps", type=int, nargs="*", help="step folders to average")
    p.add_argument("--last", type=int, default=3, help="else the last K >= 1 kept ones (default 3)")
    args = p.parse_args(argv)
    from absl import logging

    logging.set_verbosity(logging.ERROR)  # Orbax notes on every restore
    try:
        out = average_run(args.workdir, args.out, args.steps, args.last)
    except LcprError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {out}: evaluate it with `python evaluate.py --workdir {out}`")
    return 0


if __name__ == "__main__":
    sys.exit(main())
