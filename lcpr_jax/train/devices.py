"""Device drivers running the same pure step on one device, under pmap, or under shard_map.

Every driver takes the global batch as host arrays (`[B, ...]` per process) and
returns metrics as host floats; the state it holds is a device pytree.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from lcpr_jax.errors import ConfigError

DRIVERS = ("auto", "single", "pmap", "shard_map")
AXIS = "data"


def _copy(tree):
    """Fresh buffers: the steps donate their state, which must not delete the caller's arrays."""
    return jax.tree.map(lambda x: jnp.array(x, copy=True), tree)


class SingleDevice:
    """One device, `jax.jit` with the state donated."""

    name = "single"
    num_devices = 1

    def __init__(self, train_step):
        self._step = jax.jit(train_step, donate_argnums=0)

    def put_state(self, state):
        return _copy(state)

    def get_state(self, state):
        return state

    def put_batch(self, batch: dict):
        return jax.device_put(batch)

    def step(self, state, batch, rng):
        return self._step(state, batch, rng)


class Pmap:
    """`jax.pmap` over the local devices; the state is stacked along a leading device axis."""

    name = "pmap"

    def __init__(self, train_step, devices=None):
        self.devices = list(devices or jax.local_devices())
        self.num_devices = len(self.devices)
        step = functools.partial(train_step, axis_name=AXIS)
        self._step = jax.pmap(
            step, axis_name=AXIS, in_axes=(0, 0, None), devices=self.devices, donate_argnums=0
        )

    def put_state(self, state):
        n = self.num_devices
        return jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), state)

    def get_state(self, state):
        return jax.tree.map(lambda x: x[0], state)

    def put_batch(self, batch: dict):
        n = self.num_devices
        return {k: np.reshape(v, (n, v.shape[0] // n) + v.shape[1:]) for k, v in batch.items()}

    def step(self, state, batch, rng):
        state, metrics = self._step(state, batch, rng)
        return state, jax.tree.map(lambda x: x[0], metrics)


class ShardMap:
    """`jax.shard_map` over a 1-D mesh "data" of all devices (all processes, for multi-host).

    The global batch is assembled from each process's rows with
    `jax.make_array_from_process_local_data`; the state is replicated.
    """

    name = "shard_map"

    def __init__(self, train_step, devices=None):
        self.devices = list(devices or jax.devices())
        self.num_devices = len(self.devices)
        # Auto axes: an explicit-axes mesh (jax.make_mesh's default) rejects unsharded inputs.
        self.mesh = Mesh(np.array(self.devices), (AXIS,))
        self._replicated = NamedSharding(self.mesh, P())
        self._sharded = NamedSharding(self.mesh, P(AXIS))
        step = jax.shard_map(
            functools.partial(train_step, axis_name=AXIS),
            mesh=self.mesh,
            in_specs=(P(), P(AXIS), P()),
            out_specs=(P(), P()),
            # With varying-axis checks, autodiff of replicated params already psums the
            # gradient (the transpose of the implicit broadcast), and the step's own pmean
            # would then average a sum: n times the pmap gradient. Unchecked, shard_map
            # differentiates per device exactly like pmap and the step's pmean is right.
            check_vma=False,
        )
        self._step = jax.jit(step, donate_argnums=0)

    def put_state(self, state):
        if jax.process_count() > 1:
            # Every process holds the same host values; a device array of one process
            # cannot be put onto devices of others.
            return jax.device_put(jax.tree.map(np.asarray, state), self._replicated)
        return jax.device_put(_copy(state), self._replicated)

    def get_state(self, state):
        return state

    def put_batch(self, batch: dict):
        return {
            k: jax.make_array_from_process_local_data(self._sharded, np.asarray(v))
            for k, v in batch.items()
        }

    def step(self, state, batch, rng):
        return self._step(state, batch, jax.device_put(rng, self._replicated))


def driver_kind(kind: str, batch_size: int) -> str:
    """The driver `train.driver` names ("auto": shard_map when several devices exist),
    after checking it against the processes and devices (ConfigError naming the value).

    Raises ConfigError when the global `batch_size` does not divide by the device count.
    """
    if kind not in DRIVERS:
        raise ConfigError(f"train.driver={kind!r}: expected one of {list(DRIVERS)}")
    if kind == "auto":
        kind = "single" if jax.device_count() == 1 else "shard_map"
    if kind != "shard_map" and jax.process_count() > 1:
        # single/pmap see this process's devices only: the processes would train apart.
        raise ConfigError(
            f"train.driver={kind!r} with {jax.process_count()} processes: only 'shard_map' "
            "(or 'auto') spans the devices of every process"
        )
    if kind == "single":
        return kind
    count = jax.local_device_count() if kind == "pmap" else jax.device_count()
    if batch_size % count:
        raise ConfigError(
            f"train.batch_size={batch_size} does not divide by the {count} devices "
            f"({kind} splits the batch evenly); choose a multiple of {count}"
        )
    return kind


def make_driver(train_step, kind: str, batch_size: int):
    """The driver for `train.driver` (`driver_kind`) running `train_step`."""
    kind = driver_kind(kind, batch_size)
    if kind == "single":
        return SingleDevice(train_step)
    return Pmap(train_step) if kind == "pmap" else ShardMap(train_step)
