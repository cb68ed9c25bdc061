"""The kitti-bev representation of any scan: BEVPlace's bird's-eye-view occupancy image, and
that image lifted back into stacked points as ../shared/data/kitti-bev/to_generic.py does.

  python -m lcpr_jax.data.bev_lift --root data/cross_scene --sequences 00 01 02 \\
      --out data/synthetic-bev [--prefix syn-] [--every N]

reads KITTI-layout sequences (the synthetic world's, or KITTI odometry's) LiDAR-only with the
project's reader and writes each as a LiDAR-only sequence of the generic format,
`OUT/<prefix><seq>/{poses.csv,scans/*.npy}`, as to_generic.py writes kitti-bev 05 and 06:
poses.csv is `timestamp,x,y,z,qx,qy,qz,qw,scan` (the LiDAR poses, the sequence's own
timestamps) and each scan is `lift(bev_occupancy(scan))`, float32 [n, 3].

`bev_occupancy(points, recipe)` makes the 151 x 151 image two ways. Both start from BEVPlace's
`data/gen_bev_images.py` (zjuluolun/BEVPlace, commit 56483fd, the commit whose `data/KITTI`
images kitti-bev holds):
  1. points with |x|, |y| or |z| >= 25 m are dropped (strict `< 25`, on float32);
  2. Open3D's `voxel_down_sample`: a voxel grid anchored at the cloud's minimum bound minus
     half a voxel, one point (the centroid) a voxel (reimplemented here in NumPy,
     bit-identical to Open3D 0.20 for cubic voxels; a test compares them);
  3. each centroid counts once in the pixel (row, col) = (75 - int(x / 0.4), 75 - int(y / 0.4)),
     int() truncating toward zero: rows run forward-to-back (a point ahead lands in an
     upper row), columns left-to-right (a point on the left lands in a left column);
     a pixel's count stops at 10;
  4. counts times 10, divided by the image's largest and times 255 (a level k is k * 25.5
     when some column reaches 10, k / max * 255 otherwise), rounded as cv2.imwrite stores a
     float image (half to even).
recipe "code" is that file as written (0.4 m cubic voxels; before step 4, counts <= 1
become 0, which drops the ground's single-voxel columns). recipe "images" (the default)
is what the published images show instead, fitted on the 8 raw KITTI 00 scans of
../shared/data/kitti against BEVPlace's images of the same frames: 0.4 x 0.4 x 0.2 m voxels,
points less than 0.43 m above the road (z <= -1.3 m) dropped before step 2, and no
single-voxel drop. The published images keep single-voxel columns (level 26, k = 1, is
their commonest level: 27 % of occupied pixels in 00, 29-31 % in 05 / 06, impossible
after the code's drop) yet show no ground, and 5-12 % of their occupied pixels reach the
cap of 10, which 0.4 m voxels rarely give within 25 m of an HDL-64 (about 1 %);
"images" gives the level shares 27 19 12 9 7 5 4 4 3 9 % (k = 1..10) where the images have
27 19 14 10 7 6 4 3 2 8 % and "code" 0 51 18 12 8 5 3 2 1 1 %, and 1424 occupied pixels a
frame where they have 1348 ("code": 1616). Neither reproduces the images pixel for pixel
(983 of 22801 pixels differ a frame; "code": 1733), so the process that made
them is not known exactly: compare statistics, not pixels (`bench/bev_stats.py images`).
Where the published images and the code at 56483fd disagree, the images won: that file
spans +-40 m (201 x 201 pixels) and takes floor(x / 0.4); the images are 151 x 151 (+-30 m,
centre pixel 75) and never use row or column 138, which floor would fill (x in [-25, -24.8)),
so they were made with the int() of the file's earlier version (BEVPlace dcac938d, which
voxelised with Python-PCL).

`lift` is to_generic.py's `lift`: a pixel of level k (rint(level / 25.5)) becomes k points at
its cell centre x = (75 - row + 0.5) * 0.4, y = (75 - col + 0.5) * 0.4, stacked from the
ground up, z = GROUND + (j + 0.5) * 0.4 for j < k; GROUND = -1.73 m, the height of KITTI's
Velodyne and of the synthetic LiDAR (lcpr_jax/data/synthetic/calib.py's LIDAR_HEIGHT) above
the road. (With int() rows, a pixel behind the sensor, row > 75, holds x in
((75 - row - 1) * 0.4, (75 - row) * 0.4], so its lifted points sit 0.4 m ahead of that cell's
centre, and row 75 spans 0.8 m: kitti-bev's lifted 05 / 06 have this shift, and so does
anything lifted here.)
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from lcpr_jax.data.readers import read_sequence
from lcpr_jax.errors import ConfigError, DataError, LcprError, replace_entries, writable_dir

CELL = 0.4  # metres: pixel size, and the voxels' x, y edge
CENTRE = 75  # pixel index of 0 m
SIZE = 2 * CENTRE + 1  # 151 pixels a side
CROP = 25.0  # metres: |x|, |y|, |z| kept below this
MAX_COUNT = 10  # voxels a column counts at most
LEVEL = 25.5  # grey level of one voxel when some column reaches MAX_COUNT
GROUND = -1.73  # metres: the road below the LiDAR (KITTI's and the synthetic world's)
# recipe -> (voxel edges x, y, z in metres; points kept above this z; counts <= 1 dropped)
RECIPES = {
    "images": ((CELL, CELL, 0.2), -1.3, False),  # fitted to the published images
    "code": ((CELL, CELL, CELL), -np.inf, True),  # BEVPlace's gen_bev_images.py as written
}


def voxel_down_sample(points: np.ndarray, voxel) -> np.ndarray:
    """Open3D's `PointCloud.voxel_down_sample(voxel)`: float64 `[m, 3]` centroids, one an
    occupied voxel of a grid anchored at the cloud's minimum bound minus half a voxel (in an
    order of its own). `voxel`: one edge, or three (x, y, z), which Open3D does not offer."""
    q = np.asarray(points, np.float64)[:, :3]
    if len(q) == 0:
        return np.zeros((0, 3), np.float64)
    edges = np.broadcast_to(np.asarray(voxel, np.float64), (3,))
    index = np.floor((q - (q.min(axis=0) - edges * 0.5)) / edges).astype(np.int64)
    dims = index.max(axis=0) + 1
    key = (index[:, 2] * dims[1] + index[:, 1]) * dims[0] + index[:, 0]
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.stack([np.bincount(inverse, q[:, d]) for d in range(3)], axis=1)
    return sums / counts[:, None]


def _recipe(recipe: str):
    try:
        return RECIPES[recipe]
    except KeyError:
        raise ConfigError(
            f"kitti-bev recipe {recipe!r}: unknown, expected one of {sorted(RECIPES)}"
        ) from None


def bev_counts(points: np.ndarray, recipe: str = "images") -> np.ndarray:
    """int64 `[151, 151]`: each pixel's count of occupied voxels (steps 1-3 of the module
    docstring, with the recipe's voxels and height cut), capped at 10."""
    voxel, z_above, _ = _recipe(recipe)
    xyz = np.asarray(points)[:, :3].astype(np.float32)
    xyz = xyz[(np.abs(xyz) < CROP).all(axis=1) & (xyz[:, 2] > z_above)]
    centroids = voxel_down_sample(xyz, voxel)
    rows = CENTRE - np.trunc(centroids[:, 0] / CELL).astype(np.int64)
    cols = CENTRE - np.trunc(centroids[:, 1] / CELL).astype(np.int64)
    counts = np.bincount(rows * SIZE + cols, minlength=SIZE * SIZE).reshape(SIZE, SIZE)
    return np.minimum(counts, MAX_COUNT)


def bev_occupancy(points: np.ndarray, recipe: str = "images") -> np.ndarray:
    """uint8 `[151, 151]`: the kitti-bev image of a scan (float `[n, >= 3]`, x forward, y left,
    z up, metres, LiDAR frame) by `recipe` ("images" or "code", module docstring). An image
    with no count left is all zero."""
    drop_single = _recipe(recipe)[2]
    counts = bev_counts(points, recipe)
    if drop_single:
        counts[counts <= 1] = 0
    scaled = (counts * 10).astype(np.float64)
    top = scaled.max()
    if top == 0:
        return np.zeros((SIZE, SIZE), np.uint8)
    return np.clip(np.rint(scaled / top * 255), 0, 255).astype(np.uint8)


def lift(image: np.ndarray) -> np.ndarray:
    """float32 `[n, 3]`: a kitti-bev image lifted into points as to_generic.py lifts it (a
    pixel of level k: k points stacked from GROUND, 0.4 m apart, at the cell's centre)."""
    levels = np.rint(np.asarray(image).astype(np.float32) / LEVEL).astype(np.int64)
    rows, cols = np.nonzero(levels)
    k = levels[rows, cols]
    x = (CENTRE - rows + 0.5) * CELL
    y = (CENTRE - cols + 0.5) * CELL
    reps = np.repeat(np.arange(len(k)), k)
    j = np.arange(len(reps)) - np.repeat(np.cumsum(k) - k, k)
    z = GROUND + (j + 0.5) * CELL
    return np.stack([x[reps], y[reps], z], axis=1).astype(np.float32)


def _quaternion(rotation: np.ndarray) -> np.ndarray:
    """3x3 rotation -> (qx, qy, qz, qw)."""
    return Rotation.from_matrix(rotation).as_quat()


def convert_sequence(
    root,
    sequence: str,
    out_root,
    name: str = "",
    every: int = 1,
    overwrite: bool = False,
    progress: bool = True,
    recipe: str = "images",
) -> Path:
    """Writes `out_root/<name or sequence>/` (a LiDAR-only generic sequence: poses.csv and
    scans/*.npy) from the KITTI-layout `root/sequences/<sequence>`; returns that folder.

    The sequence is built in a hidden folder (in the old one with `overwrite`, else beside
    it) and moved into place once every frame is written: DataError naming the file for a
    sequence or scan the reader rejects, or a scan whose image is empty, leaves no new
    folder and (with `overwrite`) the old poses.csv and scans/ as they were."""
    _recipe(recipe)
    if every < 1:
        raise ConfigError(f"--every {every}: expected a whole number of frames >= 1")
    seq = read_sequence("kitti", root, sequence, read_images=False)
    out = Path(out_root) / (name or sequence)
    if os.path.lexists(out):
        if not out.is_dir():
            raise ConfigError(f"output {out}: exists and is not a folder; remove it")
        if not overwrite:
            raise ConfigError(
                f"output {out}: already exists; remove it or pass --overwrite to replace "
                "its poses.csv and scans/"
            )
    # Built in the folder it replaces, or beside the one it makes: the moves are renames
    # on one disk (also where `out` is a link to another).
    home = writable_dir(out, "output") if out.exists() else writable_dir(out_root, "--out")
    partial = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=home))
    try:
        _write_sequence(seq, partial, recipe, every, progress, f"{sequence} -> {out.name}")
        (partial / "old").mkdir()  # where the replaced files go, deleted with `partial`
        # poses.csv out first and in last: it never lists scans that are not there.
        replace_entries(partial, out, partial / "old", ("poses.csv", "scans"), "output")
    finally:
        shutil.rmtree(partial, ignore_errors=True)
    return out


def _write_sequence(seq, out: Path, recipe: str, every: int, progress: bool, desc: str) -> None:
    """Writes `out/scans/*.npy` and then `out/poses.csv`: every `every`-th frame of `seq`."""
    (out / "scans").mkdir()
    poses = seq.extra["lidar_poses"]
    lines = io.StringIO()
    writer = csv.writer(lines, lineterminator="\n")
    writer.writerow(["timestamp", "x", "y", "z", "qx", "qy", "qz", "qw", "scan"])
    frames = seq.frames[::every]
    for frame in tqdm(frames, desc=desc, unit="frame", disable=not progress):
        image = bev_occupancy(seq.read_scan(frame.scan_path), recipe)
        points = lift(image)
        if len(points) == 0:
            raise DataError(
                f"scan {frame.scan_path}: its kitti-bev image (recipe {recipe!r}) is empty, no "
                f"voxel within {CROP:g} m counts (expected a LiDAR scan of a place)"
            )
        scan = f"scans/{frame.scan_path.stem}.npy"
        np.save(out / scan, points)
        pose = poses[frame.index]
        values = (*pose[:3, 3], *_quaternion(pose[:3, :3]))
        writer.writerow([f"{frame.timestamp:.6f}", *(f"{v:.6f}" for v in values), scan])
    (out / "poses.csv").write_text(lines.getvalue())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m lcpr_jax.data.bev_lift",
        description="Write KITTI-layout sequences (the synthetic world's, KITTI odometry's) as "
        "LiDAR-only generic sequences in the kitti-bev representation (BEV occupancy, 0.4 m, "
        "+-25 m, lifted back into stacked points).",
    )
    parser.add_argument("--root", required=True, help="KITTI-layout root (sequences/, poses/)")
    parser.add_argument("--sequences", nargs="+", required=True, help="e.g. 00 01 02")
    parser.add_argument("--out", required=True, help="folder of generic sequences to write")
    parser.add_argument("--prefix", default="", help="prepended to each name, e.g. syn-")
    parser.add_argument("--every", type=int, default=1, help="keep every N-th frame")
    parser.add_argument(
        "--recipe",
        choices=sorted(RECIPES),
        default="images",
        help="images: fitted to kitti-bev's published images (default); code: BEVPlace's "
        "gen_bev_images.py as written (module docstring)",
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="replace output sequences that exist"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        for sequence in args.sequences:
            out = convert_sequence(
                args.root,
                sequence,
                args.out,
                name=f"{args.prefix}{sequence}",
                every=args.every,
                overwrite=args.overwrite,
                progress=not args.no_progress,
                recipe=args.recipe,
            )
            print(f"wrote {out / 'poses.csv'}")
    except LcprError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
