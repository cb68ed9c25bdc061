"""The paper-size eval forward of two or more checkouts, alternated in one process.

  python bench/compare_forward.py /work/main /work/wt-speed [--batch 1] [--rounds 30]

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

_PACKAGES = ("lcpr_jax", "configs", "tests")


def compile_forward(root: str, batch: int):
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
    compiled = (
        jax.jit(lambda v, i, p: model.apply(v, i, p, train=False))
        .lower(variables, images, points)
        .compile()
    )
    return compiled, variables, images, points


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="+", help="checkouts with lcpr_jax/, configs/, tests/")
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=30)
    args = parser.parse_args()
    roots = [os.path.abspath(r) for r in args.roots]
    fns = {root: compile_forward(root, args.batch) for root in roots}
    outs = {root: np.asarray(c(v, i, p)) for root, (c, v, i, p) in fns.items()}
    for root in roots[1:]:
        diff = float(np.abs(outs[root] - outs[roots[0]]).max())
        print(f"{root}: largest descriptor difference to {roots[0]}: {diff:.2e}")
    wall = {root: [] for root in roots}
    cpu = {root: [] for root in roots}
    for _ in range(args.rounds):
        for root, (c, v, i, p) in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            c(v, i, p).block_until_ready()
            wall[root].append(time.perf_counter() - t0)
            cpu[root].append(time.process_time() - c0)
    print(f"paper-size eval forward, batch {args.batch}, {args.rounds} alternated rounds")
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
