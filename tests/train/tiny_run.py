"""Subprocess entry for the resume test: trains the tiny config on caches in CACHE_DIR.

usage: tiny_run.py WORKDIR CACHE_DIR [KILL_AT_STEP | nan:STEP]
With TINY_RUN_MINING=hard in the environment it trains `hard_mining_config()` instead.
With KILL_AT_STEP the process SIGKILLs itself right after logging that step, i.e.
after some checkpoints and before others, as an outside kill would. With nan:STEP
the batch of that step holds NaN points (the same compiled step, a non-finite loss).
"""

import os
import signal
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from lcpr_jax.data.cache import SequenceCache, sequence_cache_dir  # noqa: E402
from lcpr_jax.train import metrics_log  # noqa: E402
from lcpr_jax.train.loop import train_and_evaluate  # noqa: E402
from tests.train.tiny_data import hard_mining_config, resume_config  # noqa: E402


def main():
    workdir, cache_dir = sys.argv[1], sys.argv[2]
    hard = os.environ.get("TINY_RUN_MINING") == "hard"
    config = hard_mining_config() if hard else resume_config()
    if len(sys.argv) > 3 and sys.argv[3].startswith("nan:"):
        from lcpr_jax.data import tuples

        nan_at = int(sys.argv[3][4:])
        make_batch = tuples.TupleBatches.make_batch

        def poisoned(self, epoch, batch):
            out = make_batch(self, epoch, batch)
            if epoch * len(self) + batch + 1 == nan_at:
                out["points"][:] = np.nan
            return out

        tuples.TupleBatches.make_batch = poisoned
    elif len(sys.argv) > 3:
        kill_at = int(sys.argv[3])
        write = metrics_log.MetricsLog.write

        def write_then_die(self, step, values):
            write(self, step, values)
            if step == kill_at and "loss" in values:
                os.kill(os.getpid(), signal.SIGKILL)

        metrics_log.MetricsLog.write = write_then_die
    caches = [
        SequenceCache.open(
            sequence_cache_dir(cache_dir, name, config.data.image_size, config.data.num_points)
        )
        for name in ("00", "01")
    ]
    train_and_evaluate(config, workdir, train_caches=caches[:1], val_caches=caches[1:])


if __name__ == "__main__":
    main()
