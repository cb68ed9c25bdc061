"""Range images of the full scans, stored beside a sequence's cache when a config asks.

`data.range_image.height > 0` asks for them (the overlap_transformer recipe does): the
network then takes the range image of the whole scan, as OverlapTransformer does, rather
than one projected from the `data.num_points` resampled points. Layout, inside the
sequence's cache folder:
  range_images.npy   float32 [N, height, width]  metres, -1 where no point falls
  range_images.json  the projection's settings; `complete: true` is written last, so a
                     stopped run, or other settings, recompute the file
"""

from __future__ import annotations

import json
import time

import numpy as np
from tqdm import tqdm

from lcpr_jax.data.cache import SequenceCache
from lcpr_jax.data.npy import open_npy
from lcpr_jax.errors import ConfigError, DataError
from lcpr_jax.ops.range_image import project

RANGE_FILE = "range_images.npy"
RANGE_META = "range_images.json"
PROJECTION_KEYS = ("height", "width", "fov_up", "fov_down", "max_range")


def range_image_params(data_config) -> dict | None:
    """The projection settings of `data.range_image`, or None when range images are off."""
    r = data_config.get("range_image")
    if r is None or int(r.height) <= 0:
        return None
    if int(r.width) <= 0 or float(r.max_range) <= 0 or float(r.fov_up) <= float(r.fov_down):
        raise ConfigError(
            f"data.range_image {dict(r)}: expected width > 0, max_range > 0 and fov_up > fov_down"
        )
    return {
        "height": int(r.height),
        "width": int(r.width),
        "fov_up": float(r.fov_up),
        "fov_down": float(r.fov_down),
        "max_range": float(r.max_range),
    }


def supplied_extras(data_config) -> dict[str, str]:
    """The inputs beyond images and points that batches and embeddings carry under
    `data_config`, each with the setting that asks for it: {"range_images":
    "data.range_image.height=64"} when range images are on, else {}. Whether a model
    reads them is the model's to say (`lcpr_jax.models.inputs.check_inputs`)."""
    if range_image_params(data_config) is None:
        return {}
    return {"range_images": f"data.range_image.height={data_config.range_image.height}"}


def _read_meta(cache: SequenceCache) -> dict:
    try:
        meta = json.loads((cache.path / RANGE_META).read_text())
    except (OSError, ValueError):  # missing, not UTF-8, not JSON
        return {}
    return meta if isinstance(meta, dict) else {}


def ensure_range_images(cache: SequenceCache, sequence, params: dict, progress: bool = True):
    """Attaches `cache.range_images` (memory-mapped float32 `[N, H, W]`), projecting every
    full scan of `sequence` (the listing the cache was prepared from) when the stored ones
    are missing, unfinished or made with other settings. Returns the cache."""
    meta = _read_meta(cache)
    file = cache.path / RANGE_FILE
    made = {k: meta.get(k) for k in PROJECTION_KEYS}
    if (
        meta.get("complete")
        and made == params
        and meta.get("cache") == cache.meta.get("fingerprint")
    ):
        try:
            cache.range_images = _open(file, len(cache), params)
            return cache
        except DataError:
            pass  # damaged since it was written: compute it again
    if len(sequence) != len(cache):
        raise DataError(
            f"cache {cache.path}: {len(cache)} frames but its sequence lists {len(sequence)}; "
            "prepare the cache again"
        )
    (cache.path / RANGE_META).unlink(missing_ok=True)
    shape = (len(cache), params["height"], params["width"])
    out = np.lib.format.open_memmap(file, mode="w+", dtype=np.float32, shape=shape)
    frames = tqdm(
        enumerate(sequence.frames),
        total=len(sequence),
        desc=f"range images {cache.name}",
        unit="frame",
        disable=not progress,
        leave=False,
    )
    for i, frame in frames:
        scan = sequence.read_scan(frame.scan_path)  # DataError naming a bad file
        out[i] = project(scan, **params)  # non-finite points fall in no pixel
    out.flush()
    del out  # closed before the meta says complete
    record = {
        **params,
        "cache": cache.meta.get("fingerprint"),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "complete": True,
    }
    tmp = cache.path / (RANGE_META + ".tmp")
    tmp.write_text(json.dumps(record, indent=2))
    tmp.replace(cache.path / RANGE_META)
    cache.range_images = _open(file, len(cache), params)
    return cache


def _open(file, n: int, params: dict) -> np.ndarray:
    arr = open_npy(file, "range images")
    shape = (n, params["height"], params["width"])
    if arr.shape != shape or arr.dtype != np.float32:
        raise DataError(f"range images {file}: {arr.shape} {arr.dtype}, expected {shape} float32")
    return arr


def lidar_extras(cache: SequenceCache, rows, data_config) -> dict:
    """The extra network inputs of frames `rows` (an index or slice) of `cache`:
    {"range_images": float32 `[..., H, W]`} when `data.range_image` asks, else {}."""
    if range_image_params(data_config) is None:
        return {}
    if cache.range_images is None:
        raise DataError(
            f"cache {cache.path}: no range images, but data.range_image asks for them; open it "
            "through lcpr_jax.data.pipeline.ensure_caches, which computes them"
        )
    return {"range_images": np.asarray(cache.range_images[rows], np.float32)}
