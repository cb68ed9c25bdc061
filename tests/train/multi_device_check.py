"""Run in a subprocess with 2 host devices: single vs pmap vs shard_map train steps.

usage: multi_device_check.py [BRANCHES [LOSS]]. Prints one JSON line: max |param| and
|batch_stats| differences after two steps, and the error for a batch that does not divide
by the device count.
"""

import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from lcpr_jax.errors import ConfigError  # noqa: E402
from lcpr_jax.models import build_model  # noqa: E402
from lcpr_jax.train import devices, state, steps  # noqa: E402
from tests.train.tiny_data import tiny_config  # noqa: E402


def max_diff(a, b):
    leaves = jax.tree.leaves(
        jax.tree.map(lambda x, y: np.abs(np.asarray(x) - np.asarray(y)).max(), a, b)
    )
    return float(max(leaves)) if leaves else 0.0


def main(branches: str, loss: str):
    assert jax.device_count() == 2, jax.devices()
    config = tiny_config(optimizer="sgd", learning_rate=0.05, momentum=0.5, weight_decay=5e-4)
    config.model.branches = tuple(branches.split(","))
    config.train.loss = loss
    model = build_model(config.model)
    variables = state.init_variables(
        model, jax.random.PRNGKey(0), config.data.image_size, config.data.num_points
    )
    schedule = state.make_schedule(config.train, 10)
    tx = state.make_optimizer(config.train, 10)
    train_step = steps.make_train_step(config, schedule)
    rng = np.random.default_rng(0)
    b, t = config.train.batch_size, 2 + config.data.num_negatives
    h, w = config.data.image_size
    batches = [
        {
            "images": rng.normal(size=(b, t, h, w, 3)).astype(np.float32),
            "points": rng.normal(0, 0.2, size=(b, t, config.data.num_points, 3)).astype(np.float32),
        }
        for _ in range(2)
    ]
    if loss == "batch_hard":
        # Positions that make some in-batch frames positives, some neither, some negatives:
        # every device must gather the other devices' positions with their descriptors.
        for batch in batches:
            batch["positions"] = rng.uniform(0, 120, size=(b, t, 3)).astype(np.float32)
            batch["positions"][:, 1] = batch["positions"][:, 0] + 1.0
            batch["groups"] = np.zeros((b, t), np.int32)
    key = jax.random.PRNGKey(1)
    results, times = {}, {}
    for kind in ("single", "pmap", "shard_map"):
        start = time.perf_counter()
        driver = devices.make_driver(train_step, kind, b)
        s = driver.put_state(state.create_train_state(model, variables, tx))
        for batch in batches:
            s, metrics = driver.step(s, driver.put_batch(batch), key)
        host = driver.get_state(s)
        results[kind] = (
            jax.device_get(host.params),
            jax.device_get(host.batch_stats),
            jax.device_get(metrics),
        )
        times[kind] = time.perf_counter() - start
    ref = results["single"]
    out = {"times": times, "moved": max_diff(ref[0], variables["params"])}
    for kind in ("pmap", "shard_map"):
        out[kind] = {
            "params": max_diff(ref[0], results[kind][0]),
            "batch_stats": max_diff(ref[1], results[kind][1]),
            "loss": abs(float(ref[2]["loss"]) - float(results[kind][2]["loss"])),
        }
    try:
        devices.make_driver(train_step, "shard_map", 3)
        out["error"] = None
    except ConfigError as err:
        out["error"] = str(err)
    print(json.dumps(out))


if __name__ == "__main__":
    main(
        sys.argv[1] if len(sys.argv) > 1 else "image,points,fusion",
        sys.argv[2] if len(sys.argv) > 2 else "lazy_triplet",
    )
