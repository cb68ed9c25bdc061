"""Realism report: a synthetic sequence's scans and images held against real KITTI ones.

    python -m lcpr_jax.experiments.realism --real ../shared/data/kitti/00 \
        --synthetic data/synthetic/sequences/02

prints one row per statistic (real value, synthetic value, tolerance, within?), then one
JSON line with the same rows, and writes a side-by-side PNG (bird's-eye scans, range
images, camera images; `--png`, default `<synthetic>/realism.png`).

It lives in experiments, not beside the generator, because it uses Scan Context (a
baseline), which the data layer must not import.

Tolerances (`TOLERANCES`, applied as |synthetic - real| <= tolerance):
- points per scan: +-20 % of the real count. The eight real scans of KITTI 00 differ by
  3 % among themselves, but the count of an HDL-64 scan follows how much sky and open land
  a street has (KITTI scans run from about 100k in open country to 130k in narrow streets),
  so a town within 20 % has the real sensor's density.
- fractions (range bins, height bins, intensity bins, the ground fraction): +-0.1 for a
  bin holding more than 20 % of the points, +-half the real value (at least 0.03) for
  smaller bins. Two real frames 94 m apart differ by up to 0.07 in a bin; a bin holding
  3 % of the points would pass any world at +-0.1, so small bins get a relative bound.
- height percentiles: +-0.2 m: the real 50th percentile moves 0.36 m between frames of
  the same drive (how much of a scan is wall, car and tree), the 5th by 0.19 m.
- Scan Context distances: +-25 % of the real mean of the band, over pairs of one pass
  (at most SAME_PASS_FRAMES frames apart) where the band has any: the real pairs are
  frames 1, 5 and 15 apart on one drive. These are the statistic
  a descriptor sees; the real bands' own pairs differ by about 15 % (0.86 m and 0.52 m
  pairs), and 25 % leaves room for the synthetic town being another town.
- image statistics (the synthetic ones averaged over the images of the same frames as
  the scans): +-25 % (luminance, contrast) and +-35 % (edge density,
  colourfulness) of the one real KITTI image: one image of one street at one exposure is
  all the real sample has, so the bound is that of a camera's exposure and scene changes
  (KITTI's auto exposure moves mean luminance by about 20 % between streets).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from lcpr_jax.errors import DataError, LcprError, OutputError, checked_count, writable_file
from lcpr_jax.handcrafted import scan_context as sc

RANGE_BINS = (0.0, 5.0, 10.0, 20.0, 40.0, 80.0)  # metres, horizontal distance
HEIGHT_BINS = (-np.inf, -2.0, -1.6, -1.2, 0.0, 2.0, np.inf)  # metres, LiDAR frame z
INTENSITY_BINS = (0.0, 0.1, 0.2, 0.3, 0.5, 1.01)
GROUND_Z = -1.4  # points below this count as ground (the LiDAR sits 1.73 m up)
# Frame pairs by distance apart (metres): near (next frame), a few metres, a block, far.
PAIR_BANDS = {"0.5-1 m": (0.45, 1.0), "3-5 m": (3.0, 5.0), "12-14 m": (12.0, 14.0)}
FAR_PAIRS = 50.0
PAIRS_PER_BAND = 8
# Pairs of one pass: at most this many frames apart (the real bands' pairs are 1, 5 and 15
# frames apart on KITTI 00's one drive).
SAME_PASS_FRAMES = 30
IMAGE_SIZE = (188, 620)  # images are compared at the synthetic world's size (H, W)
EDGE_THRESHOLD = 40.0  # Sobel magnitude (0-255 grey) that counts as an edge


def fraction_tolerance(real: float) -> float:
    return 0.1 if real > 0.2 else max(0.03, 0.5 * real)


def _find_poses(folder: Path) -> Path | None:
    """KITTI keeps poses/<seq>.txt beside sequences/ (or beside the sequence folder)."""
    for root in (folder.parent, folder.parent.parent):
        path = root / "poses" / f"{folder.name}.txt"
        if path.is_file():
            return path
    return None


def _find_images(folder: Path, real: bool, frames) -> list[Path]:
    """The synthetic images of `frames` (those written); the real sample's one image."""
    if not real:
        paths = [folder / "image_2" / f"{f:06d}.png" for f in frames]
        return [p for p in paths if p.is_file()]
    for candidate in (
        folder / "image_2" / "000000.png",
        folder.parent / "object" / "training" / "image_2" / "000000.png",
    ):
        if candidate.is_file():
            return [candidate]
    return []


class Sequence:
    """Scans of a KITTI-layout sequence folder by frame index, with camera-frame positions."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self.files = {int(p.stem): p for p in sorted((self.folder / "velodyne").glob("*.bin"))}
        if not self.files:
            raise DataError(f"{self.folder}: no velodyne/*.bin scans (expected a KITTI sequence)")
        poses = _find_poses(self.folder)
        self.positions = None
        if poses is not None:
            rows = np.loadtxt(poses, ndmin=2)
            if rows.shape[1] != 12:
                raise DataError(f"{poses}: expected 12 numbers a line (a 3x4 pose)")
            self.positions = rows.reshape(-1, 3, 4)[:, :, 3]
        self._cache = {}

    def scan(self, frame: int) -> np.ndarray:
        if frame not in self._cache:
            raw = np.fromfile(self.files[frame], np.float32)
            if raw.size % 4:
                raise DataError(f"{self.files[frame]}: size is not a multiple of 16 bytes")
            self._cache[frame] = raw.reshape(-1, 4)
        return self._cache[frame]

    def spread_frames(self, count: int) -> list[int]:
        frames = sorted(self.files)
        pick = np.unique(np.linspace(0, len(frames) - 1, min(count, len(frames))).round())
        return [frames[int(i)] for i in pick]


def scan_statistics(points: np.ndarray) -> dict[str, float]:
    """Per-scan statistics of `points` [N, 4] (x, y, z, reflectance, LiDAR frame)."""
    out = {"points per scan": float(len(points))}
    r = np.hypot(points[:, 0], points[:, 1])
    hist = np.histogram(np.minimum(r, RANGE_BINS[-1] - 1e-3), RANGE_BINS)[0] / max(len(r), 1)
    for lo, hi, f in zip(RANGE_BINS[:-1], RANGE_BINS[1:], hist, strict=True):
        out[f"range {lo:g}-{hi:g} m"] = float(f)
    z = points[:, 2]
    out["ground fraction (z < -1.4 m)"] = float(np.mean(z < GROUND_Z))
    out["z 5th percentile (m)"] = float(np.percentile(z, 5))
    out["z 50th percentile (m)"] = float(np.percentile(z, 50))
    hist = np.histogram(z, HEIGHT_BINS)[0] / max(len(z), 1)
    for lo, hi, f in zip(HEIGHT_BINS[:-1], HEIGHT_BINS[1:], hist, strict=True):
        out[f"height {lo:g} to {hi:g} m"] = float(f)
    hist = np.histogram(np.clip(points[:, 3], 0, 1), INTENSITY_BINS)[0] / max(len(z), 1)
    for lo, hi, f in zip(INTENSITY_BINS[:-1], INTENSITY_BINS[1:], hist, strict=True):
        out[f"intensity {lo:g}-{min(hi, 1):g}"] = float(f)
    return out


def _pairs(positions: np.ndarray, frames: list[int], lo: float, hi: float) -> list[tuple]:
    """Up to PAIRS_PER_BAND frame pairs lo-hi metres apart, spread over the sequence."""
    frames = np.array(frames)
    pos = positions[frames]
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    i, j = np.nonzero(np.triu((dist >= lo) & (dist < hi), k=1))
    # Pairs of one pass when the band has any (a revisit on another pass, with other
    # traffic and light, is not what the real bands measure).
    near = frames[j] - frames[i] <= SAME_PASS_FRAMES
    if near.any() and hi < FAR_PAIRS:
        i, j = i[near], j[near]
    if not len(i):
        return []
    # Prefer the pair closest in time for each first frame (same pass, same light).
    order = np.lexsort((j - i, i))
    first = np.unique(i[order], return_index=True)[1]
    i, j = i[order][first], j[order][first]
    pick = np.unique(np.linspace(0, len(i) - 1, min(PAIRS_PER_BAND, len(i))).round().astype(int))
    return [(int(frames[i[k]]), int(frames[j[k]])) for k in pick]


def pair_statistics(seq: Sequence) -> dict[str, float]:
    """Mean Scan Context distance of frame pairs per distance band (NaN: no such pair)."""
    out = {}
    if seq.positions is None:
        return {f"Scan Context {name}": float("nan") for name in [*PAIR_BANDS, "> 50 m"]}
    frames = [f for f in sorted(seq.files) if f < len(seq.positions)]
    bands = {**PAIR_BANDS, "> 50 m": (FAR_PAIRS, np.inf)}
    descs = {}
    for name, (lo, hi) in bands.items():
        dists = []
        for a, b in _pairs(seq.positions, frames, lo, hi):
            for f in (a, b):
                if f not in descs:
                    descs[f] = sc.describe(seq.scan(f))
            dists.append(sc.distance(descs[a], descs[b]))
        out[f"Scan Context {name}"] = float(np.mean(dists)) if dists else float("nan")
    return out


def image_statistics(rgb: np.ndarray) -> dict[str, float]:
    """Mean luminance, contrast (luminance std), edge density and colourfulness (Hasler and
    Suesstrunk) of an RGB uint8 image [H, W, 3], resized to IMAGE_SIZE first."""
    import cv2

    img = cv2.resize(rgb, IMAGE_SIZE[::-1], interpolation=cv2.INTER_AREA).astype(np.float32)
    lum = 0.299 * img[..., 0] + 0.587 * img[..., 1] + 0.114 * img[..., 2]
    gx = cv2.Sobel(lum, cv2.CV_32F, 1, 0, ksize=3) / 4.0
    gy = cv2.Sobel(lum, cv2.CV_32F, 0, 1, ksize=3) / 4.0
    rg = img[..., 0] - img[..., 1]
    yb = 0.5 * (img[..., 0] + img[..., 1]) - img[..., 2]
    colourful = np.hypot(rg.std(), yb.std()) + 0.3 * np.hypot(rg.mean(), yb.mean())
    return {
        "image mean luminance": float(lum.mean()),
        "image contrast (luminance std)": float(lum.std()),
        "image edge density": float(np.mean(np.hypot(gx, gy) > EDGE_THRESHOLD)),
        "image colourfulness": float(colourful),
    }


def tolerance(name: str, real: float) -> float:
    if name == "points per scan":
        return 0.2 * real
    if name.startswith("Scan Context"):
        return 0.25 * real
    if name.startswith("z "):
        return 0.2
    if name in ("image mean luminance", "image contrast (luminance std)"):
        return 0.25 * real
    if name.startswith("image"):
        return 0.35 * real
    return fraction_tolerance(real)


def _read_rgb(path: Path) -> np.ndarray:
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise DataError(f"{path}: not a readable image")
    return image[..., ::-1]


def statistics(folder, real: bool, frames: int) -> tuple[dict[str, float], dict]:
    """All statistics of one sequence folder, and what the PNG shows of it."""
    seq = Sequence(folder)
    chosen = seq.spread_frames(frames)
    per_scan = [scan_statistics(seq.scan(f)) for f in chosen]
    stats = {k: float(np.mean([s[k] for s in per_scan])) for k in per_scan[0]}
    stats.update(pair_statistics(seq))
    images = [_read_rgb(p) for p in _find_images(seq.folder, real, chosen)]
    rgb = images[0] if images else None
    if images:
        per_image = [image_statistics(image) for image in images]
        stats.update({k: float(np.mean([s[k] for s in per_image])) for k in per_image[0]})
    return stats, {"scan": seq.scan(chosen[0]), "image": rgb, "name": str(seq.folder)}


def compare(real: dict, synthetic: dict) -> list[dict]:
    rows = []
    for name, value in real.items():
        other = synthetic.get(name, float("nan"))
        tol = tolerance(name, value)
        ok = bool(np.isfinite(value) and np.isfinite(other) and abs(other - value) <= tol)
        rows.append(dict(statistic=name, real=value, synthetic=other, tolerance=tol, within=ok))
    return rows


def format_table(rows: list[dict]) -> str:
    lines = [f"{'statistic':34s} {'real':>10s} {'synthetic':>10s} {'tolerance':>10s}  within"]
    for r in rows:
        lines.append(
            f"{r['statistic']:34s} {r['real']:10.4g} {r['synthetic']:10.4g} "
            f"{r['tolerance']:10.3g}  {'yes' if r['within'] else 'NO'}"
        )
    within = sum(r["within"] for r in rows)
    lines.append(f"{within} of {len(rows)} statistics within tolerance")
    return "\n".join(lines)


def _bev(points: np.ndarray, size: int = 360, extent: float = 50.0) -> np.ndarray:
    """Bird's-eye view [size, size, 3] uint8 of the points within `extent` m, coloured by z."""
    import cv2

    img = np.zeros((size, size), np.uint8)
    u = ((points[:, 1] + extent) / (2 * extent) * size).astype(int)  # left is up... image x
    v = ((extent - points[:, 0]) / (2 * extent) * size).astype(int)  # forward is up
    ok = (u >= 0) & (u < size) & (v >= 0) & (v < size)
    shade = np.clip((points[ok, 2] + 2.2) / 5.0 * 255, 40, 255).astype(np.uint8)
    np.maximum.at(img, (v[ok], size - 1 - u[ok]), shade)
    return cv2.applyColorMap(img, cv2.COLORMAP_VIRIDIS) * (img[..., None] > 0)


def _range_image(points: np.ndarray, rows: int = 64, cols: int = 720) -> np.ndarray:
    """Range image [2 * rows, cols, 3]: elevation +3 to -25 degrees by azimuth."""
    import cv2

    r = np.linalg.norm(points[:, :3], axis=1)
    el = np.degrees(np.arctan2(points[:, 2], np.hypot(points[:, 0], points[:, 1])))
    az = np.arctan2(points[:, 1], points[:, 0])
    v = np.clip(((3.0 - el) / 28.0 * rows).astype(int), 0, rows - 1)
    u = np.clip(((np.pi - az) / (2 * np.pi) * cols).astype(int), 0, cols - 1)
    img = np.zeros((rows, cols), np.uint8)
    np.maximum.at(img, (v, u), np.clip(255 - r / 80.0 * 215, 40, 255).astype(np.uint8))
    img = cv2.resize(img, (cols, 2 * rows), interpolation=cv2.INTER_NEAREST)
    return cv2.applyColorMap(img, cv2.COLORMAP_MAGMA) * (img[..., None] > 0)


def write_png(path, real_view: dict, synthetic_view: dict) -> None:
    """Real on the left, synthetic on the right: bird's-eye scan, range image, camera."""
    import cv2

    columns = []
    for label, view in (("real", real_view), ("synthetic", synthetic_view)):
        image = view["image"]
        if image is None:
            image = np.zeros((*IMAGE_SIZE, 3), np.uint8)
        image = cv2.resize(image, (720, int(720 * IMAGE_SIZE[0] / IMAGE_SIZE[1])))[..., ::-1]
        bev = np.zeros((360, 720, 3), np.uint8)
        bev[:, 180:540] = _bev(view["scan"])
        col = np.concatenate([bev, _range_image(view["scan"]), image], axis=0)
        col = np.ascontiguousarray(col)
        cv2.putText(col, f"{label}: {view['name']}", (8, 20), 0, 0.5, (255, 255, 255), 1)
        columns.append(col)
    sheet = np.concatenate(
        [columns[0], np.full((len(columns[0]), 8, 3), 255, np.uint8), columns[1]], 1
    )
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), sheet):
        raise DataError(f"{path}: could not write the PNG")


def checked_png(path) -> Path:
    """`path` as a Path when OpenCV has a writer for its extension and the file can be
    made, else OutputError naming it: checked before any scan is read (cv2.imwrite found
    no writer only once both sequences had been read)."""
    import cv2

    path = Path(path)
    if not cv2.haveImageWriter(str(path)):
        kind = f"'{path.suffix}' files" if path.suffix else "a name without an extension"
        raise OutputError(f"--png {path}: OpenCV cannot write {kind}; expected e.g. .png or .jpg")
    return writable_file(path, "--png")


def report(real, synthetic, png=None, frames: int = 12) -> list[dict]:
    """Rows of the report (see the module docstring); writes the PNG when `png` is given."""
    real_stats, real_view = statistics(real, True, frames)
    synthetic_stats, synthetic_view = statistics(synthetic, False, frames)
    if png is not None:
        write_png(png, real_view, synthetic_view)
    return compare(real_stats, synthetic_stats)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m lcpr_jax.experiments.realism",
        description="Compare a synthetic sequence's scans and images with real KITTI ones.",
    )
    parser.add_argument("--real", required=True, help="real KITTI sequence folder (velodyne/)")
    parser.add_argument("--synthetic", required=True, help="synthetic sequence folder")
    parser.add_argument(
        "--png", default=None, help="side-by-side PNG (default: <synthetic>/realism.png)"
    )
    parser.add_argument(
        "--frames",
        type=int,
        default=12,
        help="scans per sequence for statistics (default: %(default)s)",
    )
    args = parser.parse_args(argv)
    png = args.png or str(Path(args.synthetic) / "realism.png")
    try:
        # Before any data is read: a bad count or output found at the end is time lost.
        checked_count(args.frames, "--frames")
        checked_png(png)
        rows = report(args.real, args.synthetic, png, args.frames)
    except LcprError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(format_table(rows))
    # NaN (no pair in a band) is not JSON: it is written as null.
    clean = [{k: (None if v != v else v) for k, v in r.items()} for r in rows]
    print(json.dumps({"realism": clean, "png": png}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
