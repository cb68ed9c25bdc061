"""Range images of the full scans in the cache (data.range_image), and where they reach."""

import json

import numpy as np
import pytest

from lcpr_jax.data.pipeline import ensure_caches
from lcpr_jax.data.range_cache import RANGE_FILE, RANGE_META, lidar_extras
from lcpr_jax.data.scans import read_kitti_bin
from lcpr_jax.data.tuples import TupleBatches
from lcpr_jax.errors import ConfigError, DataError
from lcpr_jax.ops.range_image import project
from tests.data.fixtures import get_config, write_kitti_sequence


def kitti_data(root, num_frames=6, variant="tiny+overlap_transformer"):
    write_kitti_sequence(root, "00", num_frames=num_frames, num_points=2000)
    d = get_config(variant).data
    d.format, d.root = "kitti", str(root)
    d.image_size, d.num_points = (12, 16), 32
    return d


def test_recipe_asks_for_the_networks_projection():
    config = get_config("overlap_transformer")
    r, m = config.data.range_image, config.model.baseline
    assert (r.height, r.width, r.max_range) == (m.height, m.width, m.max_range) == (32, 360, 50.0)
    assert (r.fov_up, r.fov_down) == (m.fov_up, m.fov_down) == (3.0, -25.0)
    config.data.range_image.width = 180  # one setting drives the cache and the network
    assert config.model.baseline.width == 180
    assert get_config("").data.range_image.height == 0
    assert get_config("paper+overlap_transformer").data.range_image.width == 900


def test_range_images_are_of_the_full_scan_and_computed_once(tmp_path):
    d = kitti_data(tmp_path)
    (cache,) = ensure_caches(d, ["00"], progress=False)
    params = dict(height=16, width=90, fov_up=3.0, fov_down=-25.0, max_range=50.0)
    assert cache.range_images.shape == (6, 16, 90) and cache.range_images.dtype == np.float32
    scan = read_kitti_bin(tmp_path / "sequences" / "00" / "velodyne" / "000003.bin")
    np.testing.assert_array_equal(cache.range_images[3], project(scan, **params))
    # All 2000 points of the scan, not the 32 resampled ones, fill the image.
    assert (cache.range_images[3] > 0).sum() > 10 * d.num_points
    stamp = (cache.path / RANGE_FILE).stat().st_mtime_ns
    (again,) = ensure_caches(d, ["00"], progress=False)
    assert (again.path / RANGE_FILE).stat().st_mtime_ns == stamp
    d.range_image.width = 45  # other settings: recomputed, in the same cache folder
    (wider,) = ensure_caches(d, ["00"], progress=False)
    assert wider.path == cache.path and wider.range_images.shape == (6, 16, 45)
    assert json.loads((cache.path / RANGE_META).read_text())["width"] == 45


def test_an_interrupted_projection_is_redone(tmp_path):
    d = kitti_data(tmp_path)
    (cache,) = ensure_caches(d, ["00"], progress=False)
    meta = cache.path / RANGE_META
    meta.write_text(meta.read_text().replace('"complete": true', '"complete": false'))
    (cache.path / RANGE_FILE).write_bytes(b"truncated")
    (again,) = ensure_caches(d, ["00"], progress=False)
    np.testing.assert_array_equal(again.range_images, cache.range_images)


def test_off_by_default_and_bad_settings_named(tmp_path):
    d = kitti_data(tmp_path, variant="tiny")
    (cache,) = ensure_caches(d, ["00"], progress=False)
    assert cache.range_images is None and not (cache.path / RANGE_FILE).exists()
    assert lidar_extras(cache, slice(0, 2), d) == {}
    d.range_image.height = 16
    d.range_image.width = 90
    with pytest.raises(DataError, match=r"no range images, but data.range_image asks"):
        lidar_extras(cache, slice(0, 2), d)
    d.range_image.fov_up = -30.0
    with pytest.raises(ConfigError, match=r"data.range_image .*fov_up > fov_down"):
        ensure_caches(d, ["00"], progress=False)


def test_training_batches_carry_the_range_images_of_their_frames(tmp_path):
    d = kitti_data(tmp_path, num_frames=40)
    d.num_negatives, d.augment, d.prefetch = 1, True, 0
    (cache,) = ensure_caches(d, ["00"], progress=False)
    batches = TupleBatches([cache], d, batch_size=2, seed=0)
    batch = batches.make_batch(0, 0)
    ids, _ = batches.tuple_ids(0, 0)
    assert batch["range_images"].shape == (2, 3, 16, 90)
    np.testing.assert_array_equal(batch["range_images"], np.asarray(cache.range_images)[ids])
    d.range_image.height = 0
    assert "range_images" not in TupleBatches([cache], d, batch_size=2, seed=0).make_batch(0, 0)


def test_prepare_command_stores_range_images(tmp_path, capsys):
    from lcpr_jax.data.cache import SequenceCache
    from lcpr_jax.data.prepare import main

    write_kitti_sequence(tmp_path, "00", num_frames=3, num_points=500)
    argv = ["--format", "kitti", "--root", str(tmp_path), "--sequences", "00", "--quiet"]
    argv += ["--image-size", "8", "12", "--num-points", "16", "--range-image", "8", "60"]
    assert main(argv) == 0
    cache = SequenceCache.open(tmp_path / "cache" / "00_8x12_16p")
    ranges = np.load(cache.path / RANGE_FILE)
    assert ranges.shape == (3, 8, 60) and (ranges > 0).sum() > 3 * 16
