"""Preprocessing into the cache, frame by frame, resumable; also the `prepare` command line.

Over 300 lines on purpose: the command line (`main`, about 60 lines) stays beside the
function it drives so the documented `python -m lcpr_jax.data.prepare` keeps working, and
the resumable loop's helpers (progress file, layout hash, ordered workers) serve it alone.

  python -m lcpr_jax.data.prepare --format kitti --root DIR --sequences 00 02 --out CACHE \
      [--image-size 96 320] [--num-points 8192] [--max-range 0] [--ground-normalise]
      [--range-image 64 900] [--lidar-only]

A LiDAR-only sequence (a generic one without an `image` column, or any with --lidar-only /
data.lidar_only) is cached without images: no image is read, resized, written or allocated.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import hashlib
import json
import math
import numbers
import os
import sys
import time
import warnings
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lcpr_jax.data.cache import META, SequenceCache, checksums, sequence_cache_dir
from lcpr_jax.data.frames import Sequence
from lcpr_jax.data.images import image_size as read_image_size
from lcpr_jax.data.images import read_image
from lcpr_jax.data.npy import open_npy
from lcpr_jax.data.poses import check_max_gap_factor
from lcpr_jax.data.preprocess import resample_points, resize_image
from lcpr_jax.errors import ConfigError, DataError, LcprError, writable_dir

PROGRESS = "progress.json"
FLUSH_EVERY = 32  # frames between progress records (a hard kill loses at most these)


def _layout_hash(sequence: Sequence, params: dict) -> str:
    """Hash of the settings and the listing (file names, positions, times)."""
    h = hashlib.sha256(json.dumps(params, sort_keys=True).encode())
    for frame in sequence.frames:
        image = frame.image_path.name if frame.image_path is not None else ""
        h.update(f"{frame.scan_path.name}:{image};".encode())
    h.update(np.ascontiguousarray(sequence.positions).tobytes())
    h.update(np.ascontiguousarray(sequence.timestamps).tobytes())
    return h.hexdigest()


def _file_sizes(sequence: Sequence) -> list[int]:
    """Scan and image sizes of every frame, `[2 N]` (-1 for a missing file, 0 for no image)."""
    sizes = []
    for frame in sequence.frames:
        for path in (frame.scan_path, frame.image_path):
            if path is None:  # LiDAR-only
                sizes.append(0)
                continue
            try:
                sizes.append(path.stat().st_size)
            except OSError:
                sizes.append(-1)  # reported as missing when the frame is read
    return sizes


def _hash(*parts) -> str:
    return hashlib.sha256(json.dumps(parts).encode()).hexdigest()


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    tmp.replace(path)


def _read_json(path: Path) -> dict | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):  # missing, not UTF-8, not JSON
        return None
    return data if isinstance(data, dict) else None


def _open_arrays(out: Path, n: int, image_size, num_points: int, create: bool) -> dict:
    """The cache's memmaps; no images at all when `image_size` is None (LiDAR-only)."""
    shapes = {
        "points": ((n, num_points, 3), np.float32),
        "positions": ((n, 3), np.float64),
        "timestamps": ((n,), np.float64),
    }
    if image_size is not None:
        shapes["images"] = ((n, *image_size, 3), np.uint8)
    arrays = {}
    for name, (shape, dtype) in shapes.items():
        file = out / f"{name}.npy"
        if create:
            arrays[name] = np.lib.format.open_memmap(file, mode="w+", dtype=dtype, shape=shape)
        else:
            arr = open_npy(file, "cache", mmap_mode="r+")
            if arr.shape != shape or arr.dtype != dtype:
                raise ValueError(f"{file}: {arr.shape} {arr.dtype}, expected {shape} {dtype}")
            arrays[name] = arr
    return arrays


def _load_frame(
    sequence: Sequence,
    i: int,
    source_size,
    image_size,
    num_points,
    max_range,
    ground_normalise,
    seed,
):
    """Frame i -> (uint8 image `[H, W, 3]` or None when image_size is None (LiDAR-only),
    float32 points `[P, 3]`); DataError on a bad file."""
    frame = sequence.frames[i]
    scan = sequence.read_scan(frame.scan_path)
    try:
        points = resample_points(
            scan, num_points, np.random.default_rng([seed, i]), max_range, ground_normalise
        )
    except ValueError:
        raise DataError(
            f"scan {frame.scan_path}: no finite point within max_range {max_range:g} m, "
            "expected at least one"
        ) from None
    if image_size is None:
        return None, points
    image = read_image(frame.image_path, expected_size=source_size)
    return resize_image(image, image_size), points


def _in_order(load, indices, workers: int):
    """Yields `load(i)` for `indices` in order, with `workers` threads reading ahead (image
    decoding and file reads release the GIL). An error surfaces at its own frame."""
    if workers <= 1:
        for i in indices:
            yield load(i)
        return
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="prepare")
    pending = deque()
    try:
        for i in indices:
            pending.append(pool.submit(load, i))
            if len(pending) >= 2 * workers:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _is_integer(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _shown(value) -> str:
    """A size as a message shows it: (96, 320) for a pair, else its repr."""
    if isinstance(value, (list, tuple, np.ndarray)):
        parts = [repr(v) if isinstance(v, str) else str(v) for v in value]
        return "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"
    return repr(value)


def _is_pair(value) -> bool:
    """Two integers >= 1 (an image's or a range image's height and width)."""
    return (
        isinstance(value, (list, tuple, np.ndarray))
        and len(value) == 2
        and all(_is_integer(v) and v >= 1 for v in value)
    )


def check_settings(
    image_size=(96, 320),
    num_points=8192,
    max_range=0.0,
    seed=0,
    *,
    range_image=None,
    verify_voxel=0.0,
) -> None:
    """ConfigError naming the first cache setting out of range, by its data config key and
    its `prepare` option: image_size two integers >= 1 (None: LiDAR-only, not checked),
    num_points an integer >= 1, max_range a finite number >= 0, seed an integer >= 0; and
    the command line's range_image (None: none) two integers >= 1 and verify_voxel a finite
    number >= 0. prepare_sequence calls it before it makes any folder or file, so no path
    (the command line, training, evaluation) writes a cache of nonsense sizes."""
    if image_size is not None and not _is_pair(image_size):
        raise ConfigError(
            f"data.image_size (--image-size) = {_shown(image_size)}: expected two integers "
            ">= 1 (the height and width in pixels the camera images are resized to)"
        )
    if not (_is_integer(num_points) and num_points >= 1):
        raise ConfigError(
            f"data.num_points (--num-points) = {num_points!r}: expected an integer >= 1 "
            "(points kept per scan)"
        )
    if not (_is_number(max_range) and max_range >= 0):
        raise ConfigError(
            f"data.max_range (--max-range) = {max_range!r}: expected a number >= 0 (metres "
            "from the sensor beyond which points are dropped; 0 keeps all)"
        )
    if not (_is_integer(seed) and seed >= 0):
        raise ConfigError(
            f"data.seed (--seed) = {seed!r}: expected an integer >= 0 (seed of the point "
            "resampling)"
        )
    if range_image is not None and not _is_pair(range_image):
        raise ConfigError(
            f"--range-image {_shown(range_image)}: expected two integers >= 1 (the height and "
            "width of the range images; leave the option out for none)"
        )
    if not (_is_number(verify_voxel) and verify_voxel >= 0):
        raise ConfigError(
            f"--verify-voxel {verify_voxel!r}: expected a number >= 0 (metres; 0 leaves the "
            "verification scans to evaluation)"
        )


def prepare_sequence(
    sequence: Sequence,
    cache_dir: str | os.PathLike,
    image_size=(96, 320),
    num_points: int = 8192,
    max_range: float = 0.0,
    ground_normalise: bool = False,
    seed: int = 0,
    progress: bool = True,
    workers: int = 2,
) -> SequenceCache:
    """Writes (or finishes, or just opens) the cache of one listed sequence.

    Frames are written into preallocated memory-mapped arrays in order; `progress.json`
    records how many are done, so a run stopped by an error or an interrupt resumes there
    and keeps every frame already written. `meta.json` (`complete: true`) comes last; a
    second run with the same inputs and settings only opens the cache. Frame i's points
    are resampled with the seed `(seed, i)`, so the cache does not depend on resumes or on
    `workers` (threads that read and decode frames ahead of the writer).

    A LiDAR-only sequence (`sequence.has_images` false) ignores `image_size`: its cache
    `<name>_<P>p` holds no images and meta.json says `"lidar_only": true`. A size out of
    range (`check_settings`) is a ConfigError before anything is written.
    """
    lidar_only = not sequence.has_images
    # Before any folder is made: a refused size leaves nothing behind.
    check_settings(None if lidar_only else image_size, num_points, max_range, seed)
    image_size = None if lidar_only else (int(image_size[0]), int(image_size[1]))
    out = sequence_cache_dir(
        cache_dir,
        sequence.name,
        image_size,
        num_points,
        seed=seed,
        max_range=max_range,
        ground_normalise=ground_normalise,
    )
    with _one_process_at_a_time(out):
        return _prepare(sequence, out, image_size, num_points, max_range, ground_normalise,
                        seed, progress, workers)  # fmt: skip


@contextlib.contextmanager
def _one_process_at_a_time(out: Path):
    """Holds an exclusive lock on `out` while its cache is checked or written: a second
    process started beside the first (two trainings on a fresh dataset, an evaluation)
    waits for it and then opens the finished cache, instead of rewriting the memory-mapped
    arrays the first one is filling (which killed the reader with a bus error)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out.parent / f".{out.name}.lock", "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            print(f"waiting for another process preparing {out}", file=sys.stderr)
            fcntl.flock(lock, fcntl.LOCK_EX)
        yield  # closing the file releases the lock


def _prepare(sequence, out, image_size, num_points, max_range, ground_normalise, seed,
             progress, workers) -> SequenceCache:  # fmt: skip
    lidar_only = image_size is None
    params = {
        "sequence": sequence.name,
        "format": sequence.format,
        "source": str(sequence.root),
        "image_size": None if lidar_only else list(image_size),
        "num_points": int(num_points),
        "max_range": float(max_range),
        "ground_normalise": bool(ground_normalise),
        "seed": int(seed),
    }
    if lidar_only:  # only then, so the hashes of existing camera caches stay as they were
        params["lidar_only"] = True
    layout = _layout_hash(sequence, params)
    sizes = _file_sizes(sequence)
    # The finished cache is tied to every input file; a partial one only to the frames it
    # holds, so fixing a bad frame and running again resumes at that frame.
    fingerprint = _hash(layout, sizes)
    meta = _read_json(out / META)
    if meta and meta.get("complete") and meta.get("fingerprint") == fingerprint:
        try:
            return SequenceCache.open(out)
        except DataError as err:
            # Damaged after it was written (a truncated or replaced file): make it again.
            warnings.warn(f"{err}; rebuilding it", stacklevel=2)
            meta = None

    n = len(sequence)
    out.mkdir(parents=True, exist_ok=True)
    record = _read_json(out / PROGRESS)
    arrays = None
    try:
        done = int(record["done"])
        if record["layout"] == layout and record["done_sizes"] == _hash(sizes[: 2 * done]):
            source_size = record["source_image_size"]
            source_size = None if source_size is None else tuple(source_size)
            arrays = _open_arrays(out, n, image_size, num_points, create=False)
    except (OSError, ValueError, EOFError, KeyError, TypeError):
        arrays = None  # no progress record, or a damaged partial cache: start over
    if arrays is None:
        source_size = None if lidar_only else read_image_size(sequence.frames[0].image_path)
        if meta:
            warnings.warn(f"cache {out}: inputs or settings changed, rebuilding", stacklevel=2)
        (out / META).unlink(missing_ok=True)
        arrays = _open_arrays(out, n, image_size, num_points, create=True)
        arrays["positions"][:] = sequence.positions
        arrays["timestamps"][:] = sequence.timestamps
        done = 0

    def save_progress() -> None:
        for arr in arrays.values():
            arr.flush()
        record = {
            "layout": layout,
            "done": done,
            "done_sizes": _hash(sizes[: 2 * done]),
            "source_image_size": None if source_size is None else list(source_size),
        }
        _write_json(out / PROGRESS, record)

    bar = tqdm(
        total=n,
        initial=done,
        desc=f"prepare {sequence.name}",
        unit="frame",
        disable=not progress,
        leave=False,
    )

    def load(i):
        return _load_frame(sequence, i, source_size, image_size, num_points, max_range,
                           ground_normalise, seed)  # fmt: skip

    try:
        for i, (image, points) in enumerate(_in_order(load, range(done, n), workers), done):
            if image is not None:
                arrays["images"][i] = image
            arrays["points"][i] = points
            done = i + 1
            bar.update(1)
            if done % FLUSH_EVERY == 0:
                save_progress()
    finally:
        bar.close()
        save_progress()
    arrays.clear()  # drop the memmaps before meta.json says complete
    _write_json(
        out / META,
        {
            **params,
            "num_frames": n,
            "source_image_size": None if source_size is None else list(source_size),
            "fingerprint": fingerprint,
            "checksums": checksums(
                {"positions": sequence.positions, "timestamps": sequence.timestamps}
            ),
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "complete": True,
        },
    )
    (out / PROGRESS).unlink(missing_ok=True)
    return SequenceCache.open(out)


def main(argv=None) -> int:
    from lcpr_jax.data.readers import READERS, read_sequence

    parser = argparse.ArgumentParser(
        prog="python -m lcpr_jax.data.prepare",
        description="Preprocess sequences (resized images, resampled scans, positions, "
        "timestamps) into the cache that training and evaluation read.",
    )
    parser.add_argument(
        "--format", required=True, choices=sorted(READERS), help="dataset layout to read"
    )
    parser.add_argument("--root", required=True, help="dataset folder")
    parser.add_argument("--sequences", required=True, nargs="+", help="e.g. 00 02, or NCLT dates")
    parser.add_argument("--out", default="", help="cache folder (default: <root>/cache)")
    image_size = (96, 320)
    parser.add_argument(
        "--image-size",
        type=int,
        nargs=2,
        default=image_size,
        metavar=("H", "W"),
        help="pixels the camera images are resized to; unused when LiDAR-only "
        f"(default: {image_size[0]} {image_size[1]})",
    )
    parser.add_argument(
        "--num-points",
        type=int,
        default=8192,
        help="points kept per scan: a random subset, or repeats when the scan has fewer "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--max-range",
        type=float,
        default=0.0,
        help="drop points farther than this from the sensor, metres; 0 keeps all "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--ground-normalise",
        action="store_true",
        help="shift each kept scan's heights so its 5th percentile of z (the ground) is at 0",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the point resampling (default: %(default)s)"
    )
    parser.add_argument(
        "--max-gap-factor",
        type=float,
        default=5.0,
        help="stop with an error where two consecutive timestamps are more than this many "
        "median frame periods apart; 0 skips the check (default: %(default)s)",
    )
    parser.add_argument(
        "--allow-time-gaps",
        action="store_true",
        help="accept any gap between consecutive timestamps (they must still increase)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=2,
        help="threads reading frames ahead; 1 or less: none (default: %(default)s)",
    )
    parser.add_argument(
        "--range-image",
        type=int,
        nargs=2,
        default=None,
        metavar=("H", "W"),
        help="also store the full scans' range images (overlap_transformer; fov 3 to -25 deg, "
        "50 m, as OverlapNet), e.g. 64 900",
    )
    parser.add_argument(
        "--verify-voxel",
        type=float,
        default=0.0,
        metavar="M",
        help="also store voxel-downsampled full scans for geometric verification of loops "
        "(evaluate's eval.verify_voxel, 0.6 there by default); 0: not now, evaluation makes "
        "them (default: %(default)s)",
    )
    parser.add_argument(
        "--lidar-only",
        action="store_true",
        help="read and cache no images (KITTI / NCLT without their camera folders); a generic "
        "sequence without an image column is LiDAR-only anyway",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    out = args.out or str(Path(args.root) / "cache")
    try:
        # Before any sequence is read; made by prepare_sequence (a sequence may still be bad).
        writable_dir(out, "--out" if args.out else "cache folder", create=False)
        # And the settings, before the first cache is written (--range-image's IndexError
        # came after it).
        check_max_gap_factor(args.max_gap_factor, "--max-gap-factor")
        check_settings(
            None if args.lidar_only else args.image_size,
            args.num_points,
            args.max_range,
            args.seed,
            range_image=args.range_image,
            verify_voxel=args.verify_voxel,
        )
        for name in args.sequences:
            seq = read_sequence(
                args.format,
                args.root,
                name,
                args.max_gap_factor,
                args.allow_time_gaps,
                read_images=not args.lidar_only,
            )
            cache = prepare_sequence(
                seq,
                out,
                args.image_size,
                args.num_points,
                args.max_range,
                args.ground_normalise,
                args.seed,
                progress=not args.quiet,
                workers=args.workers,
            )
            if args.range_image:
                from lcpr_jax.data.range_cache import ensure_range_images

                h, w = args.range_image
                params = dict(height=h, width=w, fov_up=3.0, fov_down=-25.0, max_range=50.0)
                ensure_range_images(cache, seq, params, progress=not args.quiet)
            if args.verify_voxel > 0:
                from lcpr_jax.data.verify_cache import ensure_verify_scans

                ensure_verify_scans(cache, seq, args.verify_voxel, progress=not args.quiet)
            print(f"{name}: {len(cache)} frames in {cache.path}")
    except LcprError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
