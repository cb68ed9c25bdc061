"""Statistics of the kitti-bev representation (docs/kitti_bev.md).

python bench/bev_stats.py lifted --root data/kitti-bev --sequences 05 06 [--json OUT]
    Lifted sequences (to_generic.py's or lcpr_jax.data.bev_lift's): points a frame (mean,
    min, max), occupied pixels a frame, and the level histogram (the share of occupied
    pixels holding k = 1..10 stacked points), e.g. synthetic towns beside the real 05 / 06.

python bench/bev_stats.py images --scans ../shared/data/kitti/00/velodyne \\
        --images BEVPLACE/data/KITTI/00/imgs
    lcpr_jax.data.bev_lift.bev_occupancy of raw KITTI scans, each recipe, against BEVPlace's
    published images of the same frames (git clone zjuluolun/BEVPlace, checkout 56483fd):
    pixels that differ, occupied pixels and level shares, each a frame.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

from lcpr_jax.data.bev_lift import LEVEL, RECIPES, bev_occupancy
from lcpr_jax.data.generic import read_generic_sequence
from lcpr_jax.data.scans import read_kitti_bin


def _shares(levels: np.ndarray) -> list[float]:
    return [round(float(s), 4) for s in levels[1:] / max(1, levels[1:].sum())]


def sequence_stats(root, name: str) -> dict:
    seq = read_generic_sequence(root, name)
    points, pixels, levels = [], [], np.zeros(11, np.int64)
    for frame in seq.frames:
        xyz = np.load(frame.scan_path)
        cells = np.floor(xyz[:, :2] / 0.4).astype(np.int64)  # lifted x, y sit mid-cell
        _, per_column = np.unique(cells, axis=0, return_counts=True)
        points.append(len(xyz))
        pixels.append(len(per_column))
        levels += np.bincount(np.minimum(per_column, 10), minlength=11)
    return {
        "sequence": name,
        "frames": len(seq),
        "points_mean": float(np.mean(points)),
        "points_min": int(np.min(points)),
        "points_max": int(np.max(points)),
        "pixels_mean": float(np.mean(pixels)),
        "level_share": _shares(levels),
    }


def lifted(args) -> list[dict]:
    rows = [sequence_stats(args.root, s) for s in args.sequences]
    print("sequence  frames  points mean/min/max  pixels  level share k=1..10 (%)")
    for r in rows:
        share = " ".join(f"{100 * s:4.1f}" for s in r["level_share"])
        print(
            f"{r['sequence']:9s} {r['frames']:6d}  {r['points_mean']:6.0f} {r['points_min']:5d} "
            f"{r['points_max']:5d}     {r['pixels_mean']:6.0f}  {share}"
        )
    return rows


def images(args) -> list[dict]:
    refs = sorted(Path(args.images).glob("*.png"))
    pairs = [(Path(args.scans) / f"{r.stem}.bin", r) for r in refs]
    pairs = [(s, r) for s, r in pairs if s.is_file()]
    if not pairs:
        sys.exit(f"error: no scan of {args.scans} has an image in {args.images}")
    rows = []
    for name in ["published", *sorted(RECIPES)]:
        levels, differ, occupied = np.zeros(11, np.int64), [], []
        for scan, ref in pairs:
            truth = cv2.imread(str(ref), cv2.IMREAD_GRAYSCALE)
            image = truth if name == "published" else bev_occupancy(read_kitti_bin(scan), name)
            levels += np.bincount(np.rint(image / LEVEL).astype(np.int64).ravel(), minlength=11)
            differ.append(int((image != truth).sum()))
            occupied.append(int((image > 0).sum()))
        rows.append(
            {
                "image": name,
                "frames": len(pairs),
                "pixels_differing": float(np.mean(differ)),
                "occupied": float(np.mean(occupied)),
                "level_share": _shares(levels),
            }
        )
    print(f"{len(pairs)} frames   differing  occupied  level share k=1..10 (%)")
    for r in rows:
        share = " ".join(f"{100 * s:4.1f}" for s in r["level_share"])
        print(f"{r['image']:10s} {r['pixels_differing']:9.0f} {r['occupied']:9.0f}  {share}")
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("lifted", help="statistics of lifted generic sequences")
    p.add_argument("--root", required=True)
    p.add_argument("--sequences", nargs="+", required=True)
    p = sub.add_parser("images", help="bev_occupancy of raw scans against published images")
    p.add_argument("--scans", required=True, help="folder of KITTI .bin scans")
    p.add_argument("--images", required=True, help="folder of BEVPlace's images, same names")
    for p in sub.choices.values():
        p.add_argument("--json", default="", help="also write the rows here")
    args = parser.parse_args(argv)
    rows = lifted(args) if args.command == "lifted" else images(args)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
