"""Pose and time files: KITTI poses/calib/times, frame changes, timestamp matching and gaps."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lcpr_jax.errors import ConfigError, DataError

# Beyond this a coordinate is a damaged file, not a place: squared distances of such
# values overflow, and every comparison in tuple mining and the loop ground truth fails.
MAX_COORDINATE = 1e9  # metres
MAX_SECONDS = 1e11  # any epoch in seconds (Unix time is about 1.7e9)


def read_text(path: str | os.PathLike, what: str) -> str:
    """The text of a small text file; DataError naming it when unreadable or not UTF-8."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise DataError(f"{what} {path}: cannot be read ({err.strerror or err})") from err
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise DataError(
            f"{what} {path}: not a text file (byte {err.start} is not UTF-8), "
            "expected numbers in plain text"
        ) from None
    if "\0" in text:
        raise DataError(f"{what} {path}: holds NUL bytes, expected numbers in plain text")
    return text


def _lines(path: Path, what: str) -> list[str]:
    return read_text(path, what).splitlines()


def check_finite(values, source, what: str, line: int, limit: float = MAX_COORDINATE) -> None:
    """DataError when numbers read from `source`'s `line` have NaN, inf or a magnitude
    over `limit` (MAX_COORDINATE metres, or MAX_SECONDS for times)."""
    values = np.asarray(values, np.float64)
    if not np.isfinite(values).all():
        raise DataError(f"{source}: line {line} has NaN or inf in its {what}, expected finite")
    if (np.abs(values) > limit).any():
        unit = "seconds" if limit == MAX_SECONDS else "metres"
        raise DataError(
            f"{source}: line {line} has a {what} beyond {limit:g}, expected {unit} of a recording"
        )


def _seconds(t: float) -> str:
    return f"{t:.6f}" if abs(t) < 1e15 else f"{t:.6g}"


def read_kitti_poses(path: str | os.PathLike) -> np.ndarray:
    """KITTI poses file (a row-major 3x4 matrix, 12 numbers, per line) -> float64 `[N, 4, 4]`."""
    path = Path(path)
    poses = []
    for number, line in enumerate(_lines(path, "poses"), start=1):
        if not line.strip():
            continue
        values = line.split()
        try:
            row = [float(v) for v in values]
        except ValueError:
            row = None
        if row is None or len(row) != 12:
            raise DataError(
                f"poses {path}: line {number} has {len(values)} fields "
                f"({line.strip()[:40]!r}), expected 12 numbers (a 3x4 matrix)"
            )
        check_finite(row, f"poses {path}", "matrix", number)
        pose = np.eye(4)
        pose[:3] = np.reshape(row, (3, 4))
        poses.append(pose)
    if not poses:
        raise DataError(f"poses {path}: no pose lines, expected one 3x4 matrix a line")
    return np.stack(poses)


def read_kitti_calib(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """KITTI calib.txt -> {"P0".."P3": [3, 4], "Tr": [4, 4] velodyne-to-camera, ...}.

    Reads odometry files (`Tr:`) and object-benchmark files (`Tr_velo_to_cam:`,
    `R0_rect:` as [3, 3]); the velodyne-to-camera matrix is always returned as "Tr".
    """
    path = Path(path)
    calib = {}
    for number, line in enumerate(_lines(path, "calib"), start=1):
        if not line.strip():
            continue
        key, _, rest = line.partition(":")
        try:
            values = np.array([float(v) for v in rest.split()], np.float64)
        except ValueError as err:
            raise DataError(f"calib {path}: line {number} ({key[:20]!r}) is not numbers") from err
        check_finite(values, f"calib {path}", f"{key[:20]!r} matrix", number)
        if values.size == 12:
            calib[key.strip()] = values.reshape(3, 4)
        elif values.size == 9:
            calib[key.strip()] = values.reshape(3, 3)
        else:
            raise DataError(
                f"calib {path}: line {number} ({key[:20]!r}) has {values.size} numbers, "
                "expected 12 or 9"
            )
    if "Tr" not in calib and "Tr_velo_to_cam" in calib:
        calib["Tr"] = calib["Tr_velo_to_cam"]
    if "Tr" not in calib:
        raise DataError(f"calib {path}: no Tr line, expected the velodyne-to-camera matrix")
    tr = np.eye(4)
    if calib["Tr"].shape != (3, 4):
        raise DataError(f"calib {path}: Tr has 9 numbers, expected 12 (a 3x4 matrix)")
    tr[:3] = calib["Tr"]
    # The LiDAR poses are inv(Tr) @ T_cam @ Tr: a singular Tr has no such poses.
    if np.linalg.cond(tr) > 1e12:
        raise DataError(f"calib {path}: Tr is singular, expected a rigid velodyne-to-camera matrix")
    calib["Tr"] = tr
    return calib


def camera_to_lidar_poses(cam_poses: np.ndarray, tr: np.ndarray) -> np.ndarray:
    """KITTI camera-0 poses `[N, 4, 4]` -> LiDAR poses `inv(Tr) @ T_cam @ Tr`, `[N, 4, 4]`."""
    return np.linalg.inv(tr)[None] @ cam_poses @ tr[None]


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions `[..., 4]` as (qx, qy, qz, qw) -> rotation matrices `[..., 3, 3]`."""
    q = np.asarray(q, np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def read_times(path: str | os.PathLike) -> np.ndarray:
    """KITTI times.txt (one number of seconds a line) -> float64 `[N]`."""
    path = Path(path)
    times = []
    for number, line in enumerate(_lines(path, "times"), start=1):
        if not line.strip():
            continue
        try:
            times.append(float(line.split()[0]))
        except ValueError as err:
            raise DataError(
                f"times {path}: line {number} ({line.strip()[:40]!r}) is not a number of seconds"
            ) from err
        check_finite(times[-1], f"times {path}", "timestamp", number, MAX_SECONDS)
    return np.array(times, np.float64)


def nearest_indices(query_times: np.ndarray, ref_times: np.ndarray) -> np.ndarray:
    """Index into sorted `ref_times [M]` of the nearest time for each of `query_times [N]`."""
    ref_times = np.asarray(ref_times, np.float64)
    right = np.clip(np.searchsorted(ref_times, query_times), 1, len(ref_times) - 1)
    left = right - 1
    if len(ref_times) == 1:
        return np.zeros(len(query_times), np.int64)
    pick_left = np.abs(query_times - ref_times[left]) <= np.abs(ref_times[right] - query_times)
    return np.where(pick_left, left, right)


def check_max_gap_factor(
    value: float, name: str = "data.max_gap_factor (prepare's --max-gap-factor)"
) -> float:
    """`value` as a float when it is 0 (no gap check, as configs/default.py documents) or
    more, else ConfigError naming `name`: a negative factor would turn the check off
    unnoticed, and NaN makes no gap too long."""
    try:
        factor = float(value)
    except (TypeError, ValueError):
        factor = float("nan")
    if not factor >= 0:
        shown = f"{value:g}" if isinstance(value, (int, float)) else repr(value)
        raise ConfigError(
            f"{name} {shown}: expected a number of median frame periods > 0 (0 turns the "
            "gap check off)"
        )
    return factor


def check_timestamps(
    times: np.ndarray, source: str | os.PathLike, max_gap_factor: float, allow_gaps: bool
) -> None:
    """DataError when times go backwards, or (unless `allow_gaps`) when two consecutive
    frames are more than `max_gap_factor` median periods apart (0: no such check; negative
    or NaN: ConfigError)."""
    max_gap_factor = check_max_gap_factor(max_gap_factor)
    times = np.asarray(times, np.float64)
    if len(times) < 2:
        return
    steps = np.diff(times)
    back = np.flatnonzero(steps <= 0)
    if back.size:
        i = int(back[0])
        raise DataError(
            f"timestamps {source}: frame {i + 1} ({_seconds(times[i + 1])} s) is not after "
            f"frame {i} ({_seconds(times[i])} s), expected increasing times"
        )
    if allow_gaps or max_gap_factor <= 0:
        return
    period = float(np.median(steps))
    gaps = np.flatnonzero(steps > max_gap_factor * period)
    if gaps.size:
        i = int(gaps[0])
        raise DataError(
            f"timestamps {source}: a gap of {steps[i]:.3f} s between frames {i} and {i + 1} "
            f"({len(gaps)} such gaps), expected at most {max_gap_factor:g} x the median period "
            f"{period:.3f} s (to accept gaps: data.allow_time_gaps, or prepare's "
            "--allow-time-gaps)"
        )
