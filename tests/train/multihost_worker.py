"""Subprocess entry for the multi-process tests (tests/train/test_multihost.py).

usage:
  multihost_worker.py train PORT NUM_PROCESSES PROCESS_ID WORKDIR CACHE_DIR
      joins the others on 127.0.0.1:PORT and trains the tiny config (train_and_evaluate,
      validation and checkpoints included) on the caches 00 (train) and 01 (validation).
  multihost_worker.py reference WORKDIR CACHE_DIR NUM_PROCESSES [mesh]
      one process: the same steps on the same global batches (the rows of every
      process's TupleBatches, concatenated), on one device, or with `mesh` under the
      shard_map driver over this process's devices (one per process of the pair: start it
      with XLA_FLAGS=--xla_force_host_platform_device_count=NUM_PROCESSES); writes
      WORKDIR/reference.npz (final params and batch_stats, initial params, descriptors of 01).
  multihost_worker.py collectives PORT NUM_PROCESSES PROCESS_ID [stuck|raise]
      a psum over all processes every 0.2 s, printing "step i"; with `stuck`, process 0
      stops issuing collectives after the first (as if blocked in one forever); with
      `raise`, process 1 raises after the first (handled as train.py does). Runs under
      multihost.supervise, as train.py --multihost does.
"""

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from lcpr_jax import multihost  # noqa: E402

HEARTBEAT_S = 4
# The branches of the trained network (env LCPR_MULTIHOST_BRANCHES): the image branch alone
# keeps two processes compiling within the test budget (as tests/train/test_devices.py).
BRANCHES = os.environ.get("LCPR_MULTIHOST_BRANCHES", "image")


def multihost_config(branches=BRANCHES):
    """The tiny config, 3 SGD steps, validation and a checkpoint at the last step.

    SGD, not the tests' usual Adam: Adam's first steps move each weight by about the
    learning rate times the sign of its gradient, so rounding-level gradient differences
    of near-zero gradients would show up as learning-rate-sized parameter differences.
    """
    from tests.train.tiny_data import tiny_config

    config = tiny_config(
        max_steps=3,
        checkpoint_every=0,
        eval_every=0,
        driver="auto",
        optimizer="sgd",
        learning_rate=0.05,
        momentum=0.5,
    )
    config.model.branches = tuple(branches.split(","))
    return config


def _caches(cache_dir, config):
    from lcpr_jax.data.cache import SequenceCache, sequence_cache_dir

    return [
        SequenceCache.open(
            sequence_cache_dir(cache_dir, name, config.data.image_size, config.data.num_points)
        )
        for name in ("00", "01")
    ]


def train(port, num, pid, workdir, cache_dir):
    multihost.initialize(f"127.0.0.1:{port}", num, pid, init_timeout=60, heartbeat_timeout=30)
    multihost.start_watchdog()
    import jax

    from lcpr_jax.train.loop import train_and_evaluate

    assert jax.process_count() == num and jax.device_count() == num, jax.devices()
    config = multihost_config()
    caches = _caches(cache_dir, config)
    try:
        result = train_and_evaluate(config, workdir, train_caches=caches[:1], val_caches=caches[1:])
    except Exception as err:
        multihost.stop_if_peer_lost(err)
        raise
    # As evaluate.py --multihost: every process loads the checkpoint, embeds its share.
    from lcpr_jax.embed import embed_sequence
    from lcpr_jax.models import build_model
    from lcpr_jax.runs.checkpoints import load_variables

    _, variables = load_variables(workdir, "latest")
    desc = embed_sequence(build_model(config.model), variables, caches[1], config.data, 8, False)
    if multihost.is_main():
        np.save(Path(workdir) / "descriptors_01.npy", desc)
    from lcpr_jax.evaluation.run import evaluate

    evaluate(
        config,
        workdir,
        checkpoint="latest",
        protocol="loop",
        sequences=["01"],
        scan_context=False,
        tsne=False,
        progress=False,
        caches={"01": caches[1]},
        out_dir=Path(workdir) / "eval",
    )
    print(f"result {pid} {result['step']} {result['val_max_f1']:.6f}", flush=True)


def reference(workdir, cache_dir, num, mesh=False):
    import jax

    from lcpr_jax.data.tuples import TupleBatches
    from lcpr_jax.models import build_model
    from lcpr_jax.train import state as st
    from lcpr_jax.train.devices import ShardMap, SingleDevice
    from lcpr_jax.train.steps import make_train_step

    config = multihost_config()
    t = config.train
    caches = _caches(cache_dir, config)
    # What each of the `num` processes reads in train_and_evaluate (loop.py).
    per_process = [
        iter(TupleBatches(caches[:1], config.data, t.batch_size // num, seed=config.seed + p))
        for p in range(num)
    ]
    model = build_model(config.model)
    init_key, step_key = jax.random.split(jax.random.PRNGKey(int(config.seed)))
    variables = st.init_variables(model, init_key, config.data.image_size, config.data.num_points)
    train_step = make_train_step(config, st.make_schedule(t, t.max_steps))
    if mesh:
        assert jax.device_count() == num, f"start with {num} host devices: {jax.devices()}"
    driver = ShardMap(train_step) if mesh else SingleDevice(train_step)
    state = driver.put_state(
        st.create_train_state(model, variables, st.make_optimizer(t, t.max_steps))
    )
    for _ in range(t.max_steps):
        parts = [next(it) for it in per_process]
        batch = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        state, _ = driver.step(state, driver.put_batch(batch), step_key)
    from lcpr_jax.embed import embed_sequence

    state = jax.device_get(driver.get_state(state))
    final = {"params": state.params, "batch_stats": state.batch_stats}
    desc = embed_sequence(model, final, caches[1], config.data, 8, False)
    leaves = jax.tree_util.tree_leaves_with_path(jax.device_get(final))
    flat = {jax.tree_util.keystr(path): np.asarray(x) for path, x in leaves}
    initial = jax.tree_util.tree_leaves_with_path({"params": variables["params"]})
    flat.update({"initial" + jax.tree_util.keystr(p): np.asarray(x) for p, x in initial})
    np.savez(Path(workdir) / "reference.npz", descriptors_01=desc, **flat)


def collectives(port, num, pid, mode):
    multihost.supervise()  # as train.py --multihost: the work runs in a child process
    multihost.initialize(
        f"127.0.0.1:{port}", num, pid, init_timeout=60, heartbeat_timeout=HEARTBEAT_S
    )
    multihost.start_watchdog(poll_seconds=0.5)
    import jax
    from jax.sharding import Mesh, NamedSharding
    from jax.sharding import PartitionSpec as P

    mesh = Mesh(np.array(jax.devices()), ("data",))
    total = jax.jit(
        jax.shard_map(
            lambda x: jax.lax.psum(x, "data"), mesh=mesh, in_specs=P("data"), out_specs=P()
        )
    )
    sharding = NamedSharding(mesh, P("data"))
    try:
        for i in range(100000):
            x = jax.make_array_from_process_local_data(sharding, np.full((1,), pid + 1.0))
            value = float(multihost.local_copy(total(x))[0])
            assert value == num * (num + 1) / 2, value
            print(f"step {i}", flush=True)
            if mode == "stuck" and pid == 0:
                time.sleep(3600)  # a collective that never returns (NCCL waits forever)
            if mode == "raise" and pid == 1:
                raise RuntimeError("process 1 raises (a bug in one process)")
            time.sleep(0.2)
    except Exception as err:
        multihost.stop_if_peer_lost(err)
        multihost.exit_if_crashed(err)
        raise


def main(argv):
    mode = argv[1]
    if mode == "train":
        train(argv[2], int(argv[3]), int(argv[4]), argv[5], argv[6])
    elif mode == "reference":
        reference(argv[2], argv[3], int(argv[4]), len(argv) > 5 and argv[5] == "mesh")
    elif mode == "collectives":
        collectives(argv[2], int(argv[3]), int(argv[4]), argv[5] if len(argv) > 5 else "")
    else:
        raise SystemExit(f"unknown mode {mode!r}")


if __name__ == "__main__":
    main(sys.argv)
