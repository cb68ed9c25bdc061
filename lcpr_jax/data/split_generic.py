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
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from lcpr_jax.data.generic import read_generic_sequence
from lcpr_jax.errors import ConfigError, LcprError

FILE_COLUMNS = ("scan", "image")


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
    frame are left out of the training part. `train_name`, `val_name`: other folder names.
    """
    if not 0.0 < at < 1.0:
        raise ConfigError(f"--at {at}: expected a fraction between 0 and 1")
    if not exclude_within >= 0.0:
        raise ConfigError(f"--exclude-within {exclude_within}: expected metres >= 0")
    root = Path(root)
    # The source must read (one-sentence errors); it supplies the frames' positions.
    source = read_generic_sequence(root, sequence)
    text = (root / sequence / "poses.csv").read_text()
    rows = [r for r in csv.reader(io.StringIO(text, newline="")) if any(v.strip() for v in r)]
    header, body = rows[0], rows[1:]
    files = [i for i, h in enumerate(header) if h.strip().lower() in FILE_COLUMNS]
    cut = min(max(1, round(at * len(body))), len(body) - 1)
    names = (train_name or f"{sequence}-train", val_name or f"{sequence}-val")
    if len(set(names)) < 2 or sequence in names:
        raise ConfigError(
            f"split names {names}: expected two names that differ from each other and "
            f"from the source {sequence!r}"
        )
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
    for name, part in zip(names, (train, body[cut:]), strict=True):
        out = root / name
        out.mkdir(exist_ok=True)
        lines = io.StringIO()
        writer = csv.writer(lines, lineterminator="\n")
        writer.writerow(header)
        for row in part:
            row = list(row)
            for i in files:
                row[i] = f"../{sequence}/{row[i].strip()}"
            writer.writerow(row)
        (out / "poses.csv").write_text(lines.getvalue())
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
