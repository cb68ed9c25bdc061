"""The kitti-bev representation of any scan (lcpr_jax/data/bev_lift.py): occupancy as BEVPlace
made kitti-bev's images, the lift of to_generic.py, and the converter command."""

from __future__ import annotations

import importlib.util
import shutil

import numpy as np
import pytest

from lcpr_jax.data import bev_lift
from lcpr_jax.data.bev_lift import CENTRE, GROUND, SIZE, bev_occupancy, lift, voxel_down_sample
from lcpr_jax.data.generic import read_generic_sequence
from lcpr_jax.data.readers import read_sequence
from lcpr_jax.errors import ConfigError, DataError
from tests.data.fixtures import write_kitti_sequence

SMALL = dict(azimuth_steps=256, image_size=(94, 310), progress=False)


def _column(x: float, y: float, n: int, z0: float = -1.2) -> np.ndarray:
    """n points above (x, y), 0.5 m apart: more than a voxel, so each is a voxel of its own
    wherever the grid is anchored (z0 = -1.2: above the "images" recipe's height cut)."""
    return np.array([[x, y, z0 + 0.5 * j] for j in range(n)], np.float32)


def _pixel(x: float, y: float) -> tuple[int, int]:
    return CENTRE - int(x / 0.4), CENTRE - int(y / 0.4)


@pytest.mark.parametrize("recipe", ["images", "code"])
def test_occupancy_counts_caps_drops_crops_and_orients(recipe):
    ahead, left = (10.1, 0.1), (0.1, 10.1)
    # A ground 1 m apart (a voxel and a pixel each) where no column stands.
    xy = np.stack(np.meshgrid(np.arange(12.1, 20), np.arange(12.1, 20)), -1).reshape(-1, 2)
    ground = np.c_[xy, np.full(len(xy), GROUND)].astype(np.float32)
    cloud = np.concatenate(
        [
            ground,  # "code": single voxels, dropped; "images": under the cut
            _column(*ahead, 4),
            _column(*left, 3),
            _column(-6.3, -7.9, 14),  # 14 voxels: capped at 10
            _column(8.1, -3.3, 1),  # one voxel: dropped by "code" only
            _column(24.9, -12.1, 2),  # just inside the 25 m crop
            _column(25.1, 2.1, 5),  # beyond it in x
            _column(2.1, -25.3, 5),  # beyond it in y
            _column(5.1, 5.1, 2, z0=24.6),  # z: 24.6 kept, 25.1 dropped -> one voxel
            # two points 1 cm apart: one voxel, counted once, beside a single voxel
            np.array([[-8.1, 8.1, -1.2], [-8.1, 8.1, -1.19], [-8.1, 8.1, 0.3]], np.float32),
        ]
    )
    image = bev_occupancy(cloud, recipe)
    assert image.shape == (SIZE, SIZE) and image.dtype == np.uint8
    expected = np.zeros((SIZE, SIZE), np.uint8)
    for (x, y), k in [(ahead, 4), (left, 3), ((-6.3, -7.9), 10), ((24.9, -12.1), 2)]:
        expected[_pixel(x, y)] = np.rint(k * 25.5)
    expected[_pixel(-8.1, 8.1)] = 51  # 2 voxels, not 3
    if recipe == "images":  # single voxels stay
        expected[_pixel(8.1, -3.3)] = expected[_pixel(5.1, 5.1)] = 26
    np.testing.assert_array_equal(image, expected)
    row, col = _pixel(*ahead)
    assert row < CENTRE and col == CENTRE  # ahead: an upper row
    row, col = _pixel(*left)
    assert col < CENTRE and row == CENTRE  # left: a left column
    assert _pixel(24.9, -12.1)[0] == 13  # the crop's edge row


def test_images_recipe_counts_0_2_m_voxels_above_the_cut():
    """Points 0.25 m apart: one 0.4 m voxel in two ("code"), a 0.2 m voxel each ("images");
    points at or below z = -1.3 m do not count in "images"."""
    column = np.array([[3.1, 3.1, -1.2 + 0.25 * j] for j in range(8)], np.float32)
    low = np.array([[3.1, -3.1, z] for z in (-1.7, -1.5, -1.3, -1.1)], np.float32)
    counts = bev_lift.bev_counts(np.concatenate([column, low]), "images")
    assert counts[_pixel(3.1, 3.1)] == 8 and counts[_pixel(3.1, -3.1)] == 1
    counts = bev_lift.bev_counts(np.concatenate([column, low]), "code")
    assert counts[_pixel(3.1, 3.1)] in (5, 6) and counts[_pixel(3.1, -3.1)] in (2, 3)


def test_occupancy_levels_are_relative_to_the_image_largest_column():
    """BEVPlace divides by the image's largest count: 5 voxels are white when no column has
    10, and an image with nothing left is all zero."""
    for recipe in ("images", "code"):
        image = bev_occupancy(np.concatenate([_column(4.1, 4.1, 5), _column(-4.1, 4.1, 2)]), recipe)
        assert image[_pixel(4.1, 4.1)] == 255 and image[_pixel(-4.1, 4.1)] == 102
    assert not bev_occupancy(_column(1.0, 1.0, 1), "code").any()
    assert not bev_occupancy(_column(1.0, 1.0, 2, z0=-1.9), "images").any()  # z <= -1.3
    with pytest.raises(ConfigError, match="recipe 'paper': unknown"):
        bev_occupancy(_column(1.0, 1.0, 3), "paper")


def test_voxel_down_sample_is_open3d_s():
    o3d = pytest.importorskip("open3d", reason="Open3D (the open3d extra) is not installed")
    rng = np.random.default_rng(0)
    points = rng.uniform(-20, 20, (4000, 3)).astype(np.float32)
    points[:2000, 2] = rng.normal(-1.73, 0.05, 2000)  # a ground
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(points)
    theirs = np.asarray(cloud.voxel_down_sample(voxel_size=0.4).points)
    ours = voxel_down_sample(points, 0.4)
    assert len(ours) == len(theirs) < 4000
    np.testing.assert_array_equal(ours[np.lexsort(ours.T)], theirs[np.lexsort(theirs.T)])


def _bevplace_get_bev(points: np.ndarray) -> np.ndarray:
    """BEVPlace's getBEV (data/gen_bev_images.py at 56483fd) with the 151-pixel grid and the
    int() of the published images, as written there (Open3D, a loop over points)."""
    import open3d as o3d

    pcs = points[:, :3]
    pcs = pcs[np.where(np.abs(pcs[:, 0]) < 25)[0], :]
    pcs = pcs[np.where(np.abs(pcs[:, 1]) < 25)[0], :]
    pcs = pcs[np.where(np.abs(pcs[:, 2]) < 25)[0], :].astype(np.float32)
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(pcs)
    pts = np.asarray(cloud.voxel_down_sample(voxel_size=0.4).points)
    x_max_ind, x_num = int(30 / 0.4), 2 * int(30 / 0.4) + 1
    mat = np.zeros((x_num, x_num), dtype=np.uint8)
    for i in range(pts.shape[0]):
        x_ind = x_max_ind - int(pts[i, 1] / 0.4)
        y_ind = x_max_ind - int(pts[i, 0] / 0.4)
        if mat[y_ind, x_ind] < 10:
            mat[y_ind, x_ind] += 1
    mat[mat <= 1] = 0
    mat = mat * 10
    mat = mat / np.max(mat) * 255
    return np.clip(np.rint(mat), 0, 255).astype(np.uint8)  # cv2.imwrite's saturate_cast


def test_occupancy_is_bevplace_get_bev_on_a_street():
    pytest.importorskip("open3d", reason="Open3D (the open3d extra) is not installed")
    rng = np.random.default_rng(1)
    ground = np.c_[rng.uniform(-30, 30, (6000, 2)), rng.normal(-1.73, 0.03, 6000)]
    walls = np.c_[rng.uniform(-30, 30, 5000), rng.choice([-8.0, 9.0], 5000), np.zeros(5000)]
    walls[:, 1] += rng.normal(0, 0.2, 5000)
    walls[:, 2] = rng.uniform(-1.73, 3.0, 5000)
    trees = rng.normal([5.0, -3.0, 1.0], [1.0, 1.0, 1.0], (800, 3))
    points = np.concatenate([ground, walls, trees]).astype(np.float32)
    image = bev_occupancy(points, "code")
    np.testing.assert_array_equal(image, _bevplace_get_bev(points))
    assert (image == 255).sum() > 10 and (image == 51).sum() > 10


def _to_generic(shared_data):
    path = shared_data / "kitti-bev" / "to_generic.py"
    if not path.is_file():
        pytest.skip("../shared/data/kitti-bev (to_generic.py, BEV images) is not there")
    spec = importlib.util.spec_from_file_location("kitti_bev_to_generic", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_lift_is_to_generic_s_on_real_images(shared_data):
    import cv2

    to_generic = _to_generic(shared_data)
    assert to_generic.GROUND == GROUND and to_generic.CELL == bev_lift.CELL
    for seq, frame in [("05", 0), ("05", 1234), ("06", 700)]:
        path = shared_data / "kitti-bev" / seq / "imgs" / f"{frame:06d}.png"
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        theirs = to_generic.lift(image)
        np.testing.assert_array_equal(lift(image), theirs)
        assert theirs.dtype == np.float32 and len(theirs) > 1000


def test_lift_stacks_points_from_the_ground():
    image = np.zeros((SIZE, SIZE), np.uint8)
    image[CENTRE - 25, CENTRE] = 77  # level 3, 10 m ahead
    points = lift(image)
    np.testing.assert_allclose(points[:, 0], 10.2)
    np.testing.assert_allclose(points[:, 1], 0.2)
    np.testing.assert_allclose(points[:, 2], GROUND + np.array([0.2, 0.6, 1.0]), atol=1e-6)


def test_ground_is_the_synthetic_lidar_height():
    from lcpr_jax.data.synthetic.calib import LIDAR_HEIGHT

    assert GROUND == -LIDAR_HEIGHT


@pytest.fixture(scope="module")
def tiny_town(tmp_path_factory):
    """Three frames of the synthetic world's urban-loop at a small sensor size."""
    from lcpr_jax.data.synthetic import generate

    root = tmp_path_factory.mktemp("town")
    generate(root, "00", "urban-loop", 0, 3, **SMALL)
    return root


def test_command_writes_a_lidar_only_generic_sequence(tiny_town, tmp_path, capsys):
    out = tmp_path / "bev"
    args = ["--root", str(tiny_town), "--sequences", "00", "--out", str(out), "--prefix", "syn-"]
    assert bev_lift.main([*args, "--no-progress"]) == 0
    header = (out / "syn-00" / "poses.csv").read_text().splitlines()[0]
    assert header == "timestamp,x,y,z,qx,qy,qz,qw,scan"
    seq = read_generic_sequence(out, "syn-00")
    source = read_sequence("kitti", tiny_town, "00", read_images=False)
    assert len(seq) == 3 and not seq.has_images
    np.testing.assert_allclose(seq.positions, source.positions, atol=1e-6)
    np.testing.assert_allclose(seq.timestamps, source.timestamps, atol=1e-6)
    quats = seq.extra["quaternions"]
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-5)
    for frame, src in zip(seq.frames, source.frames, strict=True):
        points = seq.read_scan(frame.scan_path)
        expected = lift(bev_occupancy(source.read_scan(src.scan_path)))
        assert points.shape[1] == 3 and len(points) > 100
        np.testing.assert_array_equal(points, expected)
    # Exists: refused without --overwrite; --every 2 keeps frames 0 and 2.
    assert bev_lift.main([*args, "--no-progress"]) == 2
    assert "already exists" in capsys.readouterr().err
    assert bev_lift.main([*args, "--no-progress", "--overwrite", "--every", "2"]) == 0
    seq = read_generic_sequence(out, "syn-00")
    assert [f.scan_path.name for f in seq.frames] == ["000000.npy", "000002.npy"]


def test_bad_scan_names_the_file_and_writes_no_sequence(tiny_town, tmp_path, capsys):
    root = tmp_path / "town"
    shutil.copytree(tiny_town, root)
    bad = root / "sequences" / "00" / "velodyne" / "000002.bin"
    bad.write_bytes(b"\0" * 10)
    out = tmp_path / "bev"
    args = ["--root", str(root), "--sequences", "00", "--out", str(out), "--no-progress"]
    assert bev_lift.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: scan {bad}: 10 bytes") and len(err.splitlines()) == 1
    assert list(out.iterdir()) == []  # no 00 cut short, no hidden partial folder


def test_failed_overwrite_keeps_the_earlier_output(tmp_path, capsys):
    """--overwrite over a good 00 whose source now has a truncated frame 5: the old
    poses.csv and 12 scans (and the folder's other files) stay, no partial folder is left;
    once the source is good again the overwrite replaces them."""
    write_kitti_sequence(tmp_path / "kitti", "00", num_frames=12, num_points=3000)
    out = tmp_path / "bev"
    args = ["--root", str(tmp_path / "kitti"), "--sequences", "00", "--out", str(out)]
    args += ["--no-progress", "--overwrite"]
    assert bev_lift.main(args) == 0
    (out / "00" / "notes.txt").write_text("mine\n")
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    bad = tmp_path / "kitti" / "sequences" / "00" / "velodyne" / "000005.bin"
    good = bad.read_bytes()
    bad.write_bytes(good[:1001])
    assert bev_lift.main(args) == 2
    assert capsys.readouterr().err.startswith(f"error: scan {bad}: 1001 bytes")
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before and len(before) == 14
    assert sorted(p.name for p in (out / "00").iterdir()) == ["notes.txt", "poses.csv", "scans"]
    bad.write_bytes(good)
    assert bev_lift.main([*args, "--every", "3"]) == 0
    assert len(read_generic_sequence(out, "00")) == 4 and len(list(out.rglob("*.npy"))) == 4
    assert sorted(p.name for p in (out / "00").iterdir()) == ["notes.txt", "poses.csv", "scans"]


def test_scan_with_an_empty_image_is_refused(tmp_path):
    """Scattered points (no two voxels above each other) make an empty "code" image."""
    write_kitti_sequence(tmp_path, "00", num_frames=3, num_points=50)
    with pytest.raises(DataError, match=r"scan .*000000\.bin: its kitti-bev image .* empty"):
        bev_lift.convert_sequence(tmp_path, "00", tmp_path / "out", progress=False, recipe="code")


def test_kitti_bev_synthetic_variants_add_the_towns_and_nothing_else():
    from configs import kitti_bev

    base = kitti_bev.get_config("lidar_only")
    config = kitti_bev.get_config("lidar_only+synthetic")
    towns = tuple(f"syn-{i:02d}" for i in range(7))
    assert base.data.train_sequences == ("05-train",)
    assert config.data.train_sequences == ("05-train", *towns)
    differ = {k for k, v in config.data.to_dict().items() if base.data.to_dict().get(k) != v}
    assert differ == {"train_sequences"}
    assert config.model.to_dict() == base.model.to_dict()
    everything = kitti_bev.get_config("tiny+lidar_only+synthetic_all").data.train_sequences
    assert everything[:8] == ("05-train", *towns) and everything[-1] == "syn-37"
    assert len(everything) == 1 + 7 + 18
    unseen = kitti_bev.get_config("lidar_only+unseen_val+synthetic").data.train_sequences
    assert unseen == ("05-train-x25", *towns)


def test_a_linked_town_reads_beside_05_train(tiny_town, tmp_path):
    """configs/kitti_bev.py's data.root holds 05-train; a converted town linked there reads
    through the recipe's settings, LiDAR-only."""
    from configs import kitti_bev
    from lcpr_jax.data.readers import read_configured_sequence

    out = tmp_path / "synthetic-bev"
    bev_lift.convert_sequence(tiny_town, "00", out, name="syn-00", progress=False)
    root = tmp_path / "kitti-bev"
    root.mkdir()
    (root / "syn-00").symlink_to("../synthetic-bev/syn-00")
    config = kitti_bev.get_config("tiny+lidar_only+synthetic")
    config.data.root = str(root)
    seq = read_configured_sequence(config.data, "syn-00")
    assert len(seq) == 3 and not seq.has_images
    assert seq.read_scan(seq.frames[0].scan_path).shape[1] == 3
