"""The preprocessing cache: one folder of memory-mappable arrays per sequence.

Layout of `<cache_dir>/<sequence>_<H>x<W>_<P>p/` (the suffix keeps caches of
different input sizes apart):
  images.npy      uint8   [N, H, W, 3]  resized RGB; absent in a LiDAR-only cache, whose
                  folder is `<sequence>_<P>p` and whose meta.json says `"lidar_only": true`
  points.npy      float32 [N, P, 3]     resampled x, y, z in metres, sensor frame
  positions.npy   float64 [N, 3]        sensor position in the world, metres
  timestamps.npy  float64 [N]           seconds
  meta.json       how it was made; `complete: true` is written last, so a folder
                  without it is an interrupted run that `prepare` resumes.
  range_images.npy, range_images.json   only when a config asks (data/range_cache.py)
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lcpr_jax.data.npy import open_npy
from lcpr_jax.errors import DataError

ARRAYS = ("images", "points", "positions", "timestamps")
META = "meta.json"
# Positions and timestamps decide the ground truth and are small: meta.json keeps their
# checksums, checked on every open. Images and points are too large to hash at each open.
CHECKSUMMED = ("positions", "timestamps")


def checksums(arrays: dict) -> dict:
    """{name: sha256 of the array's bytes} for the CHECKSUMMED arrays."""
    return {
        name: hashlib.sha256(np.ascontiguousarray(arrays[name]).tobytes()).hexdigest()
        for name in CHECKSUMMED
    }


def sequence_cache_dir(
    cache_dir: str | os.PathLike,
    sequence: str,
    image_size,
    num_points,
    *,
    seed: int = 0,
    max_range: float = 0.0,
    ground_normalise: bool = False,
) -> Path:
    """Folder of one sequence's cache for the given network input size (`image_size` None:
    a LiDAR-only cache) and preparation settings.

    Settings other than the defaults get their own folder (`_seed1`, `_range30`,
    `_ground`), so two runs that differ only in them (two seeds side by side) do not
    rebuild, and write into, each other's cache; the defaults keep the plain name."""
    name = f"{sequence}_{num_points}p"
    if image_size is not None:
        height, width = image_size
        name = f"{sequence}_{height}x{width}_{num_points}p"
    if seed:
        name += f"_seed{int(seed)}"
    if max_range:
        name += f"_range{float(max_range):g}"
    if ground_normalise:
        name += "_ground"
    return Path(cache_dir) / name


@dataclass
class SequenceCache:
    """Read-only, memory-mapped view of one cached sequence."""

    path: Path
    name: str
    images: np.ndarray | None  # None: a LiDAR-only sequence (no images anywhere)
    points: np.ndarray
    positions: np.ndarray
    timestamps: np.ndarray
    meta: dict
    # float32 [N, H, W] full-scan range images, attached by data/range_cache.py when a
    # config asks for them (None otherwise).
    range_images: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    @property
    def lidar_only(self) -> bool:
        return self.images is None

    @classmethod
    def open(cls, path: str | os.PathLike) -> SequenceCache:
        """Opens and checks a cache folder: DataError naming the file when `meta.json` is
        missing or unfinished, or an array is unreadable, of another dtype or shape than
        the layout (and `meta.json`) says, or positions / timestamps are not finite."""
        path = Path(path)
        meta_file = path / META
        if not meta_file.is_file():
            raise DataError(f"cache {path}: no {META}; run `python -m lcpr_jax.data.prepare` first")
        try:
            meta = json.loads(meta_file.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise DataError(f"cache {meta_file}: unreadable ({err})") from err
        if not isinstance(meta, dict):
            raise DataError(f"cache {meta_file}: not a JSON object, expected the cache's settings")
        if not meta.get("complete"):
            raise DataError(f"cache {path}: incomplete (interrupted prepare); run prepare again")
        arrays = {"images": None}
        for name in ARRAYS:
            if name == "images" and meta.get("lidar_only"):
                continue  # a LiDAR-only cache has no images.npy
            file = path / f"{name}.npy"
            arrays[name] = open_npy(file, "cache")
        _check_layout(path, arrays, meta)
        return cls(path=path, name=str(meta.get("sequence", path.name)), meta=meta, **arrays)


def _check_layout(path: Path, arrays: dict, meta: dict) -> None:
    n = meta.get("num_frames", arrays["positions"].shape[0] if arrays["positions"].ndim else 0)
    size = meta.get("image_size")
    if not (isinstance(size, list) and len(size) == 2):
        size = [None, None]  # caches written by write_sequence_cache may not say
    want = {
        "images": (np.uint8, (n, *size, 3)),
        "points": (np.float32, (n, meta.get("num_points"), 3)),
        "positions": (np.float64, (n, 3)),
        "timestamps": (np.float64, (n,)),
    }
    for name, (dtype, shape) in want.items():
        arr = arrays[name]
        if arr is None:
            continue  # LiDAR-only: no images
        fits = arr.ndim == len(shape) and all(
            w is None or a == w for a, w in zip(arr.shape, shape, strict=True)
        )
        if arr.dtype != dtype or not fits:
            shown = tuple("?" if w is None else w for w in shape)
            raise DataError(
                f"cache {path / name}.npy: {arr.dtype} {arr.shape}, expected "
                f"{np.dtype(dtype)} {shown} (a damaged cache; delete it and run prepare again)"
            )
    # Points reach the network: a NaN there would make NaN descriptors without a word.
    # Read in blocks of frames so a large cache is checked without a copy of it.
    points = arrays["points"]
    for start in range(0, points.shape[0], 256):
        block = points[start : start + 256]
        if not np.isfinite(block).all():
            frame = start + int(np.flatnonzero(~np.isfinite(block).all(axis=(1, 2)))[0])
            raise DataError(
                f"cache {path / 'points'}.npy: frame {frame} holds NaN or inf (a damaged "
                "cache; delete it and run prepare again)"
            )
    saved = meta.get("checksums")
    for name in CHECKSUMMED:
        if not np.isfinite(arrays[name]).all():
            raise DataError(
                f"cache {path / name}.npy: holds NaN or inf (a damaged cache; delete it and "
                "run prepare again)"
            )
        if isinstance(saved, dict) and saved.get(name) != checksums(arrays)[name]:
            raise DataError(
                f"cache {path / name}.npy: its checksum differs from {META}'s (a damaged "
                "cache; delete it and run prepare again)"
            )


def write_sequence_cache(
    path: str | os.PathLike,
    images: np.ndarray,
    points: np.ndarray,
    positions: np.ndarray,
    timestamps: np.ndarray,
    meta: dict,
) -> SequenceCache:
    """Writes a whole sequence at once (tests, small sequences) and opens it; `images` None
    writes a LiDAR-only cache."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    if images is None:
        meta = {**meta, "lidar_only": True, "image_size": None}
    else:
        np.save(path / "images.npy", np.asarray(images, np.uint8))
    np.save(path / "points.npy", np.asarray(points, np.float32))
    np.save(path / "positions.npy", np.asarray(positions, np.float64))
    np.save(path / "timestamps.npy", np.asarray(timestamps, np.float64))
    arrays = {"positions": np.asarray(positions, np.float64)}
    arrays["timestamps"] = np.asarray(timestamps, np.float64)
    meta = {**meta, "num_frames": int(len(positions)), "checksums": checksums(arrays)}
    meta["complete"] = True
    tmp = path / (META + ".tmp")
    tmp.write_text(json.dumps(meta, indent=2))
    tmp.replace(path / META)
    return SequenceCache.open(path)
