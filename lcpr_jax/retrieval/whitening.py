"""PCA whitening of global descriptors, fitted on the training places (no retraining).

A trained descriptor spends most of its variance on a few directions that every place
shares (how open the road is, how far the walls are), so Euclidean distances between
places are dominated by them. Whitening rescales each principal direction of the training
descriptors by its eigenvalue to the power `power` (-0.5: every direction to unit variance,
Jegou & Chum, ECCV 2012; between -0.5 and 0: a softer version), then L2-normalises again.
On real KITTI 06 it raised the last checkpoints of two seeds of the LiDAR-only long run from
0.889 / 0.881 max F1 to 0.930 / 0.914, and the synthetic demo's town 02 from 0.768 / 0.771
to 0.833 (README). The fit reads only the training sequences' descriptors, never the
evaluated ones.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lcpr_jax.errors import CheckpointError, DataError

# evaluate.py's row of the primary descriptor whitened, and the file it saves beside
# results.json (eval.whiten_power; the loop detector reads both).
WHITENED_ROW = " + whitening"
WHITENING_FILE = "whitening.npz"

# Eigenvalues below this fraction of the largest are floored to it: directions the
# training descriptors never varied along would otherwise be blown up by 1 / sqrt(~0).
_EIGEN_FLOOR = 1e-6


@dataclass(frozen=True)
class Whitening:
    """x -> normalise((x - mean) @ projection).

    mean: float64 `[D]`; projection: float64 `[D, K]` (K <= D principal directions, each
    scaled by its eigenvalue ** power); power, fitted_on: how it was made (for the record);
    validation: ((power, mean validation max F1), ...) of every power tried when the power
    was chosen on validation sequences (evaluation/whitening_choice.py), else ().
    """

    mean: np.ndarray
    projection: np.ndarray
    power: float
    fitted_on: int
    validation: tuple[tuple[float, float], ...] = ()

    @property
    def input_dim(self) -> int:
        return int(self.projection.shape[0])

    @property
    def output_dim(self) -> int:
        return int(self.projection.shape[1])

    def __call__(self, descriptors) -> np.ndarray:
        """float32 `[N, K]` (or `[K]` for one `[D]` descriptor), unit L2 norm."""
        x = np.asarray(descriptors, np.float64)
        one = x.ndim == 1
        x = x[None] if one else x
        if x.ndim != 2 or x.shape[1] != self.input_dim:
            raise DataError(
                f"whitening: descriptors of shape {np.shape(descriptors)}, but it was fitted "
                f"on {self.input_dim}-d descriptors"
            )
        y = (x - self.mean) @ self.projection
        y /= np.maximum(np.linalg.norm(y, axis=1, keepdims=True), 1e-12)
        y = y.astype(np.float32)
        return y[0] if one else y

    def save(self, path: str | os.PathLike) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(
            tmp,
            mean=self.mean,
            projection=self.projection,
            power=self.power,
            fitted_on=self.fitted_on,
            validation=np.asarray(self.validation, np.float64).reshape(-1, 2),
        )
        tmp.replace(path)  # a reader never sees half a file
        return path


def fit_whitening(descriptors, power: float = -0.5, dims: int = 0) -> Whitening:
    """Whitening of `[N, D]` training descriptors; `dims` > 0 keeps that many principal
    directions (0: all D)."""
    x = np.asarray(descriptors, np.float64)
    if x.ndim != 2 or len(x) < 2:
        raise DataError(f"whitening: needs [N >= 2, D] training descriptors, got {x.shape}")
    if not np.isfinite(x).all():
        raise DataError("whitening: the training descriptors hold NaN or inf values")
    if not -1.0 <= power < 0.0:
        raise DataError(f"whitening: power {power} is outside [-1, 0) (-0.5: full whitening)")
    mean = x.mean(0)
    eigenvalues, vectors = np.linalg.eigh(np.cov(x - mean, rowvar=False))
    order = np.argsort(eigenvalues)[::-1][: int(dims) or x.shape[1]]
    scale = np.maximum(eigenvalues[order], _EIGEN_FLOOR * max(eigenvalues.max(), 1e-300))
    return Whitening(mean, vectors[:, order] * scale**power, float(power), len(x))


def load_whitening(path: str | os.PathLike) -> Whitening:
    """Reads a file written by `Whitening.save`; CheckpointError naming it when unreadable."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"whitening file {path}: not found (evaluate.py writes it)")
    try:
        with np.load(path) as f:
            w = Whitening(
                np.asarray(f["mean"], np.float64),
                np.asarray(f["projection"], np.float64),
                float(f["power"]),
                int(f["fitted_on"]),
                # Files written before powers were chosen on validation have none.
                tuple(map(tuple, f["validation"].tolist())) if "validation" in f else (),
            )
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as err:
        raise CheckpointError(f"whitening file {path}: unreadable ({err})") from err
    if w.mean.shape != (w.input_dim,) or not np.isfinite(w.projection).all():
        raise CheckpointError(f"whitening file {path}: mean and projection do not fit")
    return w
