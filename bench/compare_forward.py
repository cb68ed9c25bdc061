"""The paper-size eval forward of two or more checkouts, alternated in one process.

  python bench/compare_forward.py /work/main /work/wt-speed [--batch 1] [--rounds 30]
      [--train]

`--train`: the training step instead (value_and_grad of bench_model's triplet loss in train
mode, then an Adam update; run it under `scripts/with_jemalloc.sh`, batch 16 as
bench_model's row); the difference printed is then the largest one of the gradients,
relative to the largest gradient entry.

Each checkout's `lcpr_jax` is imported in turn (the modules of the previous one are dropped
from `sys.modules` first; the compiled forwards keep their own code), compiled for the same
seeded inputs and variables, and called round by round in turn, so a shared machine's load
falls on all of them alike. Prints the largest descriptor difference to the first checkout,
then per checkout the median and minimum wall time and the minimum CPU time of the process
(all threads) a call: the steadier figure under load.
"""

import argparse
import os
import sys
import time

import numpy as np
from bench_args import count

_PACKAGES = ("lcpr_jax", "configs", "tests")


def compile_forward(root: str, batch: int, train: bool = False):
    """(compiled forward, variables, images, points) of the checkout at `root`."""
    import jax

    for name in [m for m in sys.modules if m.split(".")[0] in _PACKAGES]:
        del sys.modules[name]
    sys.path.insert(0, root)
    try:
        from lcpr_jax.config_file import load_config
        from lcpr_jax.models import build_model
        from tests.models.helpers import random_inputs, random_variables

        cfg = load_config("configs/default.py:paper", root=root)
        model = build_model(cfg.model)
        images, points = random_inputs(cfg, batch, seed=0)
        variables = random_variables(model, images[:1], points[:1], seed=0)
    finally:
        sys.path.remove(root)
    if train:
        return _train_step(model, variables, images, points)
    compiled = (
        jax.jit(lambda v, i, p: model.apply(v, i, p, train=False))
        .lower(variables, images, points)
        .compile()
    )
    return compiled, variables, images, points


def _train_step(model, variables, images, points):
    """(compiled step, its state, images, points): bench_model's training step."""
    import jax
    import jax.numpy as jnp
    import optax

    def loss_of(desc):  # bench_model.loss_jax: tuples of 4 frames, margin 0.5
        d = desc.reshape(-1, 4, desc.shape[-1])
        d_pos = jnp.linalg.norm(d[:, 0] - d[:, 1], axis=-1)
        d_neg = jnp.linalg.norm(d[:, 2:] - d[:, :1], axis=-1)
        return jnp.mean(jax.nn.relu(0.5 + d_pos[:, None] - d_neg))

    tx = optax.adam(1e-4)

    def step(state, images, points):
        params, opt_state, batch_stats = state

        def loss_fn(p):
            variables = {"params": p, "batch_stats": batch_stats}
            desc, new = model.apply(variables, images, points, train=True, mutable=["batch_stats"])
            return loss_of(desc), new["batch_stats"]

        (_, stats), grads = jax.value_and_grad(loss_fn, has_aux=True)(params)
        updates, opt_state = tx.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, stats

    state = (variables["params"], tx.init(variables["params"]), variables["batch_stats"])
    compiled = jax.jit(step).lower(state, images, points).compile()
    return compiled, state, images, points


def _first_leaves(out):
    """The gradient of a step (Adam's first moment after one step, 0.1 g), flattened and
    divided by its largest entry: Adam's update lr * g / |g| turns rounding in a gradient
    entry near 0 into a difference of up to 2 lr, so updated params are not compared."""
    import jax
    import jax.numpy as jnp

    g = jnp.concatenate([leaf.ravel() for leaf in jax.tree.leaves(out[1][0].mu)])
    return g / jnp.abs(g).max()


def main():
    import jax

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="+", help="checkouts with lcpr_jax/, configs/, tests/")
    parser.add_argument("--batch", type=count, default=1)
    parser.add_argument("--rounds", type=count, default=30)
    parser.add_argument("--train", action="store_true", help="time the training step")
    args = parser.parse_args()
    roots = [os.path.abspath(r) for r in args.roots]
    for root in roots:  # each is imported as the package: a wrong folder was a ModuleNotFoundError
        missing = [d for d in ("lcpr_jax", "configs", "tests") if not os.path.isdir(f"{root}/{d}")]
        if missing:
            parser.error(f"{root}: no {', '.join(missing)} folder; expected a checkout of lcpr-jax")
    fns = {root: compile_forward(root, args.batch, args.train) for root in roots}
    flat = _first_leaves if args.train else (lambda out: out)
    outs = {root: np.asarray(flat(c(v, i, p))) for root, (c, v, i, p) in fns.items()}
    for root in roots[1:]:
        diff = float(np.abs(outs[root] - outs[roots[0]]).max())
        what = "relative gradient" if args.train else "descriptor"
        print(f"{root}: largest {what} difference to {roots[0]}: {diff:.2e}")
    wall = {root: [] for root in roots}
    cpu = {root: [] for root in roots}
    for _ in range(args.rounds):
        for root, (c, v, i, p) in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            jax.block_until_ready(c(v, i, p))
            wall[root].append(time.perf_counter() - t0)
            cpu[root].append(time.process_time() - c0)
    what = "training step" if args.train else "eval forward"
    print(f"paper-size {what}, batch {args.batch}, {args.rounds} alternated rounds")
    print("| checkout | median ms | min ms | min CPU ms |")
    print("|---|---:|---:|---:|")
    for root in roots:
        print(
            f"| {root} | {1e3 * np.median(wall[root]):.1f} | {1e3 * min(wall[root]):.1f} "
            f"| {1e3 * min(cpu[root]):.1f} |"
        )
    print(f"load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
