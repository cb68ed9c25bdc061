"""Test-time point draws (eval.point_draws): each frame described from several random
resamplings of its scan, the descriptors averaged.

A cache holds one random draw of data.num_points points of each scan (data/prepare.py,
seeded by data.seed): a kitti-bev cloud of about 5,000 points loses a fifth of them, and
which fifth moved one network's max F1 on 06 by up to 0.02 (0.930-0.937 whitened over four
draws). The mean of K draws' descriptors, re-normalised, uses every point and averages that
noise away (docs/kitti_bev.md). Draw k (k >= 1) is the cache of data.seed + k,
prepared once beside the first like any other seed's; Scan Context, verification and the
plots keep reading draw 0.
"""

from __future__ import annotations

import numpy as np

from lcpr_jax.errors import checked_count


def point_draws(eval_config) -> int:
    """eval.point_draws (1 when unset); ConfigError when it is not a positive integer."""
    return checked_count(eval_config.get("point_draws", 1), "eval.point_draws")


def normalised_mean(rows) -> np.ndarray:
    """float32: the mean over axis 0 of `rows` (one descriptor set a draw), L2-normalised
    along the last axis (the network's descriptors are unit vectors; so is their mean,
    rescaled)."""
    mean = np.mean(np.asarray(rows), axis=0, dtype=np.float64)
    norm = np.linalg.norm(mean, axis=-1, keepdims=True)
    return (mean / np.maximum(norm, 1e-12)).astype(np.float32)


def draw_data_config(data_config, k: int):
    """The data section whose cache is draw k: the same, with data.seed + k."""
    config = data_config.copy_and_resolve_references()
    with config.unlocked():
        config.seed = int(data_config.get("seed", 0)) + k
    return config


def open_draws(data_config, names, draws: int) -> list[dict]:
    """[{sequence: SequenceCache}] of draws 1 .. draws - 1 (preparing what is missing)."""
    from lcpr_jax.data.pipeline import ensure_caches
    from lcpr_jax.multihost import main_first

    names = [str(n) for n in names]
    out = []
    for k in range(1, draws):
        config = draw_data_config(data_config, k)
        opened = main_first(f"eval-draw-{k}", lambda c=config: ensure_caches(c, names))
        out.append(dict(zip(names, opened, strict=True)))
    return out


def average(per_draw: list[dict]) -> dict:
    """{sequence: {key: [N, D]}}: each descriptor's normalised mean over the draws."""
    return {
        name: {key: normalised_mean([d[name][key] for d in per_draw]) for key in keys}
        for name, keys in per_draw[0].items()
    }
