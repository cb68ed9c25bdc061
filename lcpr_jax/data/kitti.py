"""KITTI odometry reader: `sequences/XX/{velodyne,image_2,calib.txt,times.txt}`, `poses/XX.txt`.

Poses are given for camera 0; positions are the translations of the LiDAR poses
`T_velo = inv(Tr) @ T_cam @ Tr` with `Tr` (velodyne-to-camera) from calib.txt.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lcpr_jax.data.frames import Frame, Sequence
from lcpr_jax.data.poses import (
    MAX_COORDINATE,
    camera_to_lidar_poses,
    check_timestamps,
    read_kitti_calib,
    read_kitti_poses,
    read_times,
)
from lcpr_jax.data.scans import read_kitti_bin
from lcpr_jax.errors import DataError


def sequence_dir(root: str | os.PathLike, sequence: str) -> Path:
    return Path(root) / "sequences" / sequence


def _check_images(images: list[Path], scans: list[Path], img_dir: Path) -> None:
    for scan, image in zip(scans, images, strict=True):
        if not image.is_file():
            raise DataError(f"image {image}: file not found, expected the image of {scan.name}")
    num_images = len(list(img_dir.glob("*.png")))
    if num_images != len(scans):
        raise DataError(
            f"KITTI images {img_dir}: {num_images} images but {len(scans)} scans, "
            "expected one image a scan"
        )


def read_kitti_sequence(
    root: str | os.PathLike,
    sequence: str,
    image_dir: str = "image_2",
    max_gap_factor: float = 5.0,
    allow_gaps: bool = False,
    read_images: bool = True,
) -> Sequence:
    """Lists one KITTI odometry sequence and checks that its files agree.

    `read_images=False` lists it LiDAR-only: the image folder is neither needed nor read
    (every frame's image_path is None).

    Raises DataError (naming the file) for a missing folder or file, a poses line that is
    not 12 numbers, scan / image / pose / time counts that differ, or a timestamp gap.
    """
    root = Path(root)
    seq_dir = sequence_dir(root, sequence)
    velo_dir = seq_dir / "velodyne"
    img_dir = seq_dir / image_dir
    if not velo_dir.is_dir():
        raise DataError(f"KITTI sequence {sequence}: no folder {velo_dir}, expected the scans")
    scans = sorted(velo_dir.glob("*.bin"))
    if not scans:
        raise DataError(f"KITTI scans {velo_dir}: no .bin file, expected one a frame")
    poses_file = root / "poses" / f"{sequence}.txt"
    if not poses_file.is_file():
        raise DataError(f"KITTI poses {poses_file}: file not found, expected ground-truth poses")
    calib = read_kitti_calib(seq_dir / "calib.txt")
    cam_poses = read_kitti_poses(poses_file)
    times = read_times(seq_dir / "times.txt")
    if len(scans) != len(cam_poses):
        raise DataError(
            f"KITTI poses {poses_file}: {len(cam_poses)} poses but {len(scans)} scans in "
            f"{velo_dir}, expected one pose a scan"
        )
    if len(times) != len(scans):
        raise DataError(
            f"KITTI times {seq_dir / 'times.txt'}: {len(times)} timestamps but {len(scans)} "
            f"scans in {velo_dir}, expected one timestamp a scan"
        )
    if read_images:
        images = [img_dir / f"{scan.stem}.png" for scan in scans]
        _check_images(images, scans, img_dir)
    else:
        images = [None] * len(scans)
    check_timestamps(times, seq_dir / "times.txt", max_gap_factor, allow_gaps)
    lidar_poses = camera_to_lidar_poses(cam_poses, calib["Tr"])
    positions = lidar_poses[:, :3, 3]
    with np.errstate(invalid="ignore"):
        bad = np.flatnonzero(~(np.abs(positions) <= MAX_COORDINATE).all(axis=1))
    if bad.size:
        raise DataError(
            f"KITTI poses {poses_file}: frame {bad[0]}'s LiDAR position (through Tr of "
            f"calib.txt) is beyond {MAX_COORDINATE:g} m, expected metres of a recording"
        )
    frames = [
        Frame(i, scan, image, float(t), lidar_poses[i, :3, 3].copy())
        for i, (scan, image, t) in enumerate(zip(scans, images, times, strict=True))
    ]
    return Sequence(
        name=sequence,
        root=seq_dir,
        format="kitti",
        frames=frames,
        read_scan=read_kitti_bin,
        extra={"calib": calib, "lidar_poses": lidar_poses},
    )
