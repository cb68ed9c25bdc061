"""Out-of-range cache sizes are one ConfigError sentence naming the key and option, before any
folder is made; a generic poses.csv row with an empty or folder file field names that row."""

import numpy as np
import pytest

from lcpr_jax.data.generic import read_generic_sequence
from lcpr_jax.data.pipeline import ensure_caches
from lcpr_jax.data.prepare import check_settings, main, prepare_sequence
from lcpr_jax.data.readers import read_sequence
from lcpr_jax.errors import ConfigError, DataError
from tests.data.fixtures import get_config, write_generic_sequence, write_kitti_sequence

N = 3
SIZE = (12, 16)
POINTS = 32

BAD = [
    # (keyword arguments of prepare_sequence, what the message must say)
    (dict(image_size=(0, 0)), r"data\.image_size \(--image-size\) = \(0, 0\): expected two"),
    (dict(image_size=(-4, 128)), r"data\.image_size \(--image-size\) = \(-4, 128\)"),
    (dict(image_size=(12,)), r"data\.image_size \(--image-size\) = \(12,\)"),
    (dict(image_size=(12.5, 16)), r"data\.image_size .* = \(12\.5, 16\)"),
    (dict(num_points=0), r"data\.num_points \(--num-points\) = 0: expected an integer >= 1"),
    (dict(num_points=-5), r"data\.num_points \(--num-points\) = -5: expected an integer"),
    (dict(num_points=True), r"data\.num_points \(--num-points\) = True"),
    (dict(max_range=-1.0), r"data\.max_range \(--max-range\) = -1\.0: expected a number >= 0"),
    (dict(max_range=float("nan")), r"data\.max_range \(--max-range\) = nan"),
    (dict(seed=-1), r"data\.seed \(--seed\) = -1: expected an integer >= 0"),
]


@pytest.fixture(scope="module")
def kitti(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitti")
    write_kitti_sequence(root, "00", num_frames=N, image_hw=(24, 32), num_points=100)
    return root


@pytest.mark.parametrize(("kwargs", "message"), BAD)
def test_bad_size_refused_before_any_folder(kitti, tmp_path, kwargs, message):
    seq = read_sequence("kitti", kitti, "00")
    settings = dict(image_size=SIZE, num_points=POINTS) | kwargs
    with pytest.raises(ConfigError, match=message):
        prepare_sequence(seq, tmp_path / "cache", progress=False, **settings)
    assert not (tmp_path / "cache").exists()


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("num_points", 0, r"data\.num_points \(--num-points\) = 0"),
        ("image_size", (0, 0), r"data\.image_size \(--image-size\) = \(0, 0\)"),
        ("max_range", -1.0, r"data\.max_range \(--max-range\) = -1\.0"),
    ],
)
def test_bad_size_of_a_data_config(kitti, tmp_path, key, value, message):
    # The path training and evaluation take (ensure_caches -> prepare_sequence).
    d = get_config("tiny").data
    d.format, d.root, d.cache_dir = "kitti", str(kitti), str(tmp_path / "c")
    d.image_size, d.num_points = SIZE, POINTS
    d[key] = value
    with pytest.raises(ConfigError, match=message):
        ensure_caches(d, ("00",), progress=False)
    assert not (tmp_path / "c").exists()


def test_bad_size_on_the_command_line(kitti, tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["--format", "kitti", "--root", str(kitti), "--sequences", "00", "--out", str(out)]
    assert main([*argv, "--num-points", "0", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: data.num_points (--num-points) = 0: expected an integer >= 1")
    assert "Traceback" not in err and err.count("\n") == 1
    assert not out.exists()
    for option in (["--range-image", "0", "900"], ["--verify-voxel", "-1"]):
        assert main([*argv, *option, "--quiet"]) == 2
        assert f"error: {option[0]} " in capsys.readouterr().err
        assert not out.exists()  # refused before the first cache is written


def test_small_sizes_are_valid(kitti, tmp_path):
    seq = read_sequence("kitti", kitti, "00")
    cache = prepare_sequence(seq, tmp_path / "cache", (1, 1), 8, max_range=0, progress=False)
    assert cache.images.shape == (N, 1, 1, 3) and cache.points.shape == (N, 8, 3)


def test_lidar_only_ignores_the_image_size(kitti, tmp_path):
    seq = read_sequence("kitti", kitti, "00", read_images=False)
    cache = prepare_sequence(seq, tmp_path / "cache", (0, 0), 8, progress=False)
    assert cache.images is None and cache.path.name == "00_8p"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(range_image=(0, 900)), r"--range-image \(0, 900\): expected two integers >= 1"),
        (dict(range_image=(64, -1)), r"--range-image \(64, -1\)"),
        (dict(verify_voxel=-1.0), r"--verify-voxel -1\.0: expected a number >= 0"),
        (dict(verify_voxel=float("inf")), r"--verify-voxel inf"),
    ],
)
def test_command_line_only_sizes(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        check_settings(SIZE, POINTS, **kwargs)


def test_good_settings_pass():
    check_settings()
    check_settings(np.array([96, 320]), np.int64(8), 50, 3, range_image=[64, 900], verify_voxel=0.6)
    check_settings(None, 1, 0.0, 0, range_image=None, verify_voxel=0)


def _blank(seq_dir, line: int, column: str, value: str = "") -> None:
    """Sets `column` of line `line` (1 = the header) of poses.csv to `value`."""
    poses = seq_dir / "poses.csv"
    rows = [r.split(",") for r in poses.read_text().splitlines()]
    rows[line - 1][rows[0].index(column)] = value
    poses.write_text("\n".join(",".join(r) for r in rows) + "\n")


@pytest.mark.parametrize("column", ["image", "scan"])
def test_generic_empty_file_field_names_the_line(tmp_path, column):
    write_generic_sequence(tmp_path, "s1", num_frames=4)
    _blank(tmp_path / "s1", 3, column)
    poses = tmp_path / "s1" / "poses.csv"
    with pytest.raises(DataError, match=f"poses {poses}: line 3 has an empty {column} field"):
        read_generic_sequence(tmp_path, "s1")


def test_generic_empty_image_field_ignored_when_lidar_only(tmp_path):
    write_generic_sequence(tmp_path, "s1", num_frames=4)
    _blank(tmp_path / "s1", 3, "image")
    assert not read_generic_sequence(tmp_path, "s1", read_images=False).has_images


def test_generic_image_that_is_a_folder(tmp_path, capsys):
    write_generic_sequence(tmp_path, "s1", num_frames=4)
    (tmp_path / "s1" / "images" / "sub.png").mkdir()
    _blank(tmp_path / "s1", 4, "image", "images/sub.png")
    argv = ["--format", "generic", "--root", str(tmp_path), "--sequences", "s1", "--quiet"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"sub.png: is a folder, expected an image file (line 4 of {tmp_path}" in err
    assert not (tmp_path / "cache").exists()
