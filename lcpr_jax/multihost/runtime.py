"""The one door to JAX's private distributed runtime (its client: key-value store, barriers)."""

from __future__ import annotations


def _runtime():
    """JAX's private `jax._src.distributed` module, the one door to private API here.

    jax 0.10.2 has no public handle on what this module needs, the coordinator's
    key-value store and named barriers (the watchdog, `main_first`): `jax.distributed`
    offers initialize/is_initialized/shutdown only, `multihost_utils.sync_global_devices`
    is a collective (it hangs on a dead peer under NCCL), and `multihost_utils.live_devices`
    is marked unstable and uses this same private client. Checked against jax 0.10.2;
    revisit when JAX exposes the client.
    """
    from jax._src import distributed as runtime

    return runtime


def _client():
    """The distributed runtime client of this process (`_runtime`)."""
    return _runtime().global_state.client
