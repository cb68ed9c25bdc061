"""Paper-size LCPR descriptor throughput: JAX jit vs the PyTorch reference on the same weights.

  python bench/bench_model.py [--config configs/default.py:paper] [--reps 3] [--torch_compile]

Forward (eval mode) at batch 1 and 16, alternating frameworks rep by rep, and one
train-mode forward + backward step of each; prints a table, achieved GFLOP/s
(from XLA's cost analysis) and one JSON line.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lcpr_jax.config_file import load_config  # noqa: E402
from lcpr_jax.models import build_model  # noqa: E402
from lcpr_jax.models.summary import flops_of  # noqa: E402
from lcpr_jax.ops import farthest_point_sample, gather_points, knn_indices  # noqa: E402
from tests.models.helpers import random_inputs, random_variables  # noqa: E402
from tests.models.torch_helpers import t, torch_net  # noqa: E402
from tests.reference import lcpr_torch  # noqa: E402

PRACTICAL_PEAK = "55-66 GFLOP/s (fp32 4096x1024x1024 matmul, NOTES.md)"


def loss_jax(desc):
    # Tuples of 4 frames: (query, positive, negative, negative), margin 0.5.
    d = desc.reshape(-1, 4, desc.shape[-1])
    d_pos = jnp.linalg.norm(d[:, 0] - d[:, 1], axis=-1)
    d_neg = jnp.linalg.norm(d[:, 2:] - d[:, :1], axis=-1)
    return jnp.mean(jax.nn.relu(0.5 + d_pos[:, None] - d_neg))


def loss_torch(desc):
    d = desc.reshape(-1, 4, desc.shape[-1])
    d_pos = torch.linalg.norm(d[:, 0] - d[:, 1], dim=-1)
    d_neg = torch.linalg.norm(d[:, 2:] - d[:, :1], dim=-1)
    return torch.relu(0.5 + d_pos[:, None] - d_neg).mean()


class CachedPointOps:
    """Swaps the reference's Python-loop FPS and kNN for lookups of indices computed once.

    The eager FPS loop (S tiny ops per cloud) dominates the reference's time, while a real
    PyTorch pipeline would call a compiled kernel; this row shows the network alone.
    """

    def __init__(self):
        self.cache, self.saved = {}, None

    def _key(self, name, x, n):
        return (name, tuple(x.shape), n, float(x.double().sum()))

    def __enter__(self):
        fps, knn = lcpr_torch.farthest_point_sample, lcpr_torch.knn
        self.saved = (fps, knn)

        def cached_fps(xyz, num, start=0):
            key = self._key("fps", xyz, num)
            if key not in self.cache:
                self.cache[key] = fps(xyz, num, start)
            return self.cache[key]

        def cached_knn(queries, xyz, k):
            key = self._key("knn", queries, k)
            if key not in self.cache:
                self.cache[key] = knn(queries, xyz, k)
            return self.cache[key]

        lcpr_torch.farthest_point_sample, lcpr_torch.knn = cached_fps, cached_knn
        return self

    def __exit__(self, *exc):
        lcpr_torch.farthest_point_sample, lcpr_torch.knn = self.saved


def point_ops(points, m):
    """The FPS + kNN index work of both point stages alone (lcpr_jax.ops), for the table."""
    xyz, out = points, []
    for num in m.num_centres:
        centre_idx = farthest_point_sample(xyz, num, m.fps_start_index)
        centres = gather_points(xyz, centre_idx)
        out.append(knn_indices(centres, xyz, m.num_neighbours))
        xyz = centres
    return out


def timed(fn, reps):
    best = []
    for _ in range(reps):
        start = time.perf_counter()
        fn()
        best.append(time.perf_counter() - start)
    return min(best)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/default.py:paper")
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--batches", default="1,16")
    parser.add_argument("--train_batch", type=int, default=16)
    parser.add_argument(
        "--torch_compile",
        action="store_true",
        help="add a torch.compile row (its compile took ~100 s here and was not faster)",
    )
    args = parser.parse_args()
    torch.set_num_threads(max(1, torch.get_num_threads()))
    cfg = load_config(args.config, root=ROOT)
    model = build_model(cfg.model)
    batches = [int(b) for b in args.batches.split(",")]
    images, points = random_inputs(cfg, batch=max(batches + [args.train_batch]), seed=0)
    variables = random_variables(model, images[:1], points[:1], seed=0)
    ref = torch_net(cfg.model, variables).eval()
    compiled_ref = None
    if args.torch_compile:
        try:
            # Dynamo would unroll the reference's Python FPS loop (S steps) into one huge
            # graph; the point ops stay eager and the network around them is compiled.
            lcpr_torch.farthest_point_sample = torch.compiler.disable(
                lcpr_torch.farthest_point_sample
            )
            lcpr_torch.knn = torch.compiler.disable(lcpr_torch.knn)
            compiled_ref = torch.compile(ref)
        except Exception as exc:  # noqa: BLE001 - report and go on with eager only
            print(f"torch.compile unavailable: {exc}")

    forward = jax.jit(model.apply)
    rows, result = [], {"config": args.config, "threads_torch": torch.get_num_threads()}
    for b in batches:
        img, pts = images[:b], points[:b]
        lowered = forward.lower(variables, img, pts).compile()
        gflop = flops_of(lowered) / 1e9
        t_img, t_pts = t(img), t(pts)

        def jax_fn(fn=lowered, img=img, pts=pts):
            fn(variables, img, pts).block_until_ready()

        def torch_fn(net=ref, t_img=t_img, t_pts=t_pts):
            with torch.no_grad():
                net(t_img, t_pts)

        jax_fn()
        torch_fn()
        comp_fn = None
        if compiled_ref is not None:
            comp_fn = lambda: torch_fn(compiled_ref)  # noqa: E731, B023 - used in this iteration
            try:
                comp_fn()
                comp_fn()
            except Exception as exc:  # noqa: BLE001
                print(f"torch.compile failed at batch {b}: {type(exc).__name__}: {exc}"[:300])
                comp_fn = None
        times = {"jax": [], "torch": [], "torch_compile": [], "torch_cached_ops": []}
        cached = CachedPointOps()
        for _ in range(args.reps):  # alternate so load drift hits both
            times["jax"].append(timed(jax_fn, 1))
            times["torch"].append(timed(torch_fn, 1))
            if comp_fn is not None:
                times["torch_compile"].append(timed(comp_fn, 1))
            with cached:
                torch_fn()  # fills the index cache (untimed)
                times["torch_cached_ops"].append(timed(torch_fn, 1))
        for name, ts in times.items():
            if not ts:
                continue
            sec = min(ts)
            rows.append((f"forward b{b}", name, sec, b / sec, gflop / sec))
            result[f"{name}_fps_b{b}"] = round(b / sec, 2)
        result["gflop_per_frame"] = round(gflop / b, 3)
        ops = jax.jit(lambda p: point_ops(p, cfg.model))
        jax.block_until_ready(ops(pts))
        sec = timed(lambda p=pts, ops=ops: jax.block_until_ready(ops(p)), args.reps)
        rows.append((f"forward b{b}", "jax FPS+kNN", sec, b / sec, float("nan")))

    # One train-mode forward + backward step of each (gradients of a triplet loss).
    b = args.train_batch
    img, pts = images[:b], points[:b]

    def loss_fn(params):
        desc, _ = model.apply(
            {"params": params, "batch_stats": variables["batch_stats"]},
            img,
            pts,
            train=True,
            mutable=["batch_stats"],
        )
        return loss_jax(desc)

    step = jax.jit(jax.value_and_grad(loss_fn)).lower(variables["params"]).compile()
    train_gflop = flops_of(step) / 1e9
    jax_step = lambda: jax.block_until_ready(step(variables["params"]))  # noqa: E731
    train_ref = torch_net(cfg.model, variables).train()
    t_img, t_pts = t(img), t(pts)

    def torch_step():
        train_ref.zero_grad(set_to_none=True)
        loss_torch(train_ref(t_img, t_pts)).backward()

    jax_step()
    torch_step()
    times = {"jax": [], "torch": []}
    for _ in range(max(1, args.reps - 1)):
        times["jax"].append(timed(jax_step, 1))
        times["torch"].append(timed(torch_step, 1))
    for name, ts in times.items():
        sec = min(ts)
        rows.append((f"train step b{b}", name, sec, b / sec, train_gflop / sec))
        result[f"{name}_train_fps_b{b}"] = round(b / sec, 2)

    print(
        f"\n{args.config}: {jax.devices()[0].device_kind}, torch threads {torch.get_num_threads()}"
    )
    print(f"{'case':<16}{'framework':<15}{'seconds':>9}{'frames/s':>10}{'GFLOP/s':>9}")
    for case, name, sec, fps, gfs in rows:
        print(f"{case:<16}{name:<15}{sec:>9.3f}{fps:>10.2f}{gfs:>9.1f}")
    print(f"GFLOP/s uses XLA's FLOP count for both; practical peak here: {PRACTICAL_PEAK}")
    for b in batches:
        if f"torch_fps_b{b}" in result:
            result[f"jax_over_torch_b{b}"] = round(
                result[f"jax_fps_b{b}"] / result[f"torch_fps_b{b}"], 2
            )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
