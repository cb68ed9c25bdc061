"""Evaluate LCPR: `python evaluate.py --workdir DIR [--checkpoint best|latest|none|PATH]
[--protocol loop|split] [--sequences 02 05] [--runs DIR1 DIR2] [--no-scan-context] [--tsne]`.

The config comes from DIR/config.json (the trained run); a --config on the command line
supplies the eval section (or everything when DIR has no config.json, e.g. --checkpoint none);
a config file named with --config also supplies the data section (another dataset, e.g.
configs/usvinland.py), keeping the trained run's input sizes. The model is the run's but for
--config.model.branch_weighting (equal | learned), which no parameter depends on.
--config.eval.branches=points,fusion scores the checkpoint with the descriptor of those
branches alone (the detector and the export then describe with it too). --out DIR2 writes
there instead.
With --multihost (and --coordinator/--num_processes/--process_id, as train.py) the processes
share the frames to embed; process 0 writes the results.
Writes DIR/eval/results.json, results.md (printed), pr_<seq>.png and optionally tsne_<seq>.png.
"""

import sys
from pathlib import Path

from absl import app, flags, logging

from lcpr_jax import multihost
from lcpr_jax.command_line import define_config_file, parse_flags, refuse_arguments

_CONFIG = define_config_file(
    "configs/default.py", "Config file, optionally with :variant.", lock_config=True
)
_WORKDIR = flags.DEFINE_string("workdir", "runs/demo", "Training workdir; results go to DIR/eval.")
_CHECKPOINT = flags.DEFINE_string(
    "checkpoint", "best", "best | latest | none (random init, the untrained row) | step folder."
)
_PROTOCOL = flags.DEFINE_enum("protocol", None, ["loop", "split"], "Default: config.eval.")
_SEQUENCES = flags.DEFINE_list(
    "sequences", None, "Loop: sequences to evaluate; split: database first, then queries."
)
_RUNS = flags.DEFINE_list(
    "runs", [], "More trained workdirs, one table row each (ablations); DIR@latest: its latest."
)
_SCAN_CONTEXT = flags.DEFINE_bool("scan_context", None, "Scan Context row (config.eval default).")
_OUT = flags.DEFINE_string("out", "", "Results folder (default: WORKDIR/eval).")
_TSNE = flags.DEFINE_bool("tsne", None, "t-SNE plot of the descriptors (needs scikit-learn).")
_INIT_PROCESSES = multihost.define_flags()


def _normalise_argv(argv):
    """Accept `--sequences 02 05`, `--runs A B` and `--no-scan-context` as well as absl forms."""
    out, i = [], 0
    while i < len(argv):
        arg = argv[i].replace("--no-scan-context", "--noscan_context")
        arg = arg.replace("--scan-context", "--scan_context").replace("--no-tsne", "--notsne")
        if arg in ("--sequences", "--runs"):
            values = []
            while i + 1 < len(argv) and not argv[i + 1].startswith("--"):
                values.append(argv[i + 1])
                i += 1
            arg = f"{arg}={','.join(values)}"
        out.append(arg)
        i += 1
    return out


def main(argv):
    refuse_arguments(argv)
    logging.set_verbosity(logging.ERROR)  # keep JAX and Orbax notes out of the report
    from lcpr_jax.errors import LcprError, writable_dir
    from lcpr_jax.evaluation.plan import (
        EVALUATION_MODEL_KEYS,
        model_keys_given,
        overrides_given,
        resolve_config,
    )
    from lcpr_jax.evaluation.run import evaluate
    from lcpr_jax.runs.config_store import CONFIG_FILE

    try:
        _INIT_PROCESSES()
        args = sys.argv[1:]
        # A config file (not only --config.K=V overrides) names the data to evaluate on.
        file_given = any(a == "--config" or a.startswith("--config=") for a in args)
        model_keys, ignored = model_keys_given(args)
        if ignored and (Path(_WORKDIR.value) / CONFIG_FILE).is_file():
            print(
                f"note: {', '.join(ignored)} ignored: the network and its inputs are the "
                f"trained run's (only model.{', model.'.join(EVALUATION_MODEL_KEYS)} may be "
                "chosen at evaluation)",
                file=sys.stderr,
            )
        config = resolve_config(
            _CONFIG.value, Path(_WORKDIR.value), file_given, overrides_given(args), model_keys
        )
        if multihost.is_main():  # the process that writes the results, before evaluating
            out = Path(_OUT.value) if _OUT.value else Path(_WORKDIR.value) / "eval"
            writable_dir(out, "--out" if _OUT.value else "results folder", create=False)
        results = evaluate(
            config,
            _WORKDIR.value,
            checkpoint=_CHECKPOINT.value,
            protocol=_PROTOCOL.value,
            sequences=_SEQUENCES.value,
            runs=_RUNS.value,
            scan_context=_SCAN_CONTEXT.value,
            tsne=_TSNE.value,
            out_dir=_OUT.value or None,
        )
    except LcprError as err:
        print(f"error: {err}", file=sys.stderr)
        multihost.exit_on_error(err)
    except Exception as err:
        multihost.stop_if_peer_lost(err)  # a collective whose peer died: one sentence
        multihost.exit_if_crashed(err)  # several processes: without the shutdown wait
        raise
    if not multihost.is_main():
        return
    print(results["table"])
    out = _OUT.value or Path(_WORKDIR.value) / "eval"
    print(f"wrote {out}: results.json, results.md, figures")


if __name__ == "__main__":
    sys.argv = _normalise_argv(sys.argv)
    app.run(main, flags_parser=parse_flags)
