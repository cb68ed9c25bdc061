"""NCLT reader: packed `velodyne_sync/<utime>.bin`, `lb3/Cam5/<utime>.tiff`, ground-truth CSV.

Scan and image file names are timestamps in microseconds. Each scan gets the
ground-truth row (utime, x, y, z, roll, pitch, yaw) and the Cam5 image nearest in time.
Both the extracted download layout (`velodyne_data/<date>/velodyne_sync`,
`images/<date>/lb3/Cam5`, `ground_truth/groundtruth_<date>.csv`) and one folder a
session (`<date>/velodyne_sync`, `<date>/lb3/Cam5`, `<date>/groundtruth_<date>.csv`) work.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from lcpr_jax.data.frames import Frame, Sequence
from lcpr_jax.data.poses import (
    MAX_COORDINATE,
    check_finite,
    check_timestamps,
    nearest_indices,
    read_text,
)
from lcpr_jax.data.scans import read_nclt_bin
from lcpr_jax.errors import DataError


def _first_existing(candidates: list[Path], what: str, date: str) -> Path:
    for path in candidates:
        if path.exists():
            return path
    tried = ", ".join(str(p) for p in candidates)
    raise DataError(f"NCLT session {date}: no {what}, expected one of {tried}")


def _utimes(files: list[Path], folder: Path) -> np.ndarray:
    try:
        return np.array([int(f.stem) for f in files], np.int64)
    except (ValueError, OverflowError) as err:
        raise DataError(
            f"NCLT folder {folder}: a file name is not a timestamp in microseconds ({err})"
        ) from err


def _list_images(img_dir: Path) -> tuple[list[Path], np.ndarray]:
    """The session's images sorted by time, and their int64 `[M]` microseconds."""
    images = sorted(
        [p for p in img_dir.iterdir() if p.suffix.lower() in (".tiff", ".tif", ".png", ".jpg")],
        key=lambda p: p.stem,
    )
    if not images:
        raise DataError(f"NCLT images {img_dir}: no image file, expected one a scan")
    image_us = _utimes(images, img_dir)
    order = np.argsort(image_us, kind="stable")
    return [images[i] for i in order], image_us[order]


def read_groundtruth(path: str | os.PathLike) -> np.ndarray:
    """NCLT ground-truth CSV -> float64 `[M, 7]` (utime, x, y, z, roll, pitch, yaw), sorted.

    Rows with NaN or inf are dropped: silently at the start of the file (NCLT's first rows
    often are NaN), with a warning elsewhere."""
    path = Path(path)
    rows, numbers = [], []
    text = read_text(path, "NCLT ground truth")
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.strip().split(",")
        if not line.strip() or (number == 1 and not fields[0].strip().lstrip("-").isdigit()):
            continue  # blank line or a header
        try:
            values = [float(v) for v in fields]
        except ValueError:
            values = []
        if len(values) != 7:
            raise DataError(
                f"NCLT ground truth {path}: line {number} ({line.strip()[:40]!r}) is not 7 "
                "numbers, expected utime, x, y, z, roll, pitch, yaw"
            )
        rows.append(values)
        numbers.append(number)
    gt = np.array(rows, np.float64).reshape(-1, 7)
    finite = np.isfinite(gt).all(axis=1)
    leading = np.cumprod(~finite).astype(bool)  # the NaN rows NCLT starts with
    dropped = np.flatnonzero(~finite & ~leading)
    if dropped.size:
        warnings.warn(
            f"NCLT ground truth {path}: {dropped.size} rows with NaN or inf dropped "
            f"(first line {numbers[dropped[0]]})",
            stacklevel=2,
        )
    numbers = np.array(numbers, np.int64)[finite]
    gt = gt[finite]
    if len(gt) == 0:
        raise DataError(f"NCLT ground truth {path}: no finite row, expected poses")
    big = np.flatnonzero((np.abs(gt[:, 1:4]) > MAX_COORDINATE).any(axis=1))
    if big.size:
        check_finite(gt[big[0], 1:4], f"NCLT ground truth {path}", "position", numbers[big[0]])
    order = np.argsort(gt[:, 0], kind="stable")
    return gt[order]


def read_nclt_sequence(
    root: str | os.PathLike,
    date: str,
    camera: str = "Cam5",
    max_time_offset_s: float = 0.1,
    max_gap_factor: float = 5.0,
    allow_gaps: bool = False,
    read_images: bool = True,
) -> Sequence:
    """Lists one NCLT session (e.g. `2012-01-15`).

    `read_images=False` lists it LiDAR-only: no camera folder is needed or read (every
    frame's image_path is None).

    Scans before the first or after the last ground-truth row are dropped with a warning;
    a scan whose nearest ground-truth row or image is more than `max_time_offset_s` away
    raises DataError.
    """
    root = Path(root)
    velo_dir = _first_existing(
        [root / date / "velodyne_sync", root / "velodyne_data" / date / "velodyne_sync"],
        "velodyne_sync folder",
        date,
    )
    img_dir = None
    if read_images:
        img_dir = _first_existing(
            [root / date / "lb3" / camera, root / "images" / date / "lb3" / camera],
            f"lb3/{camera} image folder",
            date,
        )
    gt_file = _first_existing(
        [
            root / date / f"groundtruth_{date}.csv",
            root / f"groundtruth_{date}.csv",
            root / "ground_truth" / f"groundtruth_{date}.csv",
        ],
        "ground-truth CSV",
        date,
    )
    scans = sorted(velo_dir.glob("*.bin"), key=lambda p: p.stem)
    if not scans:
        raise DataError(f"NCLT scans {velo_dir}: no .bin file, expected one a frame")
    images, image_us = _list_images(img_dir) if read_images else ([], None)
    scan_us = _utimes(scans, velo_dir)
    gt = read_groundtruth(gt_file)

    inside = (scan_us >= gt[0, 0]) & (scan_us <= gt[-1, 0])
    if not inside.any():
        raise DataError(
            f"NCLT ground truth {gt_file}: covers no scan of {velo_dir}, expected the same session"
        )
    if not inside.all():
        warnings.warn(
            f"NCLT session {date}: {int((~inside).sum())} scans outside the ground-truth time "
            f"span of {gt_file} were dropped",
            stacklevel=2,
        )
        scans = [s for s, keep in zip(scans, inside, strict=True) if keep]
        scan_us = scan_us[inside]
    times = scan_us * 1e-6
    gt_idx = nearest_indices(scan_us.astype(np.float64), gt[:, 0])
    gt_off = np.abs(gt[gt_idx, 0] - scan_us) * 1e-6
    checks = [(gt_off, "ground-truth row", gt_file)]
    if read_images:
        img_idx = nearest_indices(scan_us.astype(np.float64), image_us.astype(np.float64))
        checks.append((np.abs(image_us[img_idx] - scan_us) * 1e-6, "image", img_dir))
        frame_images = [images[j] for j in img_idx]
    else:
        frame_images = [None] * len(scans)  # LiDAR-only
    for offsets, what, where in checks:
        bad = np.flatnonzero(offsets > max_time_offset_s)
        if bad.size:
            i = int(bad[0])
            raise DataError(
                f"NCLT scan {scans[i]}: the nearest {what} in {where} is {offsets[i]:.3f} s away, "
                f"expected within {max_time_offset_s:g} s ({bad.size} scans like this)"
            )
    check_timestamps(times, velo_dir, max_gap_factor, allow_gaps)
    frames = [
        Frame(i, scan, frame_images[i], float(times[i]), gt[gt_idx[i], 1:4].copy())
        for i, scan in enumerate(scans)
    ]
    return Sequence(
        name=date,
        root=velo_dir.parent,
        format="nclt",
        frames=frames,
        read_scan=read_nclt_bin,
        extra={"groundtruth": gt_file},
    )
