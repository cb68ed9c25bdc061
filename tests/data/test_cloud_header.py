""".pcd/.ply files whose header claims more points than the body holds: Open3D returned
them padded with uninitialised memory (and allocated a damaged count first); read_scan
now refuses them in one sentence, and whole files in every body kind still read."""

from __future__ import annotations

import numpy as np
import pytest

from lcpr_jax.data.scans import read_scan
from lcpr_jax.errors import DataError
from lcpr_jax.open3d_import import import_open3d
from tests.data.fixtures import write_ascii_pcd, write_ascii_ply

POINTS = np.random.default_rng(0).uniform(1, 20, (50, 3)).astype(np.float32)


def _written_by_open3d(path, **kwargs):
    o3d = import_open3d("test")
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(POINTS.astype(np.float64)))
    assert o3d.io.write_point_cloud(str(path), cloud, **kwargs)
    return path


@pytest.fixture(params=["ascii pcd", "binary pcd", "compressed pcd", "ascii ply", "binary ply"])
def whole(request, tmp_path):
    kind = request.param
    suffix = kind.split()[1]
    path = tmp_path / f"0000.{suffix}"
    if kind == "ascii pcd":
        write_ascii_pcd(path, POINTS)
    elif kind == "ascii ply":
        write_ascii_ply(path, POINTS)
    else:
        _written_by_open3d(path, write_ascii=False, compressed=kind == "compressed pcd")
    return path


def test_whole_files_read(whole):
    np.testing.assert_allclose(read_scan(whole), POINTS, rtol=1e-5)


def test_truncated_body_is_one_sentence(whole):
    data = whole.read_bytes()
    whole.write_bytes(data[: len(data) - 200])  # the last points cut off
    with pytest.raises(DataError, match=r"0000\.\w+: .*(claims 50 points|unreadable)") as err:
        read_scan(whole)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("suffix", "keyword"), [("pcd", "POINTS 50"), ("ply", "element vertex 50")]
)
def test_a_count_beyond_the_body_is_refused_before_open3d_allocates(tmp_path, suffix, keyword):
    path = tmp_path / f"0000.{suffix}"
    (write_ascii_pcd if suffix == "pcd" else write_ascii_ply)(path, POINTS)
    text = path.read_text()
    # 300 million: Open3D allocated 7 GB for it and returned zeros.
    path.write_text(text.replace(keyword, keyword.replace("50", "300000000"), 1))
    with pytest.raises(DataError, match="claims 300000000 points but the file holds 50 lines"):
        read_scan(path)
    path.write_text(text.replace(keyword, keyword.replace("50", "5x"), 1))
    with pytest.raises(DataError, match="is not a count"):
        read_scan(path)


def test_pcd_without_points_uses_width_times_height(tmp_path):
    path = tmp_path / "0000.pcd"
    write_ascii_pcd(path, POINTS)
    text = path.read_text().replace("POINTS 50\n", "").replace("WIDTH 50", "WIDTH 60")
    path.write_text(text)
    with pytest.raises(DataError, match="claims 60 points but the file holds 50 lines"):
        read_scan(path)


def test_pcd_header_out_of_order_is_refused(tmp_path):
    """Open3D read this header (HEIGHT before WIDTH, SIZE after COUNT) from uninitialised
    sizes: 0, 167 million or 342 million points in three reads of the same file."""
    path = tmp_path / "0000.pcd"
    write_ascii_pcd(path, POINTS)
    header, body = path.read_text().split("DATA ascii\n")
    lines = header.splitlines()
    keyword = {line.split()[0]: line for line in lines if line and not line.startswith("#")}
    order = ["VERSION", "POINTS", "HEIGHT", "FIELDS", "COUNT", "WIDTH", "SIZE", "VIEWPOINT", "TYPE"]
    path.write_text("\n".join(keyword[k] for k in order) + "\nDATA ascii\n" + body)
    with pytest.raises(
        DataError, match="header line HEIGHT comes after POINTS, expected the PCD order"
    ):
        read_scan(path)


@pytest.mark.parametrize("dropped", ["SIZE", "POINTS"])
def test_pcd_header_without_sizes_or_count_is_refused(tmp_path, dropped):
    """A fuzzed header whose DATA came right after FIELDS made Open3D allocate 24 GB."""
    path = tmp_path / "0000.pcd"
    write_ascii_pcd(path, POINTS)
    lines = path.read_text().splitlines(keepends=True)
    drop = (dropped,) if dropped == "SIZE" else ("POINTS", "WIDTH")
    path.write_text("".join(line for line in lines if not line.startswith(drop)))
    with pytest.raises(DataError, match=f"header lacks {dropped}"):
        read_scan(path)
