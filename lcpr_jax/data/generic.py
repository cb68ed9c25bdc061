"""Generic folder format: any rig (USVInland, a campus collection, ...) converted to one layout.

One folder a sequence:

  <root>/<sequence>/
    poses.csv   a header line naming the columns, then one row a frame, in time order:
                  timestamp,x,y,z[,qx,qy,qz,qw],scan[,image]
                timestamp  seconds (any epoch), strictly increasing
                x, y, z    LiDAR position in one world frame, metres (used for positives)
                qx..qw     optional orientation quaternion (read and kept, not needed)
                scan       scan file, relative to <root>/<sequence>/ (e.g. scans/000000.bin)
                image      image file, relative to <root>/<sequence>/ (e.g. images/000000.png);
                           optional: a sequence without it is LiDAR-only (no images anywhere)
                Columns may come in any order; extra columns are ignored, but one spelt
                like a missing known column ("imgae") or a repeated name is refused.
    scans/      scans: .bin (float32 x, y, z, reflectance, as KITTI), .npy (float [n, >= 3],
                x, y, z first), .pcd or .ply (read with Open3D)
    images/     images: .png or .jpg (any size; grayscale is converted to RGB)

Every scan in `scans/` must have a row and every row's files must exist.
"""

from __future__ import annotations

import csv
import difflib
import io
import os
from pathlib import Path

import numpy as np

from lcpr_jax.data.frames import Frame, Sequence
from lcpr_jax.data.poses import MAX_SECONDS, check_finite, check_timestamps, read_text
from lcpr_jax.data.scans import SCAN_SUFFIXES, read_scan
from lcpr_jax.errors import DataError

REQUIRED = ("timestamp", "x", "y", "z", "scan")
QUATERNION = ("qx", "qy", "qz", "qw")
KNOWN = (*REQUIRED, *QUATERNION, "image")
# How the messages name a row's file of each column, with an example of a field.
_FILE_COLUMNS = {
    "scan": ("a scan file", "scans/000000.bin"),
    "image": ("an image file", "images/000000.png"),
}


def read_generic_sequence(
    root: str | os.PathLike,
    sequence: str,
    max_gap_factor: float = 5.0,
    allow_gaps: bool = False,
    read_images: bool = True,
) -> Sequence:
    """Lists one sequence of the generic format (see the module docstring).

    Without an `image` column, or with `read_images=False` (the column is then ignored and
    no image file is looked at), the sequence is LiDAR-only: every frame's image_path is
    None."""
    seq_dir = Path(root) / sequence
    poses_file = seq_dir / "poses.csv"
    if not poses_file.is_file():
        raise DataError(f"generic sequence {sequence}: no {poses_file}, expected the poses CSV")
    text = read_text(poses_file, "poses")
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as err:
        raise DataError(f"poses {poses_file}: not a readable CSV file ({err})") from err
    if not rows:
        raise DataError(
            f"poses {poses_file}: empty, expected a header {','.join(REQUIRED)}[,image]"
        )
    header = [h.strip().lower() for h in rows[0]]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise DataError(
            f"poses {poses_file}: header lacks {missing}, expected columns "
            "timestamp,x,y,z[,qx,qy,qz,qw],scan[,image]"
        )
    _check_header(header, poses_file)
    col = {name: header.index(name) for name in header}
    with_images = read_images and "image" in col
    has_quat = all(q in col for q in QUATERNION)
    times, positions, quats, scans, images, lines = [], [], [], [], [], []
    for number, row in enumerate(rows[1:], start=2):
        if not any(v.strip() for v in row):
            continue
        if len(row) != len(header):
            raise DataError(
                f"poses {poses_file}: line {number} has {len(row)} fields, expected "
                f"{len(header)} as the header"
            )
        try:
            times.append(float(row[col["timestamp"]]))
            positions.append([float(row[col[c]]) for c in ("x", "y", "z")])
            if has_quat:
                quats.append([float(row[col[q]]) for q in QUATERNION])
        except ValueError as err:
            raise DataError(f"poses {poses_file}: line {number} has a non-number ({err})") from err
        source = f"poses {poses_file}"
        check_finite(times[-1], source, "timestamp", number, MAX_SECONDS)
        check_finite(positions[-1], source, "position", number)
        if has_quat:
            check_finite(quats[-1], source, "quaternion", number)
        scans.append(_listed_file(row[col["scan"]], "scan", seq_dir, poses_file, number))
        images.append(
            _listed_file(row[col["image"]], "image", seq_dir, poses_file, number)
            if with_images
            else None
        )
        lines.append(number)
    if not scans:
        raise DataError(f"poses {poses_file}: no frame rows, expected one a frame")
    for scan, number in zip(scans, lines, strict=True):
        _check_file(scan, "scan", poses_file, number)
    for image, number in zip(images, lines, strict=True) if with_images else ():
        _check_file(image, "image", poses_file, number)
    scan_dir = seq_dir / "scans"
    if scan_dir.is_dir():
        listed = {s.resolve() for s in scans}
        extra = [
            p
            for p in sorted(scan_dir.iterdir())
            if p.suffix.lower() in SCAN_SUFFIXES and p.resolve() not in listed
        ]
        if extra:
            raise DataError(
                f"scans {scan_dir}: {len(extra)} scans have no row in {poses_file} "
                f"(first {extra[0].name}), expected one pose a scan"
            )
    times = np.array(times, np.float64)
    check_timestamps(times, poses_file, max_gap_factor, allow_gaps)
    positions = np.array(positions, np.float64)
    frames = [
        Frame(i, scans[i], images[i], float(times[i]), positions[i].copy())
        for i in range(len(scans))
    ]
    extra = {"quaternions": np.array(quats, np.float64)} if has_quat else {}
    return Sequence(sequence, seq_dir, "generic", frames, read_scan, extra)


def _check_header(header: list[str], poses_file: Path) -> None:
    """DataError for a header whose meaning is unsure: a repeated column, a column spelt
    like a known one the header lacks (a misspelt `image` would silently read the sequence
    LiDAR-only, a misspelt `qw` drop the orientations), or a partial quaternion."""
    repeated = sorted({h for h in header if header.count(h) > 1})
    if repeated:
        raise DataError(f"poses {poses_file}: header repeats {repeated}, expected each column once")
    lacking = [k for k in KNOWN if k not in header]
    for name in header:
        if name in KNOWN:
            continue
        close = difflib.get_close_matches(name, lacking, n=1, cutoff=0.6)
        if close:
            raise DataError(
                f"poses {poses_file}: header has column {name!r} where {close[0]!r} is "
                "expected (misspelt?); rename it, or give an extra column another name"
            )
    quaternion = [q for q in QUATERNION if q in header]
    if quaternion and len(quaternion) < len(QUATERNION):
        raise DataError(
            f"poses {poses_file}: header has {quaternion} but not "
            f"{[q for q in QUATERNION if q not in header]}, expected all of qx,qy,qz,qw or none"
        )


def _listed_file(field: str, kind: str, seq_dir: Path, poses_file: Path, number: int) -> Path:
    """The file a row's `kind` column ("scan" or "image") names, relative to `seq_dir`;
    DataError naming the line when the field is empty (it would name the folder itself)."""
    name = field.strip()
    if not name:
        what, example = _FILE_COLUMNS[kind]
        raise DataError(
            f"poses {poses_file}: line {number} has an empty {kind} field, expected {what} "
            f"relative to {seq_dir} (e.g. {example})"
        )
    return seq_dir / name


def _check_file(path: Path, kind: str, poses_file: Path, number: int) -> None:
    """DataError when the `kind` file that line `number` of `poses_file` names is missing or
    a folder."""
    if path.is_dir():
        raise DataError(
            f"{kind} {path}: is a folder, expected {_FILE_COLUMNS[kind][0]} "
            f"(line {number} of {poses_file})"
        )
    if not path.is_file():
        hint = "has a pose for it (expected one scan a pose)" if kind == "scan" else "names it"
        raise DataError(f"{kind} {path}: file not found, but line {number} of {poses_file} {hint}")
