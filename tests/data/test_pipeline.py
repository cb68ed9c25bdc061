"""ensure_caches: generate missing synthetic sequences, prepare, and do nothing the second time."""

import importlib
import json
import sys
import types

import numpy as np
import pytest

from lcpr_jax.data.pipeline import ensure_caches
from lcpr_jax.errors import ConfigError
from tests.data.fixtures import get_config, write_kitti_sequence


@pytest.fixture
def fake_generate(monkeypatch):
    """Stands in for lcpr_jax.data.synthetic.generate (contract 3) with the KITTI fixture."""
    calls = []

    def generate(root, sequence, preset, seed, num_frames, route_file=None, progress=True):
        calls.append((sequence, preset, seed, num_frames))
        write_kitti_sequence(root, sequence, num_frames=num_frames, seed=seed)
        return root / "sequences" / sequence

    # The world version is read from the real generator module under the fake package:
    # import it first, so the test does not depend on another test having done so.
    importlib.import_module("lcpr_jax.data.synthetic.generator")
    module = types.ModuleType("lcpr_jax.data.synthetic")
    module.generate = generate
    monkeypatch.setitem(sys.modules, "lcpr_jax.data.synthetic", module)
    return calls


def synthetic_config(root):
    d = get_config("tiny").data
    d.root = str(root)
    d.image_size, d.num_points = (12, 16), 32
    d.synthetic_sequences = (("00", "urban-loop", 0, 6), ("01", "urban-loop", 1, 5))
    return d


def test_synthetic_generated_once_and_cached(tmp_path, fake_generate):
    d = synthetic_config(tmp_path)
    caches = ensure_caches(d, ["00", "01"], progress=False)
    assert fake_generate == [("00", "urban-loop", 0, 6), ("01", "urban-loop", 1, 5)]
    assert [len(c) for c in caches] == [6, 5]
    assert caches[0].path == tmp_path / "cache" / "00_12x16_32p"
    stamps = {f: f.stat().st_mtime_ns for c in caches for f in c.path.iterdir()}
    again = ensure_caches(d, ["00", "01"], progress=False)
    assert len(fake_generate) == 2
    assert {f: f.stat().st_mtime_ns for c in again for f in c.path.iterdir()} == stamps
    np.testing.assert_array_equal(again[1].points, caches[1].points)


def test_cut_short_generation_is_redone(tmp_path, fake_generate):
    d = synthetic_config(tmp_path)
    write_kitti_sequence(tmp_path, "00", num_frames=3)  # a run stopped after 3 of 6 frames
    ensure_caches(d, ["00"], progress=False)
    assert fake_generate == [("00", "urban-loop", 0, 6)]


def test_other_world_arguments_regenerate(tmp_path, fake_generate):
    d = synthetic_config(tmp_path)
    write_kitti_sequence(tmp_path, "00", num_frames=6)
    marker = {"preset": "urban-loop", "seed": 5, "num_frames": 6, "complete": True}
    (tmp_path / "sequences" / "00" / "synthetic.json").write_text(json.dumps(marker))
    ensure_caches(d, ["00"], progress=False)
    assert fake_generate == [("00", "urban-loop", 0, 6)]  # the config asks for seed 0


def test_another_configs_town_is_kept_and_named(tmp_path, fake_generate):
    """A complete town of the current world made with other arguments (tiny's 120 frames
    where the demo's 400 are) is someone's data: refused, not generated over."""
    from lcpr_jax.data.synthetic.generator import WORLD_VERSION

    d = synthetic_config(tmp_path)
    write_kitti_sequence(tmp_path, "00", num_frames=4)
    marker = {"preset": "urban-loop", "seed": 0, "num_frames": 4, "complete": True}
    marker |= {"sensor": "real", "world_version": WORLD_VERSION}
    (tmp_path / "sequences" / "00" / "synthetic.json").write_text(json.dumps(marker))
    with pytest.raises(
        ConfigError, match="holds urban-loop seed 0 with 4 frames.*another data.root"
    ):
        ensure_caches(d, ["00"], progress=False)
    assert (
        fake_generate == [] and len(list((tmp_path / "sequences" / "00").glob("velodyne/*"))) == 4
    )


def test_unknown_synthetic_sequence(tmp_path, fake_generate):
    with pytest.raises(ConfigError, match="'07': not in data.synthetic_sequences"):
        ensure_caches(synthetic_config(tmp_path), ["07"], progress=False)


def test_real_format_and_cache_dir(tmp_path):
    write_kitti_sequence(tmp_path / "kitti", "05", num_frames=4)
    d = get_config("tiny").data
    d.format, d.root, d.cache_dir = "kitti", str(tmp_path / "kitti"), str(tmp_path / "c")
    d.image_size, d.num_points = (12, 16), 32
    (cache,) = ensure_caches(d, ("05",), progress=False)
    assert cache.path == tmp_path / "c" / "05_12x16_32p" and len(cache) == 4


@pytest.mark.slow
def test_with_the_synthetic_world(tmp_path):
    d = synthetic_config(tmp_path)
    d.synthetic_sequences = (("00", "urban-loop", 0, 8),)
    (cache,) = ensure_caches(d, ["00"], progress=False)
    assert len(cache) == 8 and np.isfinite(cache.points).all()
    assert (np.diff(cache.timestamps) > 0).all() and np.ptp(cache.positions[:, :2]) > 10.0
    assert cache.images.std() > 5.0  # a rendered street, not a blank frame
