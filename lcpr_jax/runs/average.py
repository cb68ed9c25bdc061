"""Weight averaging of a run's last checkpoints into one network (stochastic weight averaging,
Izmailov et al. 2018, done after training from the kept step folders).

  python -m lcpr_jax.runs.average --workdir runs/kitti_bev_long --last 3 --out runs/kb_avg
  python evaluate.py --workdir runs/kb_avg --config configs/kitti_bev.py

Late in a run at a constant learning rate the checkpoints scatter around a good region
(06 max F1 of one run 0.88-0.90 from step 3000 on); their mean lies nearer its centre. On
real KITTI 06 the mean of the last three checkpoints of the long LiDAR-only run scored 0.925
and 0.900 (two seeds) against 0.882-0.896 and 0.879-0.887 for each of them (README "Real
KITTI geometry"); at the demo's 200 steps it did not help. Parameters and BatchNorm running
statistics are both averaged (the statistics of the mean weights are not the mean of the
statistics, but for checkpoints this close the difference did not cost).
OUT is a run folder like any other (config.json, best/<last step>): evaluate.py, the loop
detector and the export read it as they read the run itself; WORKDIR is only read.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from lcpr_jax.errors import CheckpointError, ConfigError, LcprError
from lcpr_jax.runs.checkpoints import LATEST_DIR, Checkpoints, load_variables
from lcpr_jax.runs.config_store import write_config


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


def average_run(workdir, out, steps=None, last: int = 3) -> Path:
    """Writes the run folder `out` holding the mean of `workdir`'s checkpoints at `steps`
    (default: its `last` kept ones) as its best checkpoint; returns `out`."""
    workdir, out = Path(workdir), Path(out)
    if out.absolute() == workdir.absolute():
        raise ConfigError(f"--out {out}: must not be the run averaged (it is only read)")
    kept = kept_steps(workdir)
    chosen = [int(s) for s in steps] if steps else kept[-int(last) :]
    missing = [s for s in chosen if s not in kept]
    if missing or not chosen:
        raise CheckpointError(
            f"{workdir / LATEST_DIR}: no step {missing[0] if missing else '(none chosen)'}; "
            f"kept steps: {', '.join(map(str, kept)) or 'none'}"
        )
    loaded = [load_variables(workdir, str(workdir / LATEST_DIR / str(s))) for s in chosen]
    config = loaded[-1][0]
    mean = average_variables([v for _, v in loaded])
    config.variant = f"{config.get('variant', '') or 'default'} (weights of steps " + (
        "+".join(map(str, chosen)) + " averaged)"
    )
    out.mkdir(parents=True, exist_ok=True)
    write_config(out, config)
    state = argparse.Namespace(
        params=mean["params"], batch_stats=mean.get("batch_stats", {}), step=0, opt_state={}
    )
    checkpoints = Checkpoints(out, config)
    meta = {"source": str(workdir), "averaged_steps": chosen}
    checkpoints.save(max(chosen), state, meta, latest=False, best=True)
    checkpoints.close()
    (out / "average.json").write_text(json.dumps(meta, indent=1))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--workdir", required=True, help="the run (train with keep_checkpoints >= K)")
    p.add_argument("--out", required=True, help="the run folder to write")
    p.add_argument("--steps", type=int, nargs="*", help="step folders to average")
    p.add_argument("--last", type=int, default=3, help="else the last K kept ones (default 3)")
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
