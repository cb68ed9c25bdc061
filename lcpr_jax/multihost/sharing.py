"""Sharing work between the processes: which is main, each one's rows, local copies, main first."""

from __future__ import annotations

import jax
import numpy as np

from lcpr_jax.multihost.runtime import _client

_BARRIERS = [0]


def is_main() -> bool:
    """True in process 0, the one that writes logs, metrics and results."""
    return jax.process_index() == 0


def local_copy(tree):
    """Host NumPy copies of a pytree of (replicated, possibly global) arrays.

    A replicated global array spans devices of other processes; each process holds the
    whole value in its own shard, which is what inference on local devices needs.
    """

    def one(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return np.asarray(x.addressable_data(0))
        return np.asarray(x)

    return jax.tree.map(one, tree)


def process_rows(n: int) -> tuple[int, int]:
    """This process's contiguous share `[start, stop)` of `n` rows (the last may be short)."""
    count, index = jax.process_count(), jax.process_index()
    per = -(-n // count)
    return min(index * per, n), min((index + 1) * per, n)


def main_first(name: str, fn, timeout_s: int = 6 * 3600):
    """`fn()` in process 0, then in the others once it is done (a barrier named `name`).

    For work that writes shared files, such as generating and caching the data: on a
    shared filesystem the others then find it done; on separate disks each does its own.
    """
    if jax.process_count() == 1:
        return fn()
    client = _client()
    _BARRIERS[0] += 1  # every process calls in the same order: ids match, never reused
    result = fn() if is_main() else None
    client.wait_at_barrier(f"lcpr_jax/{name}/{_BARRIERS[0]}", int(timeout_s * 1000))
    return result if is_main() else fn()
