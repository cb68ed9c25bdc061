"""Joining the processes: `initialize` (jax.distributed) and the --multihost flags of the CLIs."""

from __future__ import annotations

import os
import sys

import jax

from lcpr_jax.errors import ConfigError
from lcpr_jax.multihost.runtime import _runtime
from lcpr_jax.multihost.supervisor import _JOINED, _SUPERVISOR_ENV, supervise
from lcpr_jax.multihost.watchdog import (
    _HEARTBEAT_TIMEOUT,
    DEFAULT_HEARTBEAT_TIMEOUT,
    start_watchdog,
)

# Seconds a process waits for missing peers at start-up.
DEFAULT_INIT_TIMEOUT = 300


def initialize(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    init_timeout: int = DEFAULT_INIT_TIMEOUT,
    heartbeat_timeout: int = DEFAULT_HEARTBEAT_TIMEOUT,
) -> None:
    """Joins this process to the others (`jax.distributed.initialize`).

    With no arguments JAX detects the cluster (SLURM, Open MPI, Cloud TPU, ...). On CPU,
    cross-process collectives need gloo, which must be chosen before initialising.

    Raises:
      ConfigError when only some of coordinator/num_processes/process_id are given or
      they are out of range.
    """
    given = [coordinator is not None, num_processes is not None, process_id is not None]
    if any(given) and not all(given):
        raise ConfigError(
            f"--coordinator={coordinator} --num_processes={num_processes} "
            f"--process_id={process_id}: give all three, or none to let JAX detect the cluster"
        )
    if all(given) and not 0 <= process_id < num_processes:
        raise ConfigError(
            f"--process_id={process_id}: expected 0 <= process_id < --num_processes={num_processes}"
        )
    # Only the CPU backend reads this; on GPU hosts it is harmless (NCCL does the GPUs).
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    _HEARTBEAT_TIMEOUT[0] = int(heartbeat_timeout)
    jax.distributed.initialize(
        coordinator_address=coordinator,
        num_processes=num_processes,
        process_id=process_id,
        initialization_timeout=int(init_timeout),
        heartbeat_timeout_seconds=int(heartbeat_timeout),
    )
    if os.environ.get(_SUPERVISOR_ENV):
        state = _runtime().global_state  # the ids, without starting a backend yet
        print(f"{_JOINED}{state.process_id} of {state.num_processes}", file=sys.stderr, flush=True)


def define_flags():
    """Defines --multihost, --coordinator, --num_processes, --process_id, --heartbeat_timeout
    and --init_timeout (absl) for train.py and evaluate.py; returns `init_from_flags()`,
    which joins the processes when --multihost is given (and starts the watchdog)."""
    from absl import flags

    multihost = flags.DEFINE_bool(
        "multihost", False, "Join the other processes first (jax.distributed.initialize)."
    )
    coordinator = flags.DEFINE_string(
        "coordinator", None, "--multihost: HOST:PORT of process 0 (default: detected, e.g. SLURM)."
    )
    num_processes = flags.DEFINE_integer("num_processes", None, "--multihost: process count.")
    process_id = flags.DEFINE_integer("process_id", None, "--multihost: this process, 0..N-1.")
    heartbeat = flags.DEFINE_integer(
        "heartbeat_timeout",
        DEFAULT_HEARTBEAT_TIMEOUT,
        "--multihost: seconds before a silent process counts as dead (all then stop).",
    )
    init_timeout = flags.DEFINE_integer(
        "init_timeout", DEFAULT_INIT_TIMEOUT, "--multihost: seconds to wait for all to join."
    )

    def init_from_flags() -> None:
        if not multihost.value:
            if any(f.present for f in (coordinator, num_processes, process_id)):
                raise ConfigError(
                    "--coordinator/--num_processes/--process_id: they need --multihost"
                )
            return
        supervise()
        initialize(
            coordinator.value,
            num_processes.value,
            process_id.value,
            init_timeout=init_timeout.value,
            heartbeat_timeout=heartbeat.value,
        )
        start_watchdog()

    return init_from_flags
