"""Writes a sequence in the KITTI odometry layout (scans, images, calib, times, poses)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lcpr_jax.data.synthetic.calib import intrinsics, projections, velo_to_cam


def sequence_paths(root: str | os.PathLike, sequence: str) -> dict[str, Path]:
    root = Path(root)
    seq = root / "sequences" / sequence
    return {
        "sequence": seq,
        "velodyne": seq / "velodyne",
        "image_2": seq / "image_2",
        "calib": seq / "calib.txt",
        "times": seq / "times.txt",
        "poses": root / "poses" / f"{sequence}.txt",
    }


def _row(values) -> str:
    return " ".join(f"{v:.12e}" for v in np.asarray(values, np.float64).ravel())


def write_calib(path: Path, image_size) -> None:
    """calib.txt as KITTI odometry: P0..P3 (3x4) and Tr (velodyne to camera 0, 3x4)."""
    lines = [f"P{cam}: {_row(p)}" for cam, p in sorted(projections(image_size).items())]
    lines.append(f"Tr: {_row(velo_to_cam()[:3])}")
    path.write_text("\n".join(lines) + "\n")


def write_distortion(path: Path, image_size, coefficients) -> None:
    """distortion.txt beside calib.txt: K2 (3x3, the pinhole of P2) and D2 (k1, k2, p1, p2,
    k3 as OpenCV's): cv2.undistort(image, K2, D2) gives the image P2 projects into."""
    k = intrinsics(image_size)
    path.write_text(f"K2: {_row(k)}\nD2: {_row(np.asarray(coefficients))}\n")


def write_times(path: Path, times) -> None:
    path.write_text("".join(f"{t:e}\n" for t in times))


def camera_poses(velo_poses: np.ndarray) -> np.ndarray:
    """KITTI poses [N, 4, 4] (camera 0 in the frame of camera 0 at frame 0) from LiDAR poses
    [N, 4, 4] in the world, so that inv(Tr) @ T_cam @ Tr gives the LiDAR poses relative to
    the first."""
    tr = velo_to_cam()
    relative = np.linalg.inv(velo_poses[0]) @ velo_poses
    return tr @ relative @ np.linalg.inv(tr)


def write_poses(path: Path, cam_poses: np.ndarray) -> None:
    """12 numbers a line (row-major 3x4), written to a temporary file and renamed: the pose
    file is the last thing a generation writes, so its presence marks a complete sequence."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".txt.tmp")
    tmp.write_text("".join(" ".join(f"{v:e}" for v in p[:3].ravel()) + "\n" for p in cam_poses))
    os.replace(tmp, path)


def write_scan(path: Path, points: np.ndarray) -> None:
    """KITTI velodyne .bin: float32 x, y, z, reflectance records."""
    np.ascontiguousarray(points, np.float32).tofile(path)


def write_image(path: Path, rgb: np.ndarray) -> None:
    import cv2

    if not cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1])):
        raise OSError(f"could not write image {path}")
