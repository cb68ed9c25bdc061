"""A tiny synthetic cache written directly (no world generation) and the tiny test config."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from lcpr_jax.data.cache import sequence_cache_dir, write_sequence_cache

REPO = Path(__file__).resolve().parents[2]


def tiny_config(**train_overrides):
    """configs/default.py:tiny with short-test settings; `train_overrides` go to config.train."""
    sys.path.insert(0, str(REPO / "configs"))
    try:
        from default import get_config
    finally:
        sys.path.pop(0)
    config = get_config("tiny")
    config.data.prefetch = 1
    config.eval.min_gap = 10
    config.eval.batch_size = 8
    config.train.optimizer = "adam"
    config.train.learning_rate = 1e-3
    config.train.weight_decay = 0.0
    config.train.log_every = 1
    config.train.update(train_overrides)
    return config


def write_tiny_cache(cache_dir, name: str, config, num_frames: int = 48, seed: int = 0):
    """A route visiting 12 places 20 m apart in turn, so each frame has positives (same
    place, >= 12 s later) and negatives (>= 60 m away). Images and points are a fixed
    random pattern per place plus per-frame noise, so place recognition is learnable.
    """
    rng = np.random.default_rng(seed)
    height, width = config.data.image_size
    num_points = config.data.num_points
    num_places = 12
    place_images = rng.integers(0, 256, (num_places, height, width, 3))
    place_points = rng.normal(0.0, 10.0, (num_places, num_points, 3))
    place = np.arange(num_frames) % num_places
    noise = rng.normal(0.0, 12.0, (num_frames, height, width, 3))
    images = np.clip(place_images[place] + noise, 0, 255).astype(np.uint8)
    points = (place_points[place] + rng.normal(0.0, 0.3, (num_frames, num_points, 3))).astype(
        np.float32
    )
    positions = np.zeros((num_frames, 3))
    positions[:, 0] = place * 20.0 + rng.normal(0.0, 0.5, num_frames)
    timestamps = np.arange(num_frames, dtype=np.float64)
    path = sequence_cache_dir(cache_dir, name, config.data.image_size, num_points)
    return write_sequence_cache(path, images, points, positions, timestamps, {"sequence": name})


def resume_config():
    """The config of the resume test: 2 epochs of 12 batches, checkpoints every 4 steps,
    validation every 8."""
    return tiny_config(max_steps=24, checkpoint_every=4, eval_every=8)


def hard_mining_config():
    """`resume_config` with hard mining every 6 steps (6, 12 = an epoch's end, 18) and the
    position-aware batch_hard loss."""
    config = resume_config()
    config.data.mining = "hard"
    config.data.hard_negative_pool = 4
    config.data.hard_positives = True
    config.train.mining_every = 6
    config.train.loss = "batch_hard"
    return config
