"""What every reader returns: a sequence as a list of frames (files, time, position)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Frame:
    """One frame of a sequence: a scan and, unless the sequence is LiDAR-only, its image."""

    index: int
    scan_path: Path
    image_path: Path | None  # None in a LiDAR-only sequence
    timestamp: float  # seconds
    position: np.ndarray  # float64 [3], sensor (LiDAR) position in the world, metres


@dataclass
class Sequence:
    """A readable sequence: its frames and the function that reads one of its scans.

    `read_scan(path)` returns float32 `[n, C]` with x, y, z in the first three columns
    (metres, sensor frame) and raises DataError naming the file when it is malformed.
    """

    name: str
    root: Path
    format: str
    frames: list[Frame]
    read_scan: Callable[[Path], np.ndarray]
    extra: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def has_images(self) -> bool:
        """False for a LiDAR-only sequence (no frame has an image)."""
        return all(f.image_path is not None for f in self.frames)

    @property
    def positions(self) -> np.ndarray:
        """float64 `[N, 3]`."""
        return np.stack([f.position for f in self.frames]).astype(np.float64).reshape(-1, 3)

    @property
    def timestamps(self) -> np.ndarray:
        """float64 `[N]` seconds."""
        return np.array([f.timestamp for f in self.frames], np.float64)
