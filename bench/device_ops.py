"""Device check, part 1: FPS / kNN and the paper-size network against the PyTorch reference.

Each section returns (rows, figures): table rows `(section, case, value, unit, note)` and a
flat dict for the JSON line. The bench scripts' own helpers are imported, not copied.
"""

from __future__ import annotations

import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import torch
from bench_model import CachedPointOps, loss_jax, loss_torch, point_ops
from bench_ops import check_exact, load_clouds
from jax import lax

from lcpr_jax.models import build_model
from lcpr_jax.models.summary import flops_of
from lcpr_jax.ops import farthest_point_sample, knn_indices
from lcpr_jax.ops.distance import squared_distance
from tests.models.helpers import random_inputs, random_variables
from tests.models.torch_helpers import t, torch_net


def best_seconds(fn, reps: int) -> float:
    """Minimum wall time of `reps` calls of `fn` (which must block until its work is done)."""
    out = []
    for _ in range(max(1, reps)):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return min(out)


@partial(jax.jit, static_argnames=("num_samples",))
def fps_whole_batch(points: jax.Array, num_samples: int) -> jax.Array:
    """The FPS rule of lcpr_jax.ops over the whole batch in one scan with `jnp.argmax`.

    A candidate for GPUs, where one wide step beats lcpr_jax's CPU layout (clouds two at a
    time, a two-level argmax for the CPU's vector units). `[B, N, 3]` -> int32 `[B, S]`.
    """
    x, y, z = (points[..., i] for i in range(3))  # [B, N] each
    rows = jnp.arange(points.shape[0])

    def step(carry, _):
        min_dist, last = carry
        dist = squared_distance(
            x - x[rows, last][:, None], y - y[rows, last][:, None], z - z[rows, last][:, None]
        )
        min_dist = jnp.minimum(min_dist, dist)
        nxt = jnp.argmax(min_dist, axis=1).astype(jnp.int32)  # first maximum: lowest index
        return (min_dist, nxt), nxt

    first = jnp.zeros(points.shape[0], jnp.int32)
    init = jnp.full(x.shape, jnp.inf, jnp.float32)
    _, picked = lax.scan(step, (init, first), None, length=num_samples - 1)
    return jnp.concatenate([first[:, None], picked.T], axis=1)


@partial(jax.jit, static_argnames=("k",))
def knn_dense_top_k(queries: jax.Array, points: jax.Array, k: int) -> jax.Array:
    """kNN as one `[B, S, N]` distance tensor and one `lax.top_k`: a candidate for GPUs.

    Same rounding (direct differences, no fused multiply-add) and tie rule (lowest index)
    as lcpr_jax.ops.knn_indices. `[B, S, 3]`, `[B, N, 3]` -> int32 `[B, S, k]`.
    """
    d = [queries[:, :, None, i] - points[:, None, :, i] for i in range(3)]
    _, idx = lax.top_k(-squared_distance(*d), k)
    return idx.astype(jnp.int32)


def ops_section(num_points: int, num_samples: int, k: int, batches, reps: int):
    """FPS N -> S and kNN (k, S queries among N) per cloud, lcpr_jax's and the GPU candidates."""
    clouds, source = load_clouds(max(batches), num_points)
    centre_idx = np.asarray(farthest_point_sample(jnp.asarray(clouds), num_samples))
    centres = np.take_along_axis(clouds, centre_idx[..., None], axis=1)
    figures = {"ops_source": source, **check_exact(clouds, centres, num_samples, k)}
    pts, cen = jnp.asarray(clouds), jnp.asarray(centres)
    figures["fps_whole_batch_same"] = bool(
        np.array_equal(fps_whole_batch(pts, num_samples), centre_idx)
    )
    figures["knn_dense_top_k_same"] = bool(
        np.array_equal(knn_dense_top_k(cen, pts, k), knn_indices(cen, pts, k))
    )
    methods = {
        "fps": lambda p, c: farthest_point_sample(p, num_samples),
        "fps_whole_batch": lambda p, c: fps_whole_batch(p, num_samples),
        "knn": lambda p, c: knn_indices(c, p, k),
        "knn_dense_top_k": lambda p, c: knn_dense_top_k(c, p, k),
    }
    rows = []
    for b in batches:
        p, c = pts[:b], cen[:b]
        for name, fn in methods.items():
            jax.block_until_ready(fn(p, c))  # compile
            ms = best_seconds(lambda fn=fn, p=p, c=c: jax.block_until_ready(fn(p, c)), reps)
            ms *= 1e3 / b
            figures[f"{name}_b{b}_ms"] = round(ms, 3)
            rows.append(("ops", f"{name}, batch {b}", ms, "ms a cloud", ""))
    one = min(batches)
    figures["fps_knn_one_cloud_ms"] = round(
        figures[f"fps_b{one}_ms"] + figures[f"knn_b{one}_ms"], 3
    )
    note = f"{num_points} -> {num_samples} points, k = {k}, {source}"
    rows.append(("ops", f"FPS + kNN, batch {one}", figures["fps_knn_one_cloud_ms"], "ms", note))
    return rows, figures


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def model_section(cfg, batches, train_frames: int, reps: int, torch_device: torch.device):
    """Forward (eval mode) at each batch and one train step (value and gradients of a triplet
    loss over tuples of 4 frames) of JAX jit and the PyTorch reference on the same weights."""
    model = build_model(cfg.model)
    images, points = random_inputs(cfg, batch=max(batches + [train_frames]), seed=0)
    variables = random_variables(model, images[:1], points[:1], seed=0)
    ref = torch_net(cfg.model, variables).to(torch_device).eval()
    rows, figures = [], {}
    forward = jax.jit(model.apply)
    for b in batches:
        img, pts = images[:b], points[:b]
        compiled = forward.lower(variables, img, pts).compile()
        gflop = flops_of(compiled) / 1e9
        t_img, t_pts = t(img).to(torch_device), t(pts).to(torch_device)

        def jax_fn(fn=compiled, img=img, pts=pts):
            fn(variables, img, pts).block_until_ready()

        def torch_fn(t_img=t_img, t_pts=t_pts):
            with torch.no_grad():
                ref(t_img, t_pts)
            _sync(torch_device)

        ops = jax.jit(lambda p: point_ops(p, cfg.model))
        ops_fn = lambda ops=ops, pts=pts: jax.block_until_ready(ops(pts))  # noqa: E731
        for fn in (jax_fn, torch_fn, ops_fn):
            fn()  # compile / warm up
        times = {"jax": [], "torch": [], "torch_cached_ops": [], "jax_point_ops": []}
        cached = CachedPointOps()
        for _ in range(max(1, reps)):  # alternate so load drift hits every framework alike
            times["jax"].append(best_seconds(jax_fn, 1))
            times["torch"].append(best_seconds(torch_fn, 1))
            times["jax_point_ops"].append(best_seconds(ops_fn, 1))
            with cached:
                torch_fn()  # fills the index cache (untimed)
                times["torch_cached_ops"].append(best_seconds(torch_fn, 1))
        for name, ts in times.items():
            sec = min(ts)
            figures[f"forward_{name}_b{b}_ms"] = round(sec * 1e3, 3)
            note = f"{gflop / sec:.0f} GFLOP/s" if name == "jax" else ""
            rows.append(("forward", f"{name}, batch {b}", sec * 1e3, "ms", note))
        figures[f"forward_jax_over_torch_b{b}"] = round(min(times["torch"]) / min(times["jax"]), 2)
    figures["forward_gflop_per_frame"] = round(gflop / b, 3)
    rows_t, figures_t = _train_step(
        model, variables, cfg, images, points, train_frames, reps, torch_device
    )
    return rows + rows_t, {**figures, **figures_t}


def _train_step(model, variables, cfg, images, points, frames, reps, torch_device):
    img, pts = images[:frames], points[:frames]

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
    gflop = flops_of(step) / 1e9
    ref = torch_net(cfg.model, variables).to(torch_device).train()
    t_img, t_pts = t(img).to(torch_device), t(pts).to(torch_device)

    def jax_step():
        jax.block_until_ready(step(variables["params"]))

    def torch_step():
        ref.zero_grad(set_to_none=True)
        loss_torch(ref(t_img, t_pts)).backward()
        _sync(torch_device)

    jax_step()
    torch_step()
    times = {"jax": [], "torch": []}
    for _ in range(max(1, reps)):
        times["jax"].append(best_seconds(jax_step, 1))
        times["torch"].append(best_seconds(torch_step, 1))
    tuples = frames // 4
    rows, figures = [], {"train_tuples": tuples}
    for name, ts in times.items():
        sec = min(ts)
        figures[f"train_step_{name}_ms"] = round(sec * 1e3, 3)
        note = f"{gflop / sec:.0f} GFLOP/s" if name == "jax" else "eager"
        rows.append(
            ("train step", f"{name}, {tuples} tuples ({frames} frames)", sec * 1e3, "ms", note)
        )
    figures["train_step_jax_over_torch"] = round(min(times["torch"]) / min(times["jax"]), 2)
    return rows, figures
