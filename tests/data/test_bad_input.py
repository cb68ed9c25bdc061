"""Malformed input: one DataError sentence naming the file, conversions warn, the cache keeps
every frame written before the failure."""

import json
import shutil

import cv2
import numpy as np
import pytest

from lcpr_jax.data.cache import SequenceCache
from lcpr_jax.data.generic import read_generic_sequence
from lcpr_jax.data.images import ImageConversionWarning
from lcpr_jax.data.nclt import read_nclt_sequence
from lcpr_jax.data.prepare import PROGRESS, prepare_sequence
from lcpr_jax.data.readers import read_sequence
from lcpr_jax.data.scans import read_nclt_bin, read_npy, read_scan
from lcpr_jax.errors import ConfigError, DataError
from tests.data.fixtures import write_generic_sequence, write_kitti_sequence, write_nclt_session

N = 10
SIZE = (12, 16)
POINTS = 64


def _prepare(root, **kwargs):
    seq = read_sequence("kitti", root, "00", **kwargs)
    return prepare_sequence(seq, root / "cache", SIZE, POINTS, progress=False)


@pytest.fixture
def kitti(tmp_path):
    write_kitti_sequence(tmp_path, "00", num_frames=N)
    return tmp_path


def _velo(root, i):
    return root / "sequences" / "00" / "velodyne" / f"{i:06d}.bin"


def _image(root, i):
    return root / "sequences" / "00" / "image_2" / f"{i:06d}.png"


def _truncate(path):
    path.write_bytes(path.read_bytes()[:-3])


def _empty(path):
    path.write_bytes(b"")


def _nan(path):
    np.full((20, 4), np.nan, np.float32).tofile(path)


FRAME_FAULTS = {
    "size not a multiple of 16": (_velo, _truncate, "not a multiple of 16"),
    "empty scan": (_velo, _empty, "empty"),
    "all-NaN scan": (_velo, _nan, "NaN"),
    "unreadable image": (_image, lambda p: p.write_bytes(b"not a png"), "unreadable"),
}


@pytest.mark.parametrize("fault", sorted(FRAME_FAULTS))
def test_frame_fault_names_file_and_keeps_written_frames(kitti, tmp_path_factory, fault):
    clean_root = tmp_path_factory.mktemp("clean")
    shutil.copytree(kitti / "sequences", clean_root / "sequences")
    shutil.copytree(kitti / "poses", clean_root / "poses")
    clean = _prepare(clean_root)

    where, damage, words = FRAME_FAULTS[fault]
    bad = where(kitti, 6)
    original = bad.read_bytes()
    damage(bad)
    with pytest.raises(DataError, match=words) as err:
        _prepare(kitti)
    assert bad.name in str(err.value)
    out = kitti / "cache" / clean.path.name
    assert json.loads((out / PROGRESS).read_text())["done"] == 6
    assert not (out / "meta.json").exists()
    with pytest.raises(DataError, match="no meta.json"):
        SequenceCache.open(out)
    kept = np.load(out / "points.npy", mmap_mode="r")
    np.testing.assert_array_equal(kept[:6], clean.points[:6])

    # Fixed, the run resumes at frame 6 and ends with the same cache as a clean run.
    bad.write_bytes(original)
    seq = read_sequence("kitti", kitti, "00")
    read = []
    inner = seq.read_scan
    seq.read_scan = lambda path: read.append(path.name) or inner(path)
    resumed = prepare_sequence(seq, kitti / "cache", SIZE, POINTS, progress=False)
    assert sorted(read) == [f"{i:06d}.bin" for i in range(6, N)]
    np.testing.assert_array_equal(resumed.points, clean.points)
    np.testing.assert_array_equal(resumed.images, clean.images)
    assert not (out / PROGRESS).exists()


def test_grayscale_image_converted_with_warning(kitti):
    gray = _image(kitti, 3)
    cv2.imwrite(str(gray), np.full((24, 32), 77, np.uint8))
    with pytest.warns(ImageConversionWarning, match="000003.png: grayscale"):
        cache = _prepare(kitti)
    assert (cache.images[3] == 77).all()


def test_wrongly_sized_image_resized_with_warning(kitti):
    odd = _image(kitti, 4)
    cv2.imwrite(str(odd), np.full((48, 50, 3), 200, np.uint8))
    with pytest.warns(ImageConversionWarning, match=r"000004.png: 50x48 \(WxH\), resized"):
        cache = _prepare(kitti)
    assert cache.images.shape == (N, *SIZE, 3) and (cache.images[4] == 200).all()


def test_missing_image(kitti):
    _image(kitti, 4).unlink()
    with pytest.raises(DataError, match=r"000004.png: file not found"):
        read_sequence("kitti", kitti, "00")


def test_more_scans_than_poses(kitti):
    poses = kitti / "poses" / "00.txt"
    poses.write_text("".join(poses.read_text().splitlines(keepends=True)[:-1]))
    with pytest.raises(DataError, match=f"{N - 1} poses but {N} scans") as err:
        read_sequence("kitti", kitti, "00")
    assert "00.txt" in str(err.value)


def test_more_poses_than_scans(kitti):
    _velo(kitti, N - 1).unlink()
    _image(kitti, N - 1).unlink()
    with pytest.raises(DataError, match=f"{N} poses but {N - 1} scans") as err:
        read_sequence("kitti", kitti, "00")
    assert "00.txt" in str(err.value)


def test_poses_line_not_12_numbers(kitti):
    poses = kitti / "poses" / "00.txt"
    lines = poses.read_text().splitlines()
    lines[4] = " ".join(lines[4].split()[:11])
    poses.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"00.txt: line 5 has 11 fields.*expected 12 numbers"):
        read_sequence("kitti", kitti, "00")


def test_timestamp_gap(kitti):
    times = kitti / "sequences" / "00" / "times.txt"
    times.write_text("".join(f"{i + (30 if i >= 5 else 0):.6e}\n" for i in range(N)))
    with pytest.raises(DataError, match=r"times.txt: a gap of 31.000 s between frames 4 and 5"):
        read_sequence("kitti", kitti, "00")
    assert len(read_sequence("kitti", kitti, "00", allow_gaps=True)) == N


def test_timestamp_gap_message_names_both_switches(kitti):
    times = kitti / "sequences" / "00" / "times.txt"
    times.write_text("".join(f"{i + (100 if i >= 5 else 0):.6e}\n" for i in range(N)))
    with pytest.raises(DataError, match=r"data\.allow_time_gaps, or prepare's --allow-time-gaps"):
        read_sequence("kitti", kitti, "00")


@pytest.mark.parametrize("factor", [-1.0, float("nan"), "five"])
def test_max_gap_factor_below_zero_or_nan_is_refused(kitti, factor):
    """0 turns the gap check off (configs/default.py); a negative factor or NaN did too,
    unnoticed, where the default refuses the gap."""
    times = kitti / "sequences" / "00" / "times.txt"
    times.write_text("".join(f"{i + (100 if i >= 5 else 0):.6e}\n" for i in range(N)))
    with pytest.raises(ConfigError, match=r"^data\.max_gap_factor .*0 turns the gap check off"):
        read_sequence("kitti", kitti, "00", max_gap_factor=factor)
    assert len(read_sequence("kitti", kitti, "00", max_gap_factor=0)) == N


def test_timestamps_going_backwards(kitti):
    times = kitti / "sequences" / "00" / "times.txt"
    times.write_text("".join(f"{t:.6e}\n" for t in [0, 1, 2, 1.5, 4, 5, 6, 7, 8, 9]))
    with pytest.raises(DataError, match="times.txt: frame 3 .* is not after frame 2"):
        read_sequence("kitti", kitti, "00")


def test_unreadable_scan_formats(tmp_path):
    packed = tmp_path / "1.bin"
    packed.write_bytes(b"\0" * 12)
    with pytest.raises(DataError, match="1.bin: 12 bytes is not a multiple of 8"):
        read_nclt_bin(packed)
    flat = tmp_path / "flat.npy"
    np.save(flat, np.zeros(5))
    with pytest.raises(DataError, match=r"flat.npy: array of shape \(5,\)"):
        read_npy(flat)
    with pytest.raises(DataError, match="scan.las: unknown suffix"):
        read_scan(tmp_path / "scan.las")
    with pytest.raises(DataError, match="missing.bin: cannot be read"):
        read_scan(tmp_path / "missing.bin")


def test_generic_scans_and_rows_must_agree(tmp_path):
    write_generic_sequence(tmp_path, "run1", num_frames=4)
    extra = tmp_path / "run1" / "scans" / "9999.npy"
    np.save(extra, np.zeros((3, 3), np.float32))
    with pytest.raises(DataError, match="1 scans have no row in .*poses.csv .*first 9999.npy"):
        read_generic_sequence(tmp_path, "run1")
    extra.unlink()
    (tmp_path / "run1" / "scans" / "0001.npy").unlink()
    with pytest.raises(DataError, match="0001.npy: file not found, but .*poses.csv has a pose"):
        read_generic_sequence(tmp_path, "run1")


@pytest.mark.parametrize(
    "old, new, words",
    [
        ("image", "imgae", "column 'imgae' where 'image' is expected"),  # read LiDAR-only
        ("qw", "qww", "column 'qww' where 'qw' is expected"),  # orientations dropped
        ("qw", "heading", "['qx', 'qy', 'qz'] but not ['qw']"),
        ("image", "scan", "header repeats ['scan']"),
    ],
)
def test_generic_header_of_unsure_meaning(tmp_path, old, new, words):
    write_generic_sequence(tmp_path, "run1", num_frames=4)
    path = tmp_path / "run1" / "poses.csv"
    header, rest = path.read_text().split("\n", 1)
    path.write_text(",".join(new if c == old else c for c in header.split(",")) + "\n" + rest)
    with pytest.raises(DataError, match="poses .*poses.csv: header") as caught:
        read_generic_sequence(tmp_path, "run1")
    assert words in str(caught.value)


def test_generic_extra_columns_are_ignored(tmp_path):
    write_generic_sequence(tmp_path, "run1", num_frames=4)
    path = tmp_path / "run1" / "poses.csv"
    lines = path.read_text().splitlines()
    path.write_text("\n".join([lines[0] + ",operator"] + [ln + ",ann" for ln in lines[1:]]))
    seq = read_generic_sequence(tmp_path, "run1")
    assert len(seq) == 4 and all(f.image_path.is_file() for f in seq.frames)


def test_nclt_scan_without_image(tmp_path):
    write_nclt_session(tmp_path, num_frames=4)
    cam = tmp_path / "2012-01-15" / "lb3" / "Cam5"
    victim = sorted(cam.iterdir())[2]
    victim.unlink()
    with pytest.raises(DataError, match=r"nearest image in .*Cam5 is 0.200 s away"):
        read_nclt_sequence(tmp_path, "2012-01-15")
