"""The preprocessing cache: one folder of memory-mappable arrays per sequence.

Layout of `<cache_dir>/<sequence>_<H>x<W>_<P>p/` (the suffix keeps caches of
different input sizes apart):
  images.npy      uint8   [N, H, W, 3]  resized RGB
  points.npy      float32 [N, P, 3]     resampled x, y, z in metres, sensor frame
  positions.npy   float64 [N, 3]        sensor position in the world, metres
  timestamps.npy  float64 [N]           seconds
  meta.json       how it was made; `complete: true` is written last, so a folder
                  without it is an interrupted run that `prepare` resumes.
  range_images.npy, range_images.json   only when a config asks (data/range_cache.py)
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lcpr_jax.errors import DataError

ARRAYS = ("images", "points", "positions", "timestamps")
META = "meta.json"


def sequence_cache_dir(cache_dir: str | os.PathLike, sequence: str, image_size, num_points) -> Path:
    """Folder of one sequence's cache for the given network input size."""
    height, width = image_size
    return Path(cache_dir) / f"{sequence}_{height}x{width}_{num_points}p"


@dataclass
class SequenceCache:
    """Read-only, memory-mapped view of one cached sequence."""

    path: Path
    name: str
    images: np.ndarray
    points: np.ndarray
    positions: np.ndarray
    timestamps: np.ndarray
    meta: dict
    # float32 [N, H, W] full-scan range images, attached by data/range_cache.py when a
    # config asks for them (None otherwise).
    range_images: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    @classmethod
    def open(cls, path: str | os.PathLike) -> SequenceCache:
        path = Path(path)
        meta_file = path / META
        if not meta_file.is_file():
            raise DataError(f"cache {path}: no {META}; run `python -m lcpr_jax.data.prepare` first")
        try:
            meta = json.loads(meta_file.read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise DataError(f"cache {meta_file}: unreadable ({err})") from err
        if not meta.get("complete"):
            raise DataError(f"cache {path}: incomplete (interrupted prepare); run prepare again")
        arrays = {}
        for name in ARRAYS:
            file = path / f"{name}.npy"
            try:
                arrays[name] = np.load(file, mmap_mode="r")
            except (OSError, ValueError) as err:
                raise DataError(f"cache {file}: unreadable ({err})") from err
        n = arrays["positions"].shape[0]
        for name, arr in arrays.items():
            if arr.shape[0] != n:
                raise DataError(f"cache {path / name}.npy: {arr.shape[0]} rows, expected {n}")
        return cls(path=path, name=meta.get("sequence", path.name), meta=meta, **arrays)


def write_sequence_cache(
    path: str | os.PathLike,
    images: np.ndarray,
    points: np.ndarray,
    positions: np.ndarray,
    timestamps: np.ndarray,
    meta: dict,
) -> SequenceCache:
    """Writes a whole sequence at once (tests, small sequences) and opens it."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    np.save(path / "images.npy", np.asarray(images, np.uint8))
    np.save(path / "points.npy", np.asarray(points, np.float32))
    np.save(path / "positions.npy", np.asarray(positions, np.float64))
    np.save(path / "timestamps.npy", np.asarray(timestamps, np.float64))
    meta = {**meta, "num_frames": int(len(positions)), "complete": True}
    tmp = path / (META + ".tmp")
    tmp.write_text(json.dumps(meta, indent=2))
    tmp.replace(path / META)
    return SequenceCache.open(path)
