"""Time per frame of the online loop detector: preprocess + embed + search a 10 000-frame database.

  python bench/bench_loop_detector.py [--variants default paper] [--db 10000] [--frames 10]
      [--plain] [--point-draws 8]

The input is a KITTI-sized frame (1241 x 376 RGB image, 120 000-point scan). The network
weights are random (timing does not depend on their values), drawn from the shapes of
`model.init` so no initialiser has to compile; `--workdir DIR` uses a trained checkpoint.
Prints a table and one JSON line.

Where a paper-size frame's time goes (issue 18): the forward (its batch-1 profile is in
`bench/bench_model.py`'s docstring; compare checkouts with `bench/compare_forward.py`), then
the preprocessing: the image resize ~1.3 ms and the scan's resampling, 0.45 ms for 120 000
points since the finiteness check runs column by column (4 ms before), then the search,
one matrix-vector product over the database (~3.5 ms idle for 10 000 x 768).

Branch speed2 (issue 18): a trace of the batch-1 forward showed XLA's CPU runtime running its
~380 thunks almost one after the other on its two threads (the image convolutions waited
for the point part's FPS loop), so the detector now runs LCPRNet's independent parts on two
threads (`embed.BranchParallelForward`: the image part beside the point part, then the two
interaction blocks beside each other; the same descriptors); the row's `forward` names it.
`--plain` also times the one-executable forward (`embed.make_forward`) after each frame:
`embed_plain_ms` against `embed_ms`, side by side. Shared machine, jemalloc: at load 1.4
embed 61.7 against 67.9 ms median (fastest 40.9 / 45.9); at load 3-3.6 within noise.
Tried and removed (issue 18, branch speed3): a forward that also split the point part
between the two threads (each grouping stage's centres, each encoder layer's tokens, the
fusion tail's tokens; same descriptors within 2e-7) was slower than BranchParallelForward
both shared (embed median 62.1 against 54.7 ms at load 3.5) and idle (49.1 against 44.5 ms).
With `--point-draws K` the K rows of a frame share its image, and BranchParallelForward runs
the image part on one of them (`one_image`); the row's `embed_image_each_draw_ms` times the
same frame with the image part run for every row, alternated frame by frame.
Run under `scripts/with_jemalloc.sh` (as `make bench` does) to spare the forward's ~500
page faults a call; the row's `malloc` says which allocator ran.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from bench_args import count

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.malloc_check import malloc_in_use  # noqa: E402


def _random_variables(model, data_config, seed=0):
    import jax
    import jax.numpy as jnp

    h, w = data_config.image_size
    shapes = jax.eval_shape(
        lambda: model.init(
            jax.random.key(0),
            jnp.zeros((1, h, w, 3), jnp.float32),
            jnp.zeros((1, data_config.num_points, 3), jnp.float32),
            train=False,
        )
    )
    rng = np.random.default_rng(seed)
    return jax.tree.map(
        # 1-D leaves (biases, norm scales, BN statistics) near 1 keep BN variances positive.
        lambda s: jnp.asarray(
            (1.0 if s.ndim == 1 else 0.0) + 0.05 * rng.standard_normal(s.shape), s.dtype
        ),
        shapes,
    )


def bench(
    variant: str, db_size: int, frames: int, workdir: str | None, plain: bool, draws: int = 1
) -> dict:
    from configs.default import get_config
    from lcpr_jax.embed import make_forward
    from lcpr_jax.evaluation.loop_detector import LoopDetector, pool_draws
    from lcpr_jax.models import build_model, descriptor_dim

    if workdir:
        from lcpr_jax.runs.config_store import read_config

        det = LoopDetector.from_checkpoint(workdir, threshold=None, min_gap=50, point_draws=draws)
        model_config, config_name = read_config(workdir).model, f"checkpoint {workdir}"
    else:
        config = get_config("" if variant == "default" else variant)
        model = build_model(config.model)
        det = LoopDetector(
            model, _random_variables(model, config.data), config.data, None, 50, point_draws=draws
        )
        model_config, config_name = config.model, variant
    dim = descriptor_dim(model_config)
    rng = np.random.default_rng(0)
    db = rng.standard_normal((db_size, dim)).astype(np.float32)
    db /= np.linalg.norm(db, axis=1, keepdims=True)
    for d in db:
        det.add_descriptor(d)
    image = rng.integers(0, 255, (376, 1241, 3), dtype=np.uint8)
    scan = np.c_[rng.normal(0, 20, (120_000, 3)), rng.uniform(0, 1, 120_000)].astype(np.float32)

    t0 = time.perf_counter()
    det.describe(image, scan)  # compiles the forward
    compile_s = time.perf_counter() - t0
    import jax

    # --plain: the one-executable forward (embed.make_forward) timed after each frame's, to
    # compare it with the detector's (embed.BranchParallelForward for LCPRNet) side by side.
    def difference_from_detector(forward):
        """Largest difference between `forward`'s descriptor and the detector's (compiles it)."""
        if forward is None:
            return None
        images, points = det.preprocess(image, scan)
        a = np.asarray(forward(det._variables, images, points))
        b = np.asarray(det.forward(images, points))
        return float(np.abs(a - b).max())

    plain_forward = make_forward(build_model(model_config)) if plain else None
    plain_emb, plain_diff = [], difference_from_detector(plain_forward)
    pre, emb, search, total, each_emb = [], [], [], [], []
    cpu = []  # this process's CPU time a frame (all threads): steadier on a shared machine
    for _ in range(frames):
        c0 = time.process_time()
        t0 = time.perf_counter()
        images, points = det.preprocess(image, scan)
        t1 = time.perf_counter()
        desc = pool_draws(jax.block_until_ready(det.forward(images, points)))
        t2 = time.perf_counter()
        det.add_descriptor(desc)
        t3 = time.perf_counter()
        cpu.append(time.process_time() - c0)
        pre.append(t1 - t0)
        emb.append(t2 - t1)
        search.append(t3 - t2)
        total.append(t3 - t0)
        if plain_forward is not None:
            t0 = time.perf_counter()
            jax.block_until_ready(plain_forward(det._variables, images, points))
            plain_emb.append(time.perf_counter() - t0)
        if det._one_image:
            # The same frame with the image part run for each of the K rows (as before).
            t0 = time.perf_counter()
            jax.block_until_ready(det._forward(det._variables, images, points))
            each_emb.append(time.perf_counter() - t0)
    ms = lambda xs: 1000 * float(np.median(xs))  # noqa: E731
    row = {
        "config": config_name,
        "descriptor_dim": dim,
        "database": db_size,
        "frames": frames,
        "point_draws": draws,
        "forward": type(det._forward).__name__,
        "compile_s": round(compile_s, 2),
        "preprocess_ms": round(ms(pre), 2),
        "embed_ms": round(ms(emb), 2),
        "embed_min_ms": round(1000 * min(emb), 2),
        "search_ms": round(ms(search), 2),
        "total_ms": round(ms(total), 2),
        "total_min_ms": round(1000 * min(total), 2),
        "cpu_min_ms": round(1000 * min(cpu), 2),
        "load": round(os.getloadavg()[0], 1),
        "malloc": malloc_in_use(),
        "target_ms": 50,  # issue 18: under 50 ms a frame at paper size on the idle CPU
    }
    if each_emb:
        row.update(
            embed_image_each_draw_ms=round(ms(each_emb), 2),
            embed_image_each_draw_min_ms=round(1000 * min(each_emb), 2),
        )
    if plain_forward is not None:
        row.update(
            embed_plain_ms=round(ms(plain_emb), 2),
            embed_plain_min_ms=round(1000 * min(plain_emb), 2),
            plain_max_difference=plain_diff,
        )
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=["default"], help="default, paper, tiny")
    parser.add_argument("--db", type=count, default=10_000, help="database frames")
    parser.add_argument("--frames", type=count, default=10, help="timed frames per variant")
    parser.add_argument("--workdir", default=None, help="a trained run instead of random weights")
    parser.add_argument(
        "--plain",
        action="store_true",
        help="also time the one-executable forward after each frame (embed_plain_ms)",
    )
    parser.add_argument(
        "--point-draws",
        type=int,
        default=1,
        help="describe each frame by the mean of K draws of its points, one batch of K "
        "(eval.point_draws; 8 in the demo and kitti_bev recipes)",
    )
    args = parser.parse_args()
    import jax

    rows = [
        bench(v, args.db, args.frames, args.workdir, args.plain, args.point_draws)
        for v in args.variants
    ]
    print(f"loop detector per frame, {jax.devices()[0].platform}, database {args.db} frames")
    print(
        "| config | draws | D | preprocess ms | embed ms | search ms | total ms | min total ms "
        "| min CPU ms | load | compile s |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['config']} | {r['point_draws']} | {r['descriptor_dim']} "
            f"| {r['preprocess_ms']} | {r['embed_ms']} "
            f"| {r['search_ms']} | {r['total_ms']} | {r['total_min_ms']} | {r['cpu_min_ms']} "
            f"| {r['load']} | {r['compile_s']} |"
        )
    for r in rows:
        if "embed_plain_ms" in r:
            print(
                f"{r['config']}: embed {r['embed_ms']} ms median ({r['forward']}), one-executable "
                f"forward {r['embed_plain_ms']} ms, alternated frame by frame; fastest "
                f"{r['embed_min_ms']} / {r['embed_plain_min_ms']} ms; descriptors differ by "
                f"{r['plain_max_difference']:.1e}"
            )
        if "embed_image_each_draw_ms" in r:
            ratio = r["embed_image_each_draw_ms"] / r["embed_ms"]
            print(
                f"{r['config']}: embed {r['embed_ms']} ms median with the image part run once "
                f"for the {r['point_draws']} draws, {r['embed_image_each_draw_ms']} ms with it "
                f"run for each ({ratio:.2f}x), alternated frame by frame; fastest "
                f"{r['embed_min_ms']} / {r['embed_image_each_draw_min_ms']} ms"
            )
    print(json.dumps({"bench": "loop_detector", "device": jax.devices()[0].platform, "rows": rows}))


if __name__ == "__main__":
    main()
