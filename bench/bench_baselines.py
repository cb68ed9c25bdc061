"""Inference speed (frames/s) of every baseline and of LCPR, same inputs, same run.

    .venv/bin/python bench/bench_baselines.py [--size default|tiny|paper] [--batch 8] [--rounds 3]

Each model is the config variant `<size>+<baseline>` of configs/default.py (LCPR: `<size>`),
jitted in eval mode on random standardised images and LiDAR-like points of that size
(overlap_transformer: plus their range images, which the cache holds precomputed).
Models are timed round-robin (alternated, so machine load drifts hit all alike); the
median and the fastest round are reported. Prints a table and one JSON line.
"""

import argparse
import json
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from bench_args import count

from lcpr_jax.config_file import load_module
from lcpr_jax.models import build_model

REPO = Path(__file__).resolve().parents[1]


def make_inputs(config, batch: int, seed: int = 0):
    """Random (images `[B, H, W, 3]`, points `[B, N, 3]` / point_scale) of config.data's size."""
    rng = np.random.default_rng(seed)
    h, w = config.data.image_size
    n = config.data.num_points
    images = rng.normal(size=(batch, h, w, 3)).astype(np.float32)
    r = rng.uniform(2.0, 50.0, (batch, n))
    yaw = rng.uniform(-np.pi, np.pi, (batch, n))
    z = rng.uniform(-2.0, 2.0, (batch, n))
    points = np.stack([r * np.cos(yaw), r * np.sin(yaw), z], -1) / config.data.point_scale
    return jnp.asarray(images), jnp.asarray(points.astype(np.float32))


def range_images(config, points) -> dict:
    """{"range_images": ...} for a model whose recipe reads them (overlap_transformer): in
    training and evaluation they come precomputed from the cache, so the timed forward
    excludes the projection, as there. {} otherwise."""
    from lcpr_jax.data.range_cache import range_image_params
    from lcpr_jax.ops.range_image import project_batch

    params = range_image_params(config.data)
    if params is None:
        return {}
    scans = np.asarray(points) * config.data.point_scale
    return {"range_images": jnp.asarray(project_batch(scans, **params))}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="default", choices=["default", "tiny", "paper"])
    parser.add_argument("--batch", type=count, default=8)
    parser.add_argument("--rounds", type=count, default=3)
    parser.add_argument("--models", default="", help="comma-separated subset, e.g. lcpr,netvlad")
    args = parser.parse_args()

    cfg = load_module(REPO / "configs" / "default.py")
    size = "" if args.size == "default" else args.size
    names = ["lcpr", *cfg.BASELINES]
    if args.models:
        names = [n for n in names if n in args.models.split(",")]
    runners, compile_s, num_params = {}, {}, {}
    images = points = None
    for name in names:
        variant = "+".join(p for p in (size, "" if name == "lcpr" else name) if p)
        config = cfg.get_config(variant)
        if images is None:
            images, points = make_inputs(config, args.batch)
        model = build_model(config.model)
        # Weights' values do not change the speed; rbg initialisers compile ~3x faster on CPU.
        key = jax.random.key(0, impl="unsafe_rbg")
        variables = jax.jit(lambda k, i, p, m=model: m.init(k, i, p, train=False))(
            key, images, points
        )
        extra = range_images(config, points)
        apply = jax.jit(lambda v, i, p, e, m=model: m.apply(v, i, p, train=False, **e))
        start = time.perf_counter()
        apply(variables, images, points, extra).block_until_ready()
        compile_s[name] = time.perf_counter() - start
        num_params[name] = int(sum(x.size for x in jax.tree.leaves(variables["params"])))
        runners[name] = lambda a=apply, v=variables, i=images, p=points, e=extra: a(
            v, i, p, e
        ).block_until_ready()

    times = {name: [] for name in names}
    for _ in range(args.rounds):
        for name in names:
            start = time.perf_counter()
            runners[name]()
            times[name].append(time.perf_counter() - start)

    fps = {n: round(args.batch / statistics.median(t), 2) for n, t in times.items()}
    # The fastest round: what the machine gives with the least interference from others.
    best = {n: round(args.batch / min(t), 2) for n, t in times.items()}
    header = f"{'model':20s} {'frames/s':>9s} {'best':>8s} {'ms/frame':>9s} {'params':>10s}"
    print(header + f" {'first call s':>12s}")
    for n in names:
        print(
            f"{n:20s} {fps[n]:9.2f} {best[n]:8.2f} {1000 / fps[n]:9.1f} {num_params[n]:10d} "
            f"{compile_s[n]:12.1f}"
        )
    result = {
        "bench": "baselines",
        "size": args.size,
        "batch": args.batch,
        "rounds": args.rounds,
        "device": jax.devices()[0].device_kind,
        "frames_per_s": fps,
        "frames_per_s_best": best,
        "params": num_params,
        "first_call_s": {n: round(s, 1) for n, s in compile_s.items()},
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
