"""Several JAX processes (multi-host): joining them, sharing work, and stopping them cleanly.

One process per host (or per GPU); `jax.distributed.initialize` joins them into one
global device list, over which the shard_map driver builds its mesh. One module per job:
`init` (joining, the --multihost flags), `sharing` (main process, each one's rows, local
copies, main first), `watchdog` (a lost peer stops everyone with one sentence),
`supervisor` (the parent process that words the runtime's fatal report), `runtime`
(the one door to JAX's private client). Training and evaluation both use it.
"""

from lcpr_jax.multihost.init import DEFAULT_INIT_TIMEOUT, define_flags, initialize
from lcpr_jax.multihost.sharing import is_main, local_copy, main_first, process_rows
from lcpr_jax.multihost.supervisor import supervise
from lcpr_jax.multihost.watchdog import (
    DEFAULT_HEARTBEAT_TIMEOUT,
    LOST_PEER_EXIT,
    exit_if_crashed,
    exit_on_error,
    start_watchdog,
    stop_if_peer_lost,
)

__all__ = [
    "DEFAULT_HEARTBEAT_TIMEOUT",
    "DEFAULT_INIT_TIMEOUT",
    "LOST_PEER_EXIT",
    "define_flags",
    "exit_if_crashed",
    "exit_on_error",
    "initialize",
    "is_main",
    "local_copy",
    "main_first",
    "process_rows",
    "start_watchdog",
    "stop_if_peer_lost",
    "supervise",
]
