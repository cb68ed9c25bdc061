"""Train LCPR: `python train.py --config configs/default.py[:variant] --workdir DIR [--config.K=V]`.

With no --config it trains the demo default on the synthetic world, generating and
caching that world on first use. Started again with the same command, it resumes.
Several processes (hosts): the same command on each with `--multihost --coordinator
HOST0:PORT --num_processes N --process_id I` (under SLURM, `--multihost` alone).
"""

import sys

from absl import app, flags, logging

from lcpr_jax import multihost
from lcpr_jax.command_line import define_config_file, parse_flags, refuse_arguments

_CONFIG = define_config_file(
    "configs/default.py", "Config file, optionally with :variant.", lock_config=True
)
_WORKDIR = flags.DEFINE_string("workdir", "runs/demo", "Output folder; an existing run resumes.")
_INIT_PROCESSES = multihost.define_flags()


def main(argv):
    refuse_arguments(argv)
    if not flags.FLAGS["verbosity"].present:
        logging.set_verbosity(logging.WARNING)  # Orbax logs every save at INFO
    from lcpr_jax.errors import LcprError, writable_dir
    from lcpr_jax.train.loop import train_and_evaluate

    try:
        _INIT_PROCESSES()
        # Before any data is generated or cached; made by training once the config passes.
        writable_dir(_WORKDIR.value, "--workdir", create=False)
        result = train_and_evaluate(_CONFIG.value, _WORKDIR.value)
    except LcprError as err:
        print(f"error: {err}", file=sys.stderr)
        multihost.exit_on_error(err)
    except Exception as err:
        multihost.stop_if_peer_lost(err)  # a collective whose peer died: one sentence
        multihost.exit_if_crashed(err)  # several processes: without the shutdown wait
        raise
    if multihost.is_main():
        print(
            f"done: step {result['step']}, best validation max F1 {result['best_max_f1']:.4f}, "
            f"workdir {_WORKDIR.value}"
        )


if __name__ == "__main__":
    app.run(main, flags_parser=parse_flags)
