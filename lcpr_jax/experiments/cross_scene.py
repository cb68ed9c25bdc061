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


def _variant_config_named(config, config_file: str, variant: str):
    """variant_config, with an unknown variant one sentence naming the flag."""
    from lcpr_jax.errors import ConfigError

    try:
        return variant_config(config, config_file, variant)
    except ValueError as err:  # get_config's "config variant ...: expected ..."
        raise ConfigError(f"--runs-variants {variant}: {err}") from err


def _all_sequences(config, columns) -> list[str]:
    seqs = [*config.data.train_sequences, *config.data.val_sequences]
    seqs += [s for pair in config.data.get("val_splits", ()) or () for s in pair]
    for col in columns:
        seqs += list(col.sequences)
    return list(dict.fromkeys(str(s) for s in seqs))


def _augmentation(d) -> str:
    if not d.augment:
        return "no augmentation"
    image = [
        ("crop-resize", d.get("augment_crop", 0.0)),
        ("colour jitter", d.augment_color_jitter),
        ("gamma", d.get("augment_gamma", 0.0)),
        ("hue", d.get("augment_hue", 0.0)),
        ("blur", d.get("augment_blur", 0.0)),
        ("noise", d.get("augment_noise", 0.0)),
    ]
    points = [
        ("yaw (deg)", d.augment_yaw_deg),
        ("translation (m)", d.augment_translation_m),
        ("dropout", d.get("augment_point_dropout", 0.0)),
        ("jitter (m)", d.get("augment_point_jitter", 0.0)),
    ]
    say = lambda xs: ", ".join(f"{k} {v:g}" for k, v in xs if v)
    return f"image augmentation {say(image) or 'none'}; point augmentation {say(points) or 'none'}"


def budget_text(config) -> str:
    """The training budget every trained row shares, for the line under the table."""
    t, d = config.train, config.data
    steps = f"{t.max_steps} steps" if t.max_steps else f"{t.num_epochs} epochs"
    mining = d.get("mining", "random")
    if mining == "hard":
        every = t.get("mining_every", 0)
        every = f"every {every} steps" if every else "each epoch"
        mining = f"hard negatives (refreshed {every}, pool {d.hard_negative_pool})"
    val = [*d.val_sequences, *(f"{a}->{b}" for a, b in d.get("val_splits", ()) or ())]
    return (
        f"Budget of every trained row: {steps}, batch {t.batch_size} tuples of "
        f"{2 + d.num_negatives}, {t.optimizer} lr {t.learning_rate:g} ({t.schedule}), "
        f"{t.loss} margin {t.margin:g}, {mining}; {_augmentation(d)}; training sequences "
        f"{', '.join(d.train_sequences)}; best checkpoint by validation max F1 of the fused "
        f"descriptor on {', '.join(val)}."
    )


def _compilation_cache(workdir: Path) -> None:
    """Compiled programs persist in <workdir>/jax_cache (unless JAX_COMPILATION_CACHE_DIR
    says elsewhere): each evaluate() call (one a split town) and each row build the same
    forward passes again, which on a loaded CPU costs minutes a compile."""
    import jax

    if not os.environ.get("JAX_COMPILATION_CACHE_DIR") and not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", str(workdir / "jax_cache"))


def run_benchmark(
    config,
    workdir: str | os.PathLike,
    config_file: str = "configs/cross_scene.py",
    skip_train: bool = False,
    runs_variants=None,
    progress: bool = True,
) -> dict:
    """Generates the data, trains (unless `skip_train`), evaluates, writes the table.

    Runs live in <workdir>/lcpr and <workdir>/<variant>; the loop columns are scored by
    one evaluate() call (<workdir>/eval/loop/), each town of a split column by its own
    (<workdir>/eval/<column number>_<town number>/). Returns the benchmark dict also written
    to benchmark.json.
    """
    from lcpr_jax.data.pipeline import ensure_caches, ensure_synthetic
    from lcpr_jax.evaluation.run import evaluate

    start = time.perf_counter()
    workdir = Path(workdir).absolute()
    _compilation_cache(workdir)
    b = config.benchmark
    columns = benchmark_table.parse_columns(b.columns)
    variants = list(b.runs_variants if runs_variants is None else runs_variants)
    # Before any town is generated or trained, so a misspelt variant costs no run.
    variant_configs = [_variant_config_named(config, config_file, v) for v in variants]
    phases = {}

    t = time.perf_counter()
    sequences = _all_sequences(config, columns)
    if config.data.format == "synthetic":
        ensure_synthetic(config.data, sequences, progress=progress)
    phases["generation"] = time.perf_counter() - t
    t = time.perf_counter()
    ensure_caches(config.data, sequences, progress=progress)
    phases["caches"] = time.perf_counter() - t

    t = time.perf_counter()
    run_dirs = [workdir / v for v in variants]
    if not skip_train:
        from lcpr_jax.train.loop import train_and_evaluate

        train_and_evaluate(config, workdir / LCPR_DIR)
        for variant_cfg, run_dir in zip(variant_configs, run_dirs, strict=True):
            train_and_evaluate(variant_cfg, run_dir)
    phases["train"] = time.perf_counter() - t

    t = time.perf_counter()
    # Each row's whitening is fitted once (embedding its 2100 training frames), not by each
    # of the evaluate() calls below.
    whitenings: dict = {}

    def score(protocol, seqs, out):
        return evaluate(
            config,
            workdir / LCPR_DIR,
            checkpoint="best",
            protocol=protocol,
            sequences=list(seqs),
            runs=[str(r) for r in run_dirs],
            progress=progress,
            out_dir=workdir / "eval" / out,
            whitenings=whitenings,
        )

    results: dict[str, list] = {}
    whitening_powers: dict = {}
    loop_cols = [c for c in columns if c.protocol == "loop"]
    if loop_cols:
        res = score("loop", [s for c in loop_cols for s in c.sequences], "loop")
        for c in loop_cols:
            results[c.name] = [res] * len(c.towns)
        # Every call whitens with the fits of the first (`whitenings`): one power a row.
        whitening_powers = res.get("whitening_powers", {})
    for i, c in enumerate(columns):
        if c.protocol == "split":
            results[c.name] = [score("split", town, f"{i}_{k}") for k, town in enumerate(c.towns)]
            whitening_powers = whitening_powers or results[c.name][0].get("whitening_powers", {})
    phases["eval"] = time.perf_counter() - t

    bench = benchmark_table.merge(columns, results)
    bench["recall_columns"] = list(b.recall_columns)
    bench["variant"] = str(config.get("variant", ""))
    bench["budget"] = budget_text(config)
    bench["whitening_powers"] = {"": whitening_powers} if whitening_powers else {}
    first = next(iter(results.values()))[0] if results else {}
    bench["descriptor_branches"] = first.get("descriptor_branches", [])  # eval.branches
    bench["wall_time_s"] = time.perf_counter() - start
    bench["phases_s"] = phases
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

    from lcpr_jax.command_line import define_config_file, parse_flags, refuse_arguments

    sys.argv = _normalise_argv(sys.argv)  # before the config flag, which reads sys.argv
    config_flag = define_config_file(
        "configs/cross_scene.py", "Benchmark config, optionally :variant.", lock_config=True
    )
    workdir = flags.DEFINE_string("workdir", "runs/cross_scene", "Output folder.")
    skip_train = flags.DEFINE_bool("skip_train", False, "Evaluate the runs already trained.")
    runs_variants = flags.DEFINE_list(
        "runs_variants", None, "Extra trained rows: configs/default.py ablations or baselines."
    )

    def _main(argv):
        refuse_arguments(argv)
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

    app.run(_main, flags_parser=parse_flags)  # a bad --config: one sentence, exit 2


if __name__ == "__main__":
    main()
