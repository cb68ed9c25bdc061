"""Loop closures as pose-graph edges: the Loop record, and g2o (`EDGE_SE3:QUAT`) and CSV files.

g2o's EDGE_SE3:QUAT from vertex i to j holds T_i^-1 T_j (here T_match_query) as x y z qx qy
qz qw, then the upper triangle of its 6x6 information matrix, row by row, in the order
(x, y, z, qx, qy, qz); g2o and GTSAM's readG2o read it. Registration gives the information
in Open3D's order (rotation vector, then translation); the error of a quaternion's vector
part is half the rotation angle, so its rotation block is scaled by 4 on the way.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lcpr_jax.errors import DataError

EDGE = "EDGE_SE3:QUAT"
CSV_COLUMNS = ("query", "match", "distance", "fitness", "x", "y", "z", "qx", "qy", "qz", "qw")


@dataclass(frozen=True)
class Loop:
    """An accepted loop closure: frame `query` was taken at the place of frame `match`.

    distance: the descriptor distance (sequence mean when sequence consistency is on).
    fitness: the registration's fitness (NaN when verification is off).
    T_match_query: float64 `[4, 4]` pose of the query in the match's frame (NaN when
      verification is off).
    information: float64 `[6, 6]` in Open3D's order (rotation, translation), or None.
    """

    query: int
    match: int
    distance: float
    fitness: float = float("nan")
    T_match_query: np.ndarray | None = None
    information: np.ndarray | None = None

    @property
    def index(self) -> int:
        """The match (the name the detector's earlier `Match` record used)."""
        return self.match


def _quaternion(rotation) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(rotation, np.float64)).as_quat()  # x, y, z, w


def _matrix(xyz, quat) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(np.asarray(quat, np.float64)).as_matrix()
    out[:3, 3] = xyz
    return out


def g2o_information(information) -> np.ndarray:
    """Open3D `[6, 6]` (rotation vector, translation) -> g2o's (translation, quaternion xyz)."""
    info = np.asarray(information, np.float64)
    order = [3, 4, 5, 0, 1, 2]
    scale = np.array([1.0, 1.0, 1.0, 2.0, 2.0, 2.0])  # d(angle) / d(quaternion xyz)
    return info[np.ix_(order, order)] * scale[:, None] * scale[None, :]


def _edge_parts(loop: Loop):
    if loop.T_match_query is None or not np.isfinite(loop.T_match_query).all():
        raise DataError(
            f"loop {loop.query} -> {loop.match}: no relative pose (verification off); "
            "a pose-graph edge needs eval.verify_top_k > 0"
        )
    T = np.asarray(loop.T_match_query, np.float64)
    info = np.eye(6) if loop.information is None else g2o_information(loop.information)
    return T[:3, 3], _quaternion(T[:3, :3]), info


def write_g2o(loops, path: str | os.PathLike) -> Path:
    """One EDGE_SE3:QUAT line a loop (match -> query); vertices are the caller's odometry."""
    lines = []
    for loop in loops:
        xyz, quat, info = _edge_parts(loop)
        upper = info[np.triu_indices(6)]
        numbers = " ".join(f"{v:.9g}" for v in (*xyz, *quat, *upper))
        lines.append(f"{EDGE} {loop.match} {loop.query} {numbers}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(line + "\n" for line in lines))
    return path


def read_g2o_edges(path: str | os.PathLike) -> list[tuple[int, int, np.ndarray, np.ndarray]]:
    """The EDGE_SE3:QUAT lines of a g2o file: (i, j, T_i_j `[4, 4]`, information `[6, 6]`)."""
    path = Path(path)
    out = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        parts = line.split()
        if not parts or parts[0] != EDGE:
            continue
        if len(parts) != 3 + 7 + 21:
            raise DataError(f"g2o {path}: line {number} has {len(parts)} fields, expected 31")
        values = np.array(parts[3:], np.float64)
        info = np.zeros((6, 6))
        info[np.triu_indices(6)] = values[7:]
        info = info + np.triu(info, 1).T
        out.append((int(parts[1]), int(parts[2]), _matrix(values[:3], values[3:7]), info))
    return out


def write_csv(loops, path: str | os.PathLike) -> Path:
    """One row a loop: query, match, distance, fitness, then T_match_query as x y z qx qy qz qw."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(CSV_COLUMNS)
        for loop in loops:
            xyz, quat, _ = _edge_parts(loop)
            writer.writerow(
                [loop.query, loop.match, f"{loop.distance:.9g}", f"{loop.fitness:.9g}"]
                + [f"{v:.9g}" for v in (*xyz, *quat)]
            )
    return path
