"""Synthetic scans of small street scenes for the verification tests: a ground plane, walls
and poles sampled at random, seen from a given sensor pose."""

import numpy as np


def street_scene(seed: int, num_points: int = 30000) -> np.ndarray:
    """float64 `[n, 3]` world points of one scene; each seed is a different street."""
    rng = np.random.default_rng(seed)
    parts = [np.c_[rng.uniform(-40, 40, (num_points // 3, 2)), np.full(num_points // 3, -1.7)]]
    for _ in range(12):  # walls: random position, heading and length
        centre = rng.uniform(-30, 30, 2)
        heading = rng.uniform(0, np.pi)
        length = rng.uniform(5, 20)
        n = num_points // 24
        s = rng.uniform(-length / 2, length / 2, n)
        xy = centre + np.c_[np.cos(heading) * s, np.sin(heading) * s]
        parts.append(np.c_[xy, rng.uniform(-1.7, 3.0, n)])
    for _ in range(20):  # poles
        n = 150
        angle = rng.uniform(0, 2 * np.pi, n)
        base = rng.uniform(-30, 30, 2)
        parts.append(
            np.c_[base + 0.2 * np.c_[np.cos(angle), np.sin(angle)], rng.uniform(-1.7, 4, n)]
        )
    return np.concatenate(parts)


def seen_from(world: np.ndarray, T_world_sensor: np.ndarray, seed: int, keep: float = 0.7):
    """float32 `[m, 3]`: a random `keep` share of the points within 35 m of the sensor, in
    the sensor frame (another share per seed, as two real scans sample surfaces differently)."""
    rng = np.random.default_rng(seed)
    local = (world - T_world_sensor[:3, 3]) @ T_world_sensor[:3, :3]
    near = np.hypot(local[:, 0], local[:, 1]) < 35.0
    pick = rng.random(len(local)) < keep
    return local[near & pick].astype(np.float32)
