"""LiDAR-only sequences (no `image` column, or data.lidar_only): read, prepared, trained and
evaluated with no image anywhere (no file read or written, no array, no zeros), and a
model that needs images stops with one sentence naming the sequence."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lcpr_jax.data import images as image_io
from lcpr_jax.data import prepare as prepare_module
from lcpr_jax.data.cache import SequenceCache
from lcpr_jax.data.generic import read_generic_sequence
from lcpr_jax.data.pipeline import ensure_caches
from lcpr_jax.data.readers import read_sequence
from lcpr_jax.errors import ConfigError, DataError
from tests.data.fixtures import get_config, write_generic_sequence, write_kitti_sequence
from tests.train.tiny_data import tiny_config

NUM_PLACES = 6


def write_lidar_only_sequence(root: Path, name: str = "00", num_frames: int = 36) -> Path:
    """A generic sequence without an image column: a route that visits NUM_PLACES places
    60 m apart in turn (a revisit every NUM_PLACES frames, 1 s apart), each place a fixed
    random cloud plus per-frame noise, as .npy scans."""
    rng = np.random.default_rng(5)
    seq = Path(root) / name
    (seq / "scans").mkdir(parents=True)
    clouds = rng.normal(0.0, 10.0, (NUM_PLACES, 300, 3)).astype(np.float32)
    rows = ["timestamp,x,y,z,qx,qy,qz,qw,scan"]
    for i in range(num_frames):
        place = i % NUM_PLACES
        points = clouds[place] + rng.normal(0.0, 0.2, clouds[place].shape).astype(np.float32)
        np.save(seq / "scans" / f"{i:04d}.npy", points)
        x = 60.0 * place + rng.normal(0.0, 0.5)
        rows.append(f"{float(i):.1f},{x:.3f},0,0,0,0,0,1,scans/{i:04d}.npy")
    (seq / "poses.csv").write_text("\n".join(rows) + "\n")
    return seq


def lidar_config(root: Path, variant: str = "lidar_only"):
    """The tiny config on a LiDAR-only generic folder: train and validate 00, evaluate 00."""
    config = tiny_config(max_steps=2, batch_size=2)
    if variant == "lidar_only":
        config.model.branches = ("points",)
    config.data.format = "generic"
    config.data.root = str(root)
    config.data.cache_dir = str(root / "cache")
    config.data.train_sequences = ("00",)
    config.data.val_sequences = ("00",)
    config.data.d_neg = 30.0
    config.data.time_exclusion_s = 3.0
    config.data.augment = True  # colour jitter must not look for an image
    config.eval.sequences = ("00",)
    config.eval.min_gap = 3
    config.eval.batch_size = 4
    config.train.eval_every = 2
    config.train.checkpoint_every = 2
    return config


@pytest.fixture
def no_image_reads(monkeypatch):
    """Any image read or decode fails the test."""

    def refuse(*args, **kwargs):
        raise AssertionError(f"an image was read: {args}")

    monkeypatch.setattr(image_io, "read_image", refuse)
    monkeypatch.setattr(image_io, "image_size", refuse)
    monkeypatch.setattr(prepare_module, "read_image", refuse)
    monkeypatch.setattr(prepare_module, "read_image_size", refuse)


def _image_files(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if "image" in p.name]


def test_generic_without_image_column_reads_lidar_only(tmp_path):
    write_lidar_only_sequence(tmp_path, num_frames=8)
    seq = read_generic_sequence(tmp_path, "00")
    assert len(seq) == 8 and not seq.has_images
    assert all(f.image_path is None for f in seq.frames)
    assert seq.read_scan(seq.frames[0].scan_path).shape == (300, 3)


def test_read_images_false_ignores_images_of_any_reader(tmp_path):
    """Generic with an image column, KITTI and the synthetic layout list LiDAR-only when
    asked, and then need no image folder at all."""
    write_generic_sequence(tmp_path / "generic", "run1", num_frames=4)
    for image in (tmp_path / "generic" / "run1" / "images").iterdir():
        image.unlink()  # not looked at
    seq = read_sequence("generic", tmp_path / "generic", "run1", read_images=False)
    assert not seq.has_images and len(seq) == 4
    write_kitti_sequence(tmp_path / "kitti", "05", 6, image_hw=(4, 6), num_points=20)
    image_dir = tmp_path / "kitti" / "sequences" / "05" / "image_2"
    for image in image_dir.iterdir():
        image.unlink()
    image_dir.rmdir()
    with pytest.raises(DataError, match="image_2"):
        read_sequence("kitti", tmp_path / "kitti", "05")
    seq = read_sequence("kitti", tmp_path / "kitti", "05", read_images=False)
    assert not seq.has_images and len(seq) == 6


def test_prepare_writes_no_image(tmp_path, no_image_reads):
    write_lidar_only_sequence(tmp_path, num_frames=10)
    config = lidar_config(tmp_path)
    (cache,) = ensure_caches(config.data, ["00"])
    assert cache.images is None and cache.lidar_only
    assert cache.points.shape == (10, config.data.num_points, 3)
    assert cache.path.name == f"00_{config.data.num_points}p"
    assert cache.meta["lidar_only"] is True and cache.meta["image_size"] is None
    assert _image_files(tmp_path / "cache") == []
    reopened = SequenceCache.open(cache.path)
    assert reopened.images is None
    np.testing.assert_array_equal(reopened.points, cache.points)
    (again,) = ensure_caches(config.data, ["00"])  # complete: only opened
    assert again.meta["created"] == cache.meta["created"]


def test_bad_lidar_only_input_gets_one_sentence(tmp_path):
    seq = write_lidar_only_sequence(tmp_path, num_frames=6)
    (seq / "scans" / "0003.npy").unlink()
    with pytest.raises(DataError, match=r"scan .*0003\.npy: file not found"):
        read_generic_sequence(tmp_path, "00")
    np.save(seq / "scans" / "0003.npy", np.full((5, 3), np.nan, np.float32))
    config = lidar_config(tmp_path)
    with pytest.raises(DataError, match=r"scan .*0003\.npy: all 5 points are NaN"):
        ensure_caches(config.data, ["00"])
    lines = (seq / "poses.csv").read_text().splitlines()
    (seq / "poses.csv").write_text("\n".join([lines[0].replace(",scan", ""), *lines[1:]]))
    with pytest.raises(DataError, match=r"header lacks \['scan'\]"):
        read_generic_sequence(tmp_path, "00")


def test_a_name_found_nowhere_lists_the_sequences(tmp_path):
    write_lidar_only_sequence(tmp_path, "05", num_frames=4)
    write_lidar_only_sequence(tmp_path, "06", num_frames=4)
    with pytest.raises(DataError, match=r"generic sequence '5': .*found .* are '05', '06'$"):
        read_sequence("generic", tmp_path, "5")


@pytest.mark.slow  # ~3 minutes on 2 busy cores: two compiles of the point branch
def test_train_and_evaluate_lidar_only_end_to_end(tmp_path, no_image_reads, monkeypatch):
    """Prepare, train 2 steps (with a validation), evaluate with the loop protocol: no
    image anywhere, and the network is never handed one."""
    from lcpr_jax.data.tuples import TupleBatches
    from lcpr_jax.evaluation.run import evaluate
    from lcpr_jax.models.lcpr import LCPRNet
    from lcpr_jax.train.loop import train_and_evaluate

    write_lidar_only_sequence(tmp_path)
    config = lidar_config(tmp_path)
    handed = []
    real_call = LCPRNet.__call__

    def spy(self, images, points, train=False):
        handed.append(images)
        return real_call(self, images, points, train)

    monkeypatch.setattr(LCPRNet, "__call__", spy)
    made = []
    real_batch = TupleBatches.make_batch
    monkeypatch.setattr(
        TupleBatches, "make_batch", lambda s, e, b: made.append(real_batch(s, e, b)) or made[-1]
    )
    result = train_and_evaluate(config, tmp_path / "run")
    assert result["step"] == 2
    # Points and the geometry batch_hard reads (positions, groups); no image array at all.
    assert made and all(set(b) == {"points", "positions", "groups"} for b in made)
    results = evaluate(config, tmp_path / "run", checkpoint="latest", progress=False)
    methods = results["methods"]
    assert {"LCPR", "LCPR (untrained)", "Scan Context"} <= set(methods)
    for per_seq in methods.values():
        assert 0.0 <= per_seq["00"]["max_f1"] <= 1.0
    assert methods["Scan Context"]["00"]["max_f1"] > 0.5  # the places are distinct clouds
    assert handed and all(images is None for images in handed)
    assert _image_files(tmp_path / "cache") == []


def test_camera_model_on_lidar_only_stops_naming_sequence_and_variants(tmp_path):
    from lcpr_jax.evaluation.run import evaluate
    from lcpr_jax.train.loop import train_and_evaluate

    write_lidar_only_sequence(tmp_path, num_frames=12)
    config = lidar_config(tmp_path, variant="default")  # image, points and fusion branches
    pattern = (
        r"sequence '00' is LiDAR-only \(no images\) but model.name='lcpr' with branches "
        r"\('image', 'points', 'fusion'\) needs images; the variants that would run on it: "
        r"lidar_only, pointnetvlad, overlap_transformer"
    )
    with pytest.raises(ConfigError, match=pattern):
        train_and_evaluate(config, tmp_path / "run")
    with pytest.raises(ConfigError, match=pattern):
        evaluate(config, tmp_path / "run", checkpoint="none", progress=False)
    config.model.name = "netvlad"
    config.model.branches = ("image",)
    with pytest.raises(ConfigError, match=r"sequence '00' is LiDAR-only .* model.name='netvlad'"):
        evaluate(config, tmp_path / "run", checkpoint="none", progress=False)


def test_loop_detector_takes_frames_without_images(tmp_path):
    import jax

    from lcpr_jax.evaluation.loop_detector import LoopDetector
    from lcpr_jax.models import build_model
    from lcpr_jax.train.state import init_variables

    config = get_config("tiny+pointnetvlad")  # LiDAR-only and quick to compile
    model = build_model(config.model)
    variables = init_variables(model, jax.random.key(0), config.data.image_size, 1024)
    detector = LoopDetector(model, variables, config.data, threshold=10.0, min_gap=1)
    rng = np.random.default_rng(0)
    scan = rng.normal(0, 10, (500, 3)).astype(np.float32)
    assert detector.add(None, scan) is None
    match = detector.add(None, scan)
    assert match is not None and match.index == 0
    camera = build_model(lidar_config(tmp_path, variant="default").model)
    with pytest.raises(DataError, match="loop detector image: None .* lidar_only, pointnetvlad"):
        LoopDetector(camera, None, config.data).add(None, scan)  # refused before the forward


def test_split_generic_shares_files_and_splits_in_time(tmp_path):
    from lcpr_jax.data.split_generic import split_generic

    write_lidar_only_sequence(tmp_path, "05", num_frames=20)
    assert split_generic(tmp_path, "05", at=0.75) == ("05-train", "05-val")
    train = read_generic_sequence(tmp_path, "05-train")
    val = read_generic_sequence(tmp_path, "05-val")
    whole = read_generic_sequence(tmp_path, "05")
    assert (len(train), len(val)) == (15, 5) and not train.has_images
    assert [f.scan_path.resolve() for f in train.frames + val.frames] == [
        f.scan_path.resolve() for f in whole.frames
    ]
    assert not (tmp_path / "05-train" / "scans").exists()  # no copy
    with pytest.raises(ConfigError, match="--at 1.5"):
        split_generic(tmp_path, "05", at=1.5)


def test_split_generic_exclude_within_drops_training_frames_at_validation_places(tmp_path):
    """20 frames over 6 places 60 m apart in turn: 05-val (frames 15-19) visits places
    3, 4, 5, 0, 1, so 10 m leaves the training part only place 2 (frames 2, 8, 14)."""
    from lcpr_jax.data.split_generic import split_generic

    write_lidar_only_sequence(tmp_path, "05", num_frames=20)
    names = split_generic(tmp_path, "05", 0.75, exclude_within=10.0, train_name="05-train-x10")
    assert names == ("05-train-x10", "05-val")
    train = read_generic_sequence(tmp_path, "05-train-x10", allow_gaps=True)
    assert [f.scan_path.name for f in train.frames] == ["0002.npy", "0008.npy", "0014.npy"]
    assert len(read_generic_sequence(tmp_path, "05-val")) == 5
    with pytest.raises(ConfigError, match="--exclude-within 1000"):
        split_generic(tmp_path, "05", 0.75, exclude_within=1000.0)
    with pytest.raises(ConfigError, match="split names"):
        split_generic(tmp_path, "05", 0.75, train_name="05-val")


def test_split_generic_replaces_only_its_own_earlier_split(tmp_path, capsys):
    """Re-running a split replaces its poses.csv; another sequence of that name is refused,
    its poses.csv untouched."""
    from lcpr_jax.data.split_generic import main

    write_lidar_only_sequence(tmp_path, "05", num_frames=20)
    write_lidar_only_sequence(tmp_path, "06", num_frames=10)
    own = (tmp_path / "06" / "poses.csv").read_text()
    args = ["--root", str(tmp_path), "--sequence", "05"]
    assert main(args) == 0 and main([*args, "--at", "0.5"]) == 0  # same split, again
    assert len(read_generic_sequence(tmp_path, "05-train")) == 10
    capsys.readouterr()
    assert main([*args, "--train-name", "06"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"error: --train-name 06: {tmp_path / '06'} exists and is not an earlier split of 05 "
        "(its poses.csv does not list files in ../05/ only); choose another name or remove it"
    )
    assert (tmp_path / "06" / "poses.csv").read_text() == own
    assert main(["--root", str(tmp_path), "--sequence", "06", "--train-name", "05-val"]) == 2
    assert len(read_generic_sequence(tmp_path, "05-val")) == 10  # 05's split, not 06's


def test_split_generic_checks_both_outputs_before_writing(tmp_path):
    from lcpr_jax.data.split_generic import split_generic
    from lcpr_jax.errors import OutputError

    write_lidar_only_sequence(tmp_path, "05", num_frames=20)
    (tmp_path / "afile").write_text("mine\n")
    with pytest.raises(OutputError, match=r"^--val-name afile: .*afile exists and is not a fo"):
        split_generic(tmp_path, "05", val_name="afile")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["05", "afile"]  # no 05-train
    assert (tmp_path / "afile").read_text() == "mine\n"


@pytest.mark.parametrize("name", ["../escaped", "sub/part", ".", ".."])
def test_split_generic_names_are_plain_folder_names(tmp_path, name):
    from lcpr_jax.data.split_generic import split_generic

    write_lidar_only_sequence(tmp_path / "root", "05", num_frames=20)
    with pytest.raises(ConfigError, match=r"--train-name .*expected a plain folder name"):
        split_generic(tmp_path / "root", "05", train_name=name)
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_dir()) == ["05", "root", "scans"]


def test_split_generic_refuses_a_part_without_frames(tmp_path):
    from lcpr_jax.data.split_generic import split_generic

    write_lidar_only_sequence(tmp_path, "05", num_frames=1)
    with pytest.raises(ConfigError, match="sequence 05: 1 frame, expected at least 2 to split"):
        split_generic(tmp_path, "05", at=0.5)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["05"]
    write_lidar_only_sequence(tmp_path, "06", num_frames=2)
    assert split_generic(tmp_path, "06", at=0.9) == ("06-train", "06-val")
    assert len(read_generic_sequence(tmp_path, "06-train")) == 1
    assert len(read_generic_sequence(tmp_path, "06-val")) == 1


def test_kitti_bev_unseen_val_reads_the_split_with_gaps(tmp_path):
    """`+unseen_val` changes the training sequence (and accepts its time gaps), nothing else,
    and reads the split `split_generic --exclude-within 25` writes."""
    from configs import kitti_bev
    from lcpr_jax.data.readers import read_configured_sequence
    from lcpr_jax.data.split_generic import split_generic

    base = kitti_bev.get_config("lidar_only")
    config = kitti_bev.get_config("lidar_only+unseen_val")
    assert base.data.train_sequences == ("05-train",) and not base.data.allow_time_gaps
    assert config.data.train_sequences == ("05-train-x25",) and config.data.allow_time_gaps
    differ = {k for k, v in config.data.to_dict().items() if base.data.to_dict().get(k) != v}
    assert differ == {"train_sequences", "allow_time_gaps"}
    assert config.model.to_dict() == base.model.to_dict()
    write_lidar_only_sequence(tmp_path, "05", num_frames=20)
    split_generic(tmp_path, "05", 0.75, exclude_within=25.0, train_name="05-train-x25")
    config.data.root = str(tmp_path)
    train = read_configured_sequence(config.data, "05-train-x25")
    assert [f.scan_path.name for f in train.frames] == ["0002.npy", "0008.npy", "0014.npy"]


def test_kitti_bev_through_to_generic_prepares_lidar_only(shared_data, tmp_path):
    """../shared/data/kitti-bev's converter output, every 100th frame of 06, prepared by the
    configs/kitti_bev.py settings: a LiDAR-only cache of the real poses."""
    import subprocess
    import sys

    from configs import kitti_bev

    converter = shared_data / "kitti-bev" / "to_generic.py"
    if not converter.is_file():
        pytest.skip("../shared/data/kitti-bev (converter, BEV images) is not in ../shared/data")
    subprocess.run(
        [sys.executable, str(converter), "06", str(tmp_path), "--every", "100"],
        check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    config = kitti_bev.get_config("tiny+lidar_only")
    config.data.root = str(tmp_path)
    config.data.cache_dir = str(tmp_path / "cache")
    (cache,) = ensure_caches(config.data, ["06"], progress=False)
    poses = np.loadtxt(shared_data / "kitti-bev" / "06" / "pose.txt").reshape(-1, 3, 4)
    assert cache.lidar_only and len(cache) == len(poses[::100])
    np.testing.assert_allclose(cache.positions, poses[::100, :, 3], atol=1e-5)
    assert np.isfinite(cache.points).all() and (np.abs(cache.points[..., :2]) <= 30.2).all()
    assert _image_files(tmp_path) == []
