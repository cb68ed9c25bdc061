"""The synthetic cross-scene benchmark as one command: generate, train LCPR (and extra runs),
evaluate every column with its protocol, write <workdir>/benchmark.md and benchmark.json.

  python -m lcpr_jax.experiments.cross_scene --workdir runs/cross_scene \
      [--config configs/cross_scene.py[:tiny]] [--skip-train] [--runs-variants lidar_only,concat]
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from lcpr_jax.config_file import load_config
from lcpr_jax.experiments import benchmark_table

LCPR_DIR = "lcpr"  # the main run's folder inside the workdir


def variant_config(config, config_file: str, variant: str):
    """`config` with the model section of `variant` (an ablation or baseline of
    configs/default.py) at the same size, and its method's recipe (late_fusion's per-branch
    losses, overlap_transformer's full-scan range images); data, eval and the rest of train
    stay as in `config`."""
    import ml_collections

    base = str(config.get("variant", "") or "")
    size = [p for p in base.split("+") if p in ("paper", "tiny")]
    other = load_config(config_file, "+".join([*size, variant]))
    out = ml_collections.ConfigDict(config.to_dict())
    out.model = ml_collections.ConfigDict(other.model.to_dict())
    out.train.branch_loss_weight = other.train.get("branch_loss_weight", 0.0)
    out.data.range_image = ml_collections.ConfigDict(other.data.range_image.to_dict())
    out.variant = variant  # the row name evaluate() gives this run
    return out


def _all_sequences(config, columns) -> list[str]:
    seqs = [*config.data.train_sequences, *config.data.val_sequences]
    for col in columns:
        seqs += list(col.sequences)
    return list(dict.fromkeys(str(s) for s in seqs))


def run_benchmark(
    config,
    workdir: str | os.PathLike,
    config_file: str = "configs/cross_scene.py",
    skip_train: bool = False,
    runs_variants=None,
    progress: bool = True,
) -> dict:
    """Generates the data, trains (unless `skip_train`), evaluates, writes the table.

    Runs live in <workdir>/lcpr and <workdir>/<variant>; each evaluate() group writes
    <workdir>/eval/<group>/. Returns the benchmark dict also written to benchmark.json.
    """
    from lcpr_jax.data.pipeline import ensure_caches
    from lcpr_jax.evaluation.run import evaluate

    start = time.perf_counter()
    workdir = Path(workdir).absolute()
    b = config.benchmark
    columns = benchmark_table.parse_columns(b.columns)
    variants = list(b.runs_variants if runs_variants is None else runs_variants)
    phases = {}

    t = time.perf_counter()
    ensure_caches(config.data, _all_sequences(config, columns), progress=progress)
    phases["data"] = time.perf_counter() - t

    t = time.perf_counter()
    run_dirs = [workdir / v for v in variants]
    if not skip_train:
        from lcpr_jax.train.loop import train_and_evaluate

        train_and_evaluate(config, workdir / LCPR_DIR)
        for variant, run_dir in zip(variants, run_dirs, strict=True):
            train_and_evaluate(variant_config(config, config_file, variant), run_dir)
    phases["train"] = time.perf_counter() - t

    t = time.perf_counter()
    results = {}
    loop_cols = [c for c in columns if c.protocol == "loop"]
    groups = [("loop", loop_cols)] if loop_cols else []
    groups += [(f"split_{i}", [c]) for i, c in enumerate(columns) if c.protocol == "split"]
    for group, cols in groups:
        res = evaluate(
            config,
            workdir / LCPR_DIR,
            checkpoint="best",
            protocol=cols[0].protocol,
            sequences=[s for c in cols for s in c.sequences],
            runs=[str(r) for r in run_dirs],
            progress=progress,
            out_dir=workdir / "eval" / group,
        )
        for c in cols:
            results[c.name] = res
    phases["eval"] = time.perf_counter() - t

    bench = benchmark_table.merge(columns, results)
    bench["recall_columns"] = list(b.recall_columns)
    bench["variant"] = str(config.get("variant", ""))
    bench["wall_time_s"] = time.perf_counter() - start
    bench["phases"] = ", ".join(f"{k} {v / 60:.1f} min" for k, v in phases.items())
    bench["table"] = benchmark_table.markdown(bench, tuple(b.recall_columns))
    workdir.mkdir(parents=True, exist_ok=True)
    (workdir / "benchmark.md").write_text(bench["table"])
    (workdir / "benchmark.json").write_text(json.dumps(bench, indent=2))
    return bench


_DASHED = {"--runs-variants": "--runs_variants", "--skip-train": "--skip_train",
           "--no-skip-train": "--noskip_train"}  # fmt: skip


def _normalise_argv(argv):
    """Accept `--skip-train` and `--runs-variants A,B` as well as the absl spellings."""
    out = []
    for arg in argv:
        name, eq, value = arg.partition("=")
        out.append(_DASHED.get(name, name) + eq + value)
    return out


def main() -> None:
    from absl import app, flags, logging
    from ml_collections import config_flags

    config_flag = config_flags.DEFINE_config_file(
        "config", "configs/cross_scene.py", "Benchmark config, optionally :variant.",
        lock_config=True,
    )  # fmt: skip
    workdir = flags.DEFINE_string("workdir", "runs/cross_scene", "Output folder.")
    skip_train = flags.DEFINE_bool("skip_train", False, "Evaluate the runs already trained.")
    runs_variants = flags.DEFINE_list(
        "runs_variants", None, "Extra trained rows: configs/default.py ablations or baselines."
    )

    def _main(argv):
        if len(argv) > 1:
            raise app.UsageError(f"unexpected arguments: {argv[1:]}")
        logging.set_verbosity(logging.ERROR)
        from lcpr_jax.errors import LcprError

        config_file = config_flags.get_config_filename(flags.FLAGS["config"])
        try:
            bench = run_benchmark(
                config_flag.value, workdir.value, config_file, skip_train.value,
                runs_variants.value,
            )  # fmt: skip
        except LcprError as err:
            print(f"error: {err}", file=sys.stderr)
            sys.exit(2)
        print(bench["table"])
        print(f"wrote {Path(workdir.value) / 'benchmark.md'} and benchmark.json")

    sys.argv = _normalise_argv(sys.argv)
    app.run(_main)


if __name__ == "__main__":
    main()
