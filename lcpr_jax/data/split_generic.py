"""Split one generic sequence in time into two sequences that share its files (no copy):
`<name>-train` (frames before the split) and `<name>-val` (from the split on).

  python -m lcpr_jax.data.split_generic --root data/kitti-bev --sequence 05 [--at 0.8]
      [--exclude-within 25 --train-name 05-train-x25]

Each part is a folder beside the source with its own poses.csv, whose file columns point
back into the source folder (`../05/scans/...`); a validation part so made shares no
frame with its training part. It may share places, though: a route that revisits streets
puts training frames a few metres from validation ones. `--exclude-within R` drops from the
training part every frame within R metres (x, y) of a validation frame, so validation
scores places the network never trained on; the training part then has time gaps (train
it with data.allow_time_gaps).

The two names are plain folder names beside the source. A folder of that name may exist
only when it is empty or an earlier split of the same source (every file of its
poses.csv in `../<sequence>/`): that poses.csv is replaced, anything else is refused, so
no other sequence is overwritten. Both outputs are checked before either is written, and
each poses.csv is replaced whole (written beside it, then renamed).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import os
import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from lcpr_jax.data.generic import read_generic_sequence
from lcpr_jax.errors import ConfigError, LcprError, OutputError

FILE_COLUMNS = ("scan", "image")
PARTIAL = ".poses.csv.partial"  # a part's poses.csv while it is written


def _check_name(name: str, option: str) -> None:
    """ConfigError unless `name` is a plain folder name: a part lives beside its source,
    and its poses.csv's `../<sequence>/` paths resolve only from there."""
    seps = {os.sep, os.altsep or os.sep, "/"}
    if name in (".", "..") or any(sep in name for sep in seps) or "\0" in name:
        raise ConfigError(
            f"{option} {name!r}: expected a plain folder name (no path separator, not "
            "'.' or '..'); the part is written beside the source sequence"
        )


def _csv_rows(path: Path) -> list[list[str]]:
    """The non-blank rows of the poses CSV `path`, header first."""
    rows = csv.reader(io.StringIO(path.read_text(), newline=""))
    return [r for r in rows if any(v.strip() for v in r)]


def _file_columns(header: list[str]) -> list[int]:
    return [i for i, h in enumerate(header) if h.strip().lower() in FILE_COLUMNS]


def _file_fields(path: Path) -> list[str] | None:
    """The file columns' fields of the poses CSV `path`, or None when it is not one."""
    try:
        rows = _csv_rows(path)
    except (OSError, UnicodeDecodeError, csv.Error):
        return None
    if not rows:
        return None
    files = _file_columns(rows[0])
    return [r[i].strip() for r in rows[1:] for i in files if i < len(r)]


def _check_target(out: Path, sequence: str, option: str) -> None:
    """OutputError naming `option` unless `out` is missing, an empty folder, or an earlier
    split of `sequence` (a poses.csv whose every file lies in ../<sequence>/): its poses.csv
    is the only thing replaced, so nothing but a listing of the same source's frames is
    lost."""
    label = f"{option} {out.name}: {out}"
    if not os.path.lexists(out):
        return
    if not out.is_dir():
        raise OutputError(f"{label} exists and is not a folder; choose another name")
    try:
        entries = {p.name for p in out.iterdir()} - {PARTIAL}  # PARTIAL: a run cut short
    except OSError as err:
        raise OutputError(f"{label} cannot be read ({err.strerror or err})") from None
    if not entries:
        return
    fields = _file_fields(out / "poses.csv")
    if not fields or not all(f.startswith(f"../{sequence}/") for f in fields):
        raise OutputError(
            f"{label} exists and is not an earlier split of {sequence} (its poses.csv does "
            f"not list files in ../{sequence}/ only); choose another name or remove it"
        )


def _write_parts(parts: dict[Path, str]) -> None:
    """Writes each folder's poses.csv text: all beside their targets first, then renamed
    over them, so a failure leaves every earlier poses.csv as it was (and no folder made)."""
    made, partial = [], []
    try:
        for out, text in parts.items():
            if not out.exists():
                out.mkdir()
                made.append(out)
            partial.append(out / PARTIAL)
            partial[-1].write_text(text)
    except OSError as err:
        for path in partial:
            path.unlink(missing_ok=True)
        for path in made:
            with contextlib.suppress(OSError):
                path.rmdir()
        raise OutputError(
            f"split output {out}: cannot write there ({err.strerror or err})"
        ) from None
    for path in partial:
        os.replace(path, path.parent / "poses.csv")


def split_generic(
    root,
    sequence: str,
    at: float = 0.8,
    exclude_within: float = 0.0,
    train_name: str = "",
    val_name: str = "",
) -> tuple[str, str]:
    """Writes `<sequence>-train` and `<sequence>-val` under `root`; returns their names.

    `at` in (0, 1): the fraction of frames (in time order) in the training part.
    `exclude_within` > 0: training frames within this many metres (x, y) of any validation
    frame are left out of the training part. `train_name`, `val_name`: other folder names
    (plain names; an existing folder must be an earlier split of `sequence`, or empty).
    """
    if not 0.0 < at < 1.0:
        raise ConfigError(f"--at {at}: expected a fraction between 0 and 1")
    if not exclude_within >= 0.0:
        raise ConfigError(f"--exclude-within {exclude_within}: expected metres >= 0")
    names = (train_name or f"{sequence}-train", val_name or f"{sequence}-val")
    options = ("--train-name", "--val-name")
    for given, option in zip((train_name, val_name), options, strict=True):
        # A default name is the source's plus a suffix: the source must be plain then.
        _check_name(given or sequence, option if given else "--sequence")
    if len(set(names)) < 2 or sequence in names:
        raise ConfigError(
            f"split names {names}: expected two names that differ from each other and "
            f"from the source {sequence!r}"
        )
    root = Path(root)
    # The source must read (one-sentence errors); it supplies the frames' positions.
    source = read_generic_sequence(root, sequence)
    rows = _csv_rows(root / sequence / "poses.csv")
    header, body = rows[0], rows[1:]
    if len(body) < 2:
        raise ConfigError(
            f"sequence {sequence}: {len(body)} frame, expected at least 2 to split (a "
            "frame for each part)"
        )
    files = _file_columns(header)
    cut = min(max(1, round(at * len(body))), len(body) - 1)
    for name, option in zip(names, options, strict=True):
        _check_target(root / name, sequence, option)  # both, before either is written
    train = body[:cut]
    if exclude_within > 0:
        xy = np.array([f.position[:2] for f in source.frames])
        dist, _ = cKDTree(xy[cut:]).query(xy[:cut])
        train = [row for row, d in zip(train, dist, strict=True) if d > exclude_within]
        if not train:
            raise ConfigError(
                f"--exclude-within {exclude_within}: every training frame of {sequence} lies "
                "within that distance of a validation frame; use a smaller distance"
            )
    parts = {}
    for name, part in zip(names, (train, body[cut:]), strict=True):
        lines = io.StringIO()
        writer = csv.writer(lines, lineterminator="\n")
        writer.writerow(header)
        for row in part:
            row = list(row)
            for i in files:
                row[i] = f"../{sequence}/{row[i].strip()}"
            writer.writerow(row)
        parts[root / name] = lines.getvalue()
    _write_parts(parts)
    return names


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m lcpr_jax.data.split_generic", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--root", required=True, help="folder of generic sequences")
    parser.add_argument("--sequence", required=True, help="e.g. 05")
    parser.add_argument("--at", type=float, default=0.8, help="fraction of frames for training")
    parser.add_argument(
        "--exclude-within",
        type=float,
        default=0.0,
        help="metres: leave training frames this close to a validation frame out (0: keep all)",
    )
    parser.add_argument("--train-name", default="", help="default <sequence>-train")
    parser.add_argument("--val-name", default="", help="default <sequence>-val")
    args = parser.parse_args(argv)
    try:
        names = split_generic(
            args.root, args.sequence, args.at, args.exclude_within, args.train_name, args.val_name
        )
    except LcprError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for name in names:
        print(f"wrote {Path(args.root) / name / 'poses.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
