"""Split one generic sequence in time into two sequences that share its files (no copy):
`<name>-train` (frames before the split) and `<name>-val` (from the split on).

  python -m lcpr_jax.data.split_generic --root data/kitti-bev --sequence 05 [--at 0.8]

Each part is a folder beside the source with its own poses.csv, whose file columns point
back into the source folder (`../05/scans/...`); a validation part so made shares no
frame with its training part.
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
from pathlib import Path

from lcpr_jax.data.generic import read_generic_sequence
from lcpr_jax.errors import ConfigError, LcprError

FILE_COLUMNS = ("scan", "image")


def split_generic(root, sequence: str, at: float = 0.8) -> tuple[str, str]:
    """Writes `<sequence>-train` and `<sequence>-val` under `root`; returns their names.

    `at` in (0, 1): the fraction of frames (in time order) in the training part.
    """
    if not 0.0 < at < 1.0:
        raise ConfigError(f"--at {at}: expected a fraction between 0 and 1")
    root = Path(root)
    read_generic_sequence(root, sequence)  # the source must read (one-sentence errors)
    text = (root / sequence / "poses.csv").read_text()
    rows = [r for r in csv.reader(io.StringIO(text, newline="")) if any(v.strip() for v in r)]
    header, body = rows[0], rows[1:]
    files = [i for i, h in enumerate(header) if h.strip().lower() in FILE_COLUMNS]
    cut = min(max(1, round(at * len(body))), len(body) - 1)
    names = (f"{sequence}-train", f"{sequence}-val")
    for name, part in zip(names, (body[:cut], body[cut:]), strict=True):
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
    args = parser.parse_args(argv)
    try:
        names = split_generic(args.root, args.sequence, args.at)
    except LcprError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    for name in names:
        print(f"wrote {Path(args.root) / name / 'poses.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
