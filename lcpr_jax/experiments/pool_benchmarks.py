"""Pools cross-scene benchmarks of the same towns into one table: the same command run with
other training seeds (`--config.seed=N`), so that each cell's spread holds the spread of
the training runs as well as the towns'.

  python -m lcpr_jax.experiments.cross_scene --workdir runs/xs --config.seed=0
  python -m lcpr_jax.experiments.cross_scene --workdir runs/xs_s1 --config.seed=1
  python -m lcpr_jax.experiments.pool_benchmarks runs/xs runs/xs_s1 --out runs/xs_seeds

Writes <out>/benchmark.md (also printed) and benchmark.json; <out> may hold an earlier
pooled benchmark (replaced), not an input's or another run's own benchmark.json.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lcpr_jax.errors import ConfigError, DataError, LcprError, OutputError, writable_dir
from lcpr_jax.experiments import benchmark_table

BENCHMARK_FILE = "benchmark.json"
# What benchmark_table.pool reads of each town of a cell.
TOWN_NUMBERS = (*benchmark_table.METRICS, "num_queries", "num_revisits")


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _benchmark_fault(bench) -> str | None:
    """What `bench` (a loaded benchmark.json) lacks of what pooling reads, else None."""
    if not isinstance(bench, dict):
        return f"a JSON {type(bench).__name__}, expected an object"
    for key, kind in (("columns", list), ("towns", dict), ("methods", dict)):
        if not isinstance(bench.get(key), kind):
            return f"no {key!r} {'list' if kind is list else 'object'}"
    if not all(isinstance(c, str) for c in bench["columns"]):
        return "'columns' is not a list of names"
    kinds = (("budget", str), ("recall_columns", list), ("whitening_powers", dict),
             ("descriptor_branches", list))  # fmt: skip
    for key, kind in kinds:
        if bench.get(key) is not None and not isinstance(bench[key], kind):
            return f"{key!r} is not a JSON {kind.__name__}"
    for run, powers in (bench.get("whitening_powers") or {}).items():
        if not isinstance(powers, dict) or not all(
            isinstance(r, dict) and _is_number(r.get("power")) for r in powers.values()
        ):
            return f"whitening_powers[{run!r}] has a row without a numeric 'power'"
    for row, cells in bench["methods"].items():
        if not isinstance(cells, dict):
            return f"methods[{row!r}] is not an object of cells"
        for col, cell in cells.items():
            fault = _cell_fault(cell)
            if fault:
                return f"methods[{row!r}][{col!r}] {fault}"
    return None


def _cell_fault(cell) -> str | None:
    """What one cell lacks of its per-town results, else None."""
    towns = cell.get("towns") if isinstance(cell, dict) else None
    if not isinstance(towns, list):
        return "has no 'towns' list"
    for number, town in enumerate(towns, start=1):
        if not isinstance(town, dict) or not isinstance(town.get("sequence"), str):
            return f"town {number} has no 'sequence' name"
        missing = [k for k in TOWN_NUMBERS if not _is_number(town.get(k))]
        if missing:
            return f"town {number} ({town['sequence']}) has no number {missing[0]!r}"
    return None


def read_benchmark(path: Path) -> dict:
    """The benchmark dict of `path`, else DataError naming the file and what it lacks."""
    try:
        bench = json.loads(path.read_text())
        fault = _benchmark_fault(bench)
    except (OSError, ValueError) as err:
        fault = str(err)
    if fault:
        raise DataError(
            f"{path}: not a benchmark written by lcpr_jax.experiments.cross_scene ({fault})"
        )
    return bench


def pooled_benchmark(workdirs, recall_columns=None) -> dict:
    """The pooled benchmark dict of the workdirs' benchmark.json files, with its table."""
    workdirs = [Path(w) for w in workdirs]
    names = [w.name for w in workdirs]  # the table's labels
    if len(set(names)) != len(names):
        raise ConfigError(f"pool: two workdirs have the same folder name ({', '.join(names)})")
    benches = {w.name: read_benchmark(w / BENCHMARK_FILE) for w in workdirs}
    descriptors = {run: tuple(b.get("descriptor_branches") or ()) for run, b in benches.items()}
    if len(set(descriptors.values())) > 1:
        each = ", ".join(f"{run} {' + '.join(d) or 'all'}" for run, d in descriptors.items())
        raise ConfigError(
            f"pool: the runs score LCPR with different descriptors (eval.branches: {each}); "
            "pool runs of one descriptor"
        )
    bench = benchmark_table.pool(benches)
    bench["descriptor_branches"] = list(next(iter(descriptors.values())))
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
    bench["table"] += "\n" + per_run_means(benches, bench)
    return bench


def per_run_means(benches: dict[str, dict], pooled: dict) -> str:
    """Each row's mean of the columns' max F1 in every run and pooled: how far the training
    runs (seeds) spread, which the pooled cells' spread mixes with the towns'."""
    columns = pooled["columns"]
    lines = [
        "Mean of the columns' max F1, each run and pooled:",
        "",
        "| Method | " + " | ".join(benches) + " | pooled |",
        "|" + "|".join([":---"] + ["---:"] * (len(benches) + 1)) + "|",
    ]
    for name, per_col in pooled["methods"].items():
        runs = [b["methods"].get(name, {}) for b in benches.values()]
        values = [benchmark_table.column_mean(cells, columns) for cells in (*runs, per_col)]
        lines.append(
            f"| {name} | " + " | ".join("-" if v is None else f"{v:.3f}" for v in values) + " |"
        )
    return "\n".join(lines) + "\n"


def _is_pooled_output(path: Path) -> bool:
    """Whether `path` is a benchmark.json this command wrote (a rerun may replace it)."""
    try:
        bench = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(bench, dict) and "pooled" in bench


def checked_out(out, workdirs) -> Path:
    """`out` as a Path once it is a folder that can be written, none of `workdirs`, and
    holds no benchmark.json but an earlier pooled one: a run's own result is refused, not
    replaced."""
    out = Path(out)
    inputs = {Path(w).resolve(): w for w in workdirs}
    if out.resolve() in inputs:
        raise OutputError(
            f"--out {out}: is the input {inputs[out.resolve()]}, whose {BENCHMARK_FILE} it would "
            "replace; name another folder"
        )
    writable_dir(out, "--out", create=False)
    earlier = out / BENCHMARK_FILE
    if earlier.exists() and not _is_pooled_output(earlier):
        raise OutputError(
            f"--out {out}: holds a {BENCHMARK_FILE} that this command did not write (a run's "
            "own result), which it would replace; name another folder"
        )
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("workdirs", nargs="+", help="cross_scene --workdir folders")
    parser.add_argument(
        "--out",
        required=True,
        help="folder for benchmark.md and .json: new, or holding an earlier pooled benchmark",
    )
    args = parser.parse_args(argv)
    try:
        out = checked_out(args.out, args.workdirs)
        bench = pooled_benchmark(args.workdirs)
        out.mkdir(parents=True, exist_ok=True)
    except LcprError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    (out / "benchmark.md").write_text(bench["table"])
    (out / "benchmark.json").write_text(json.dumps(bench, indent=2))
    print(bench["table"])
    print(f"wrote {out / 'benchmark.md'} and benchmark.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
