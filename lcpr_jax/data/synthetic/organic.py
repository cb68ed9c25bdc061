"""Organic street networks: curved streets of varying width, irregular blocks and junctions
at any angle, as in an old European town centre.

A lattice of junctions is jittered and bent by a smooth warp (streets curve over hundreds of
metres), each street between two junctions bows to one side, some are missing (blocks merge)
and some cells get a diagonal street (three- and five-way junctions at acute angles). Every
street has a width scale (0.8-1.3 of the layout's cross section). All from the seed alone,
so the same seed gives the same town whatever the route.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from lcpr_jax.data.synthetic.routes import Polyline

NUM = 14  # lattice junctions each side of the origin
JITTER = 0.3  # junctions move up to this fraction of the smallest gap along each axis
WARP = 10.0  # metres: largest displacement of each of the three warp waves
DROP = 0.14  # chance a lattice street is missing (two blocks merge)
DIAGONAL = 0.18  # chance a block is cut by a diagonal street
BOW = 0.1  # std of a street's bow, as a fraction of its length
WIDTH = (0.8, 1.3)  # width scale of a line of streets
NARROW = 1.0  # streets narrower than this scale have no parked cars (the rig keeps its lane)


@dataclass
class Network:
    """Streets [(points [M, 2], width scale)] keyed by (kind, i, j): kind 0 runs from
    junction (i, j) to (i + 1, j), 1 to (i, j + 1), 2 to (i + 1, j + 1), 3 from (i + 1, j)
    to (i, j + 1). `nodes` [2 NUM + 1, 2 NUM + 1, 2]: junction positions."""

    nodes: np.ndarray
    streets: dict


def _warp(seed: int):
    rng = np.random.default_rng([seed, 131])
    angle = rng.uniform(0.0, 2 * np.pi, 3)
    k = 2 * np.pi / rng.uniform(260.0, 520.0, 3)
    wave = np.stack([np.cos(angle), np.sin(angle)], 1) * k[:, None]  # [3, 2]
    phase = rng.uniform(0.0, 2 * np.pi, 3)
    shift = rng.normal(size=(3, 2))
    shift *= (WARP * rng.uniform(0.5, 1.0, 3) / np.linalg.norm(shift, axis=1))[:, None]

    def warp(p):
        # |gradient| <= sum of WARP * k < 1: the warp never folds the town over.
        return p + np.sin(p @ wave.T + phase) @ shift

    return warp


def _bowed(a, b, bow, warp) -> np.ndarray:
    """Points [M, 2] about every 2 m along a quadratic curve from a to b whose middle sits
    `bow` (fraction of the length) to the left of the chord, warped."""
    chord = b - a
    length = float(np.linalg.norm(chord))
    left = np.array([-chord[1], chord[0]]) / max(length, 1e-9)
    ctrl = (a + b) / 2 + left * (2.0 * bow * length)
    t = np.linspace(0.0, 1.0, max(int(np.ceil(length / 2.0)), 2) + 1)[:, None]
    return warp((1 - t) ** 2 * a + 2 * (1 - t) * t * ctrl + t**2 * b)


def network(seed: int, gaps=(40.0, 70.0)) -> Network:
    """The seed's street network, junctions `gaps` (lo, hi) metres apart before jitter."""
    rng = np.random.default_rng([seed, 130])
    axes = []
    for _ in range(2):
        g = rng.uniform(gaps[0], gaps[1], size=(2, NUM))
        axes.append(np.concatenate([-np.cumsum(g[0])[::-1], [0.0], np.cumsum(g[1])]))
    xx, yy = np.meshgrid(axes[0], axes[1], indexing="ij")
    lattice = np.stack([xx, yy], -1)
    lattice = lattice + rng.uniform(-1.0, 1.0, lattice.shape) * JITTER * gaps[0]
    warp = _warp(seed)
    nodes = warp(lattice.reshape(-1, 2)).reshape(lattice.shape)
    size = 2 * NUM + 1
    # A line of streets (a row or column of the lattice) keeps one width, give or take.
    line_width = np.random.default_rng([seed, 133]).uniform(*WIDTH, size=(2, size))
    streets = {}
    for i in range(size):
        for j in range(size):
            for kind, (di, dj) in enumerate(((1, 0), (0, 1))):
                if i + di >= size or j + dj >= size:
                    continue
                r = np.random.default_rng([seed, 132, kind, i, j])
                if r.random() < DROP:
                    continue
                bow = float(np.clip(r.normal(0.0, BOW), -2 * BOW, 2 * BOW))
                scale = line_width[kind, j if kind == 0 else i] * r.uniform(0.92, 1.08)
                scale = np.clip(scale, *WIDTH)
                a, b = lattice[i, j], lattice[i + di, j + dj]
                streets[(kind, i, j)] = (_bowed(a, b, bow, warp), float(scale))
            r = np.random.default_rng([seed, 134, i, j])
            if i + 1 < size and j + 1 < size and r.random() < DIAGONAL:
                kind = 2 + int(r.random() < 0.5)
                a, b = (
                    (lattice[i, j], lattice[i + 1, j + 1])
                    if kind == 2
                    else (lattice[i + 1, j], lattice[i, j + 1])
                )
                bow = float(np.clip(r.normal(0.0, BOW), -2 * BOW, 2 * BOW))
                streets[(kind, i, j)] = (_bowed(a, b, bow, warp), float(r.uniform(0.8, 1.0)))
    return Network(nodes, streets)


def _length(points) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def _smooth_closed(points, step: float = 1.0, half: int = 5, passes: int = 3) -> np.ndarray:
    """A closed path resampled every `step` metres and smoothed by `passes` moving averages
    over 2 `half` + 1 samples (corners become turns of about 9 m radius)."""
    dense = Polyline(points, closed=True).dense(step)[0]
    for _ in range(passes):
        dense = np.mean([np.roll(dense, k, axis=0) for k in range(-half, half + 1)], axis=0)
    return dense


def organic_loop(seed: int, length: float, gaps=(40.0, 70.0)) -> Polyline:
    """A loop around a group of blocks of the seed's organic network whose length is closest
    to `length`, along streets that exist, its corners rounded (counter-clockwise)."""
    net = network(seed, gaps)
    size = 2 * NUM + 1
    lx = np.full((size, size), np.nan)  # street (i, j) -> (i + 1, j); nan: none
    ly = np.full((size, size), np.nan)  # street (i, j) -> (i, j + 1)
    for (kind, i, j), (pts, _) in net.streets.items():
        if kind == 0:
            lx[i, j] = _length(pts)
        elif kind == 1:
            ly[i, j] = _length(pts)
    # Running sums of length and of missing streets along rows (x) and columns (y).
    cx = np.vstack([np.zeros((1, size)), np.cumsum(np.nan_to_num(lx), axis=0)])
    cy = np.hstack([np.zeros((size, 1)), np.cumsum(np.nan_to_num(ly), axis=1)])
    gx = np.vstack([np.zeros((1, size)), np.cumsum(np.isnan(lx), axis=0)])
    gy = np.hstack([np.zeros((size, 1)), np.cumsum(np.isnan(ly), axis=1)])

    def side_sums(c, g, i, j, a, b):
        return (
            c[i + a, j] - c[i, j] + c[i + a, j + b] - c[i, j + b],
            g[i + a, j] - g[i, j] + g[i + a, j + b] - g[i, j + b],
        )

    best = None
    for i in range(NUM - 3, NUM + 4):
        for j in range(NUM - 3, NUM + 4):
            for a in range(1, 12):
                for b in range(1, 12):
                    if i + a >= size or j + b >= size:
                        continue
                    along_x, missing_x = side_sums(cx, gx, i, j, a, b)
                    # Columns: left side at i, right side at i + a (cy runs along j).
                    along_y = cy[i, j + b] - cy[i, j] + cy[i + a, j + b] - cy[i + a, j]
                    missing_y = gy[i, j + b] - gy[i, j] + gy[i + a, j + b] - gy[i + a, j]
                    if missing_x or missing_y:
                        continue
                    perimeter = along_x + along_y
                    w = np.linalg.norm(net.nodes[i + a, j] - net.nodes[i, j])
                    h = np.linalg.norm(net.nodes[i, j + b] - net.nodes[i, j])
                    # Rounded corners cut about 4 m each; squarish loops revisit more.
                    score = abs(perimeter - 16.0 - length) / length + 0.05 * max(w / h, h / w)
                    if best is None or score < best[0]:
                        best = (score, i, j, a, b)
    _, i, j, a, b = best
    pieces = [net.streets[(0, i + k, j)][0] for k in range(a)]
    pieces += [net.streets[(1, i + a, j + k)][0] for k in range(b)]
    pieces += [net.streets[(0, i + k, j + b)][0][::-1] for k in reversed(range(a))]
    pieces += [net.streets[(1, i, j + k)][0][::-1] for k in reversed(range(b))]
    points = np.concatenate([p[:-1] for p in pieces])
    return Polyline(_smooth_closed(points), closed=True)


class NetworkRoads:
    """Distance to the nearest street of a network, in units of that street's width scale
    (so a street 1.2 times as wide has its curb, lines and sidewalk 1.2 times further out),
    and the coordinate along it. Streets: [(points [M, 2], scale)]."""

    def __init__(self, streets, step: float = 0.5):
        pts, along, scale, prev, nxt = [], [], [], [], []
        total, offset = 0, 0.0
        for points, s in streets:
            line = Polyline(points, closed=False)
            samples, arc = line.dense(step)
            samples = np.vstack([samples, line.points[-1:]])
            arc = np.r_[arc, line.length]
            k = len(samples)
            idx = np.arange(total, total + k)
            pts.append(samples)
            along.append(arc + offset)
            scale.append(np.full(k, s))
            prev.append(np.r_[idx[0], idx[:-1]])
            nxt.append(np.r_[idx[1:], idx[-1]])
            total += k
            offset += line.length + 100.0
        self.points = np.concatenate(pts)
        self.along = np.concatenate(along)
        self.scale = np.concatenate(scale)
        self.prev, self.next = np.concatenate(prev), np.concatenate(nxt)
        self.tree = cKDTree(self.points)

    def query(self, xy):
        """Scaled distance [n] to the nearest street centre and the coordinate along it [n]."""
        xy = np.asarray(xy, np.float64)
        _, idx = self.tree.query(xy, workers=1)
        a = self.points[idx]
        best_d, best_along = None, None
        for other in (self.prev[idx], self.next[idx]):
            seg = self.points[other] - a
            norm2 = np.maximum(np.einsum("nd,nd->n", seg, seg), 1e-12)
            t = np.clip(np.einsum("nd,nd->n", xy - a, seg) / norm2, 0.0, 1.0)
            d = np.linalg.norm(xy - a - t[:, None] * seg, axis=1)
            along = self.along[idx] + t * (self.along[other] - self.along[idx])
            if best_d is None:
                best_d, best_along = d, along
            else:
                closer = d < best_d
                best_d = np.where(closer, d, best_d)
                best_along = np.where(closer, along, best_along)
        return best_d / self.scale[idx], best_along
