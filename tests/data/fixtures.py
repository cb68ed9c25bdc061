"""Tiny hand-written sequences in the KITTI odometry layout for the data tests."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

# Velodyne-to-camera matrix of KITTI odometry sequences 00-02.
KITTI_TR = np.array(
    [
        [4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02],
        [-7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02],
        [9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
P_LINE = "7.18856e+02 0 6.071928e+02 0 0 7.18856e+02 1.852157e+02 0 0 0 1 0"


def loop_positions(num_frames: int, radius: float = 30.0, laps: float = 2.0) -> np.ndarray:
    """LiDAR positions `[N, 3]` on a circle driven `laps` times (revisits every lap)."""
    angle = np.linspace(0.0, 2 * np.pi * laps, num_frames, endpoint=False)
    return np.stack([radius * np.cos(angle), radius * np.sin(angle), np.zeros_like(angle)], 1)


def write_kitti_sequence(
    root: Path,
    sequence: str = "00",
    num_frames: int = 40,
    image_hw=(24, 32),
    num_points: int = 300,
    period_s: float = 1.0,
    seed: int = 0,
) -> np.ndarray:
    """Writes `<root>/sequences/<seq>/...` and `<root>/poses/<seq>.txt`; returns the LiDAR
    positions `[N, 3]` the reader should find."""
    rng = np.random.default_rng(seed)
    seq = Path(root) / "sequences" / sequence
    (seq / "velodyne").mkdir(parents=True, exist_ok=True)
    (seq / "image_2").mkdir(parents=True, exist_ok=True)
    (Path(root) / "poses").mkdir(parents=True, exist_ok=True)
    lidar = loop_positions(num_frames)
    lines = []
    for i, p in enumerate(lidar):
        t_velo = np.eye(4)
        t_velo[:3, 3] = p
        t_cam = KITTI_TR @ t_velo @ np.linalg.inv(KITTI_TR)
        lines.append(" ".join(f"{v:.12e}" for v in t_cam[:3].reshape(-1)))
        pts = rng.uniform(-40, 40, size=(num_points, 4)).astype(np.float32)
        pts[:, 3] = rng.uniform(0, 1, num_points)
        pts.tofile(seq / "velodyne" / f"{i:06d}.bin")
        img = rng.integers(0, 256, size=(*image_hw, 3), dtype=np.uint8)
        cv2.imwrite(str(seq / "image_2" / f"{i:06d}.png"), img)
    (Path(root) / "poses" / f"{sequence}.txt").write_text("\n".join(lines) + "\n")
    (seq / "times.txt").write_text("".join(f"{i * period_s:.6e}\n" for i in range(num_frames)))
    tr = " ".join(f"{v:.12e}" for v in KITTI_TR[:3].reshape(-1))
    calib = "".join(f"P{k}: {P_LINE}\n" for k in range(4)) + f"Tr: {tr}\n"
    (seq / "calib.txt").write_text(calib)
    return lidar


def write_nclt_session(
    root: Path, date: str = "2012-01-15", num_frames: int = 6, download_layout: bool = False
) -> np.ndarray:
    """Writes packed scans, Cam5 .tiff images and a ground-truth CSV (with a header-less NaN
    row and rows at 10x the scan rate, as NCLT has); returns the scan positions `[N, 3]`.

    `download_layout`: velodyne_data/<date>/, images/<date>/, ground_truth/ as NCLT ships."""
    rng = np.random.default_rng(1)
    root = Path(root)
    velo = root / "velodyne_data" / date if download_layout else root / date
    cam = root / "images" / date if download_layout else root / date
    gt_dir = root / "ground_truth" if download_layout else root / date
    for folder in (velo / "velodyne_sync", cam / "lb3" / "Cam5", gt_dir):
        folder.mkdir(parents=True, exist_ok=True)
    t0 = 1326652795280148
    scan_us = t0 + np.arange(num_frames) * 200_000
    for i, us in enumerate(scan_us):
        rec = np.zeros(50, [("x", "<u2"), ("y", "<u2"), ("z", "<u2"), ("i", "u1"), ("l", "u1")])
        for name in ("x", "y", "z"):
            rec[name] = np.round((rng.uniform(-20, 20, 50) + 100) / 0.005).astype(np.uint16)
        rec["i"] = rng.integers(0, 256, 50)
        rec.tofile(velo / "velodyne_sync" / f"{us}.bin")
        img = rng.integers(0, 256, size=(20, 16, 3), dtype=np.uint8)
        cv2.imwrite(str(cam / "lb3" / "Cam5" / f"{us + 30 * (i % 2)}.tiff"), img)
    gt_us = t0 - 100_000 + np.arange(10 * num_frames + 20) * 20_000
    gt_xyz = np.stack([gt_us * 1e-6 - t0 * 1e-6, np.zeros(len(gt_us)), np.zeros(len(gt_us))], 1)
    rows = ["nan,nan,nan,nan,nan,nan,nan"]
    rows += [
        f"{u},{x:.6f},{y:.6f},{z:.6f},0,0,0.1" for u, (x, y, z) in zip(gt_us, gt_xyz, strict=True)
    ]
    (gt_dir / f"groundtruth_{date}.csv").write_text("\n".join(rows) + "\n")
    return np.stack([(scan_us - t0) * 1e-6, np.zeros(num_frames), np.zeros(num_frames)], 1)


def write_ascii_pcd(path: Path, points: np.ndarray) -> None:
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\n"
        f"TYPE F F F\nCOUNT 1 1 1\nWIDTH {len(points)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {len(points)}\nDATA ascii\n"
    )
    body = "".join(f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in points)
    path.write_text(header + body)


def write_ascii_ply(path: Path, points: np.ndarray) -> None:
    header = (
        f"ply\nformat ascii 1.0\nelement vertex {len(points)}\nproperty float x\n"
        "property float y\nproperty float z\nend_header\n"
    )
    path.write_text(header + "".join(f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in points))


def write_generic_sequence(root: Path, sequence: str = "run1", num_frames: int = 8) -> np.ndarray:
    """Writes the generic format with one scan file type a frame (bin, npy, pcd, ply in turn)
    and .png/.jpg images; returns the points `[N, 20, 3]` written."""
    rng = np.random.default_rng(2)
    seq = Path(root) / sequence
    (seq / "scans").mkdir(parents=True, exist_ok=True)
    (seq / "images").mkdir(parents=True, exist_ok=True)
    rows = ["timestamp,x,y,z,qx,qy,qz,qw,scan,image"]
    clouds = rng.uniform(-10, 10, size=(num_frames, 20, 3)).astype(np.float32)
    for i in range(num_frames):
        kind = ("bin", "npy", "pcd", "ply")[i % 4]
        scan = seq / "scans" / f"{i:04d}.{kind}"
        if kind == "bin":
            np.concatenate([clouds[i], np.ones((20, 1), np.float32)], 1).tofile(scan)
        elif kind == "npy":
            np.save(scan, clouds[i])
        elif kind == "pcd":
            write_ascii_pcd(scan, clouds[i])
        else:
            write_ascii_ply(scan, clouds[i])
        image = f"images/{i:04d}.{'png' if i % 2 else 'jpg'}"
        cv2.imwrite(str(seq / image), rng.integers(0, 256, size=(10, 14, 3), dtype=np.uint8))
        rows.append(f"{100 + 0.5 * i},{2.0 * i},1,0,0,0,0,1,scans/{scan.name},{image}")
    (seq / "poses.csv").write_text("\n".join(rows) + "\n")
    return clouds


def get_config(variant: str = ""):
    """`configs/default.py:get_config(variant)`."""
    from configs import default

    return default.get_config(variant)
