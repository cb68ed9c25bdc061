"""Pools cross-scene benchmarks of the same towns into one table: the same command run with
other training seeds (`--config.seed=N`), so that each cell's spread holds the spread of
the training runs as well as the towns'.

  python -m lcpr_jax.experiments.cross_scene --workdir runs/xs --config.seed=0
  python -m lcpr_jax.experiments.cross_scene --workdir runs/xs_s1 --config.seed=1
  python -m lcpr_jax.experiments.pool_benchmarks runs/xs runs/xs_s1 --out runs/xs_seeds

Writes <out>/benchmark.md (also printed) and benchmark.json.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lcpr_jax.errors import ConfigError, LcprError
from lcpr_jax.experiments import benchmark_table


def pooled_benchmark(workdirs, recall_columns=None) -> dict:
    """The pooled benchmark dict of the workdirs' benchmark.json files, with its table."""
    workdirs = [Path(w) for w in workdirs]
    names = [w.name for w in workdirs]  # the table's labels
    if len(set(names)) != len(names):
        raise ConfigError(f"pool: two workdirs have the same folder name ({', '.join(names)})")
    benches = {}
    for workdir in workdirs:
        path = workdir / "benchmark.json"
        try:
            benches[workdir.name] = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise ConfigError(
                f"{path}: not a benchmark written by lcpr_jax.experiments.cross_scene ({err})"
            ) from err
    bench = benchmark_table.pool(benches)
    first = next(iter(benches.values()))
    recall = first.get("recall_columns", []) if recall_columns is None else recall_columns
    bench["recall_columns"] = list(recall)
    runs = ", ".join(benches)
    budget = first.get("budget", "")
    bench["budget"] = (budget + " " if budget else "") + (
        f"Pooled over {len(benches)} runs of the benchmark ({runs}): each cell is over "
        "every town of every run (a row the same in every run, over its towns once)."
    )
    bench["pooled"] = list(benches)
    bench["whitening_powers"] = {
        run: powers
        for run, b in benches.items()
        for powers in (b.get("whitening_powers") or {}).values()
    }
    title = f"Synthetic cross-scene benchmark, {len(benches)} training runs pooled"
    bench["table"] = benchmark_table.markdown(bench, tuple(recall), title=title)
    return bench


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("workdirs", nargs="+", help="cross_scene --workdir folders")
    parser.add_argument("--out", required=True, help="folder for benchmark.md and .json")
    args = parser.parse_args(argv)
    try:
        bench = pooled_benchmark(args.workdirs)
    except LcprError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "benchmark.md").write_text(bench["table"])
    (out / "benchmark.json").write_text(json.dumps(bench, indent=2))
    print(bench["table"])
    print(f"wrote {out / 'benchmark.md'} and benchmark.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
