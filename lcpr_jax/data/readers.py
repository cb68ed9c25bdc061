"""Which reader reads which `data.format`: an explicit table, no registry magic."""

from __future__ import annotations

import os
from pathlib import Path

from lcpr_jax.data.frames import Sequence
from lcpr_jax.data.generic import read_generic_sequence
from lcpr_jax.data.kitti import read_kitti_sequence
from lcpr_jax.data.nclt import read_nclt_sequence
from lcpr_jax.errors import ConfigError, DataError

# The synthetic world is written in the KITTI odometry layout, so it reads as KITTI.
READERS = {
    "kitti": read_kitti_sequence,
    "synthetic": read_kitti_sequence,
    "nclt": read_nclt_sequence,
    "generic": read_generic_sequence,
}


def _sequence_folders(format: str, root: Path) -> tuple[Path, list[str]] | None:
    """(where sequences of `format` live, the names found there); None for NCLT, whose
    sessions may sit in several places (its reader lists every place it looked)."""
    if format == "nclt":
        return None
    where = root / "sequences" if format in ("kitti", "synthetic") else root
    try:
        names = sorted(p.name for p in where.iterdir() if p.is_dir() and p.name != "cache")
    except OSError:
        names = []
    if format == "generic":
        names = [n for n in names if (where / n / "poses.csv").is_file()]
    return where, names


def check_sequence_exists(format: str, root: str | os.PathLike, sequence: str) -> None:
    """DataError listing the sequences found when `sequence` has no folder under `root`."""
    found = _sequence_folders(format, Path(root))
    if found is None:
        return
    where, names = found
    if (where / sequence).is_dir():
        return
    listed = ", ".join(repr(n) for n in names) if names else "none"
    raise DataError(
        f"{format} sequence {sequence!r}: no folder {where / sequence}; the sequences found in "
        f"{where} are {listed}"
    )


def read_sequence(
    format: str,
    root: str | os.PathLike,
    sequence: str,
    max_gap_factor: float = 5.0,
    allow_gaps: bool = False,
    read_images: bool = True,
) -> Sequence:
    """Lists and checks one sequence of `format` ("kitti", "synthetic", "nclt", "generic").

    `read_images=False` lists it LiDAR-only (no image is needed or read); a generic
    sequence without an `image` column is LiDAR-only either way.
    """
    try:
        reader = READERS[format]
    except KeyError:
        raise ConfigError(
            f"data.format {format!r}: unknown, expected one of {sorted(READERS)}"
        ) from None
    check_sequence_exists(format, root, str(sequence))
    return reader(
        root,
        str(sequence),
        max_gap_factor=max_gap_factor,
        allow_gaps=allow_gaps,
        read_images=read_images,
    )


def read_configured_sequence(data_config, sequence: str, read_images: bool | None = None):
    """`read_sequence` with the format, root and time-gap settings of `data_config`;
    `read_images` None: as `data.lidar_only` says."""
    if read_images is None:
        read_images = not bool(data_config.get("lidar_only", False))
    return read_sequence(
        data_config.format,
        data_config.root,
        sequence,
        max_gap_factor=float(data_config.get("max_gap_factor", 5.0)),
        allow_gaps=bool(data_config.get("allow_time_gaps", False)),
        read_images=read_images,
    )
