"""Realism report: statistics, tolerances, the PNG and the command line on a small world."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lcpr_jax.data.synthetic import generate
from lcpr_jax.experiments import realism


@pytest.fixture(scope="module")
def small_world(tmp_path_factory):
    root = tmp_path_factory.mktemp("realism")
    generate(
        root, "00", "urban-loop", 1, 4, azimuth_steps=512, image_size=(94, 310), progress=False
    )
    return root / "sequences" / "00"


def test_scan_statistics_of_a_known_scan():
    # Half the points on the ground 8 m out, half on a wall 30 m out, 2 m up.
    ground = np.c_[np.full(50, 8.0), np.zeros(50), np.full(50, -1.73), np.full(50, 0.25)]
    wall = np.c_[np.full(50, 30.0), np.zeros(50), np.full(50, 2.5), np.full(50, 0.6)]
    stats = realism.scan_statistics(np.concatenate([ground, wall]).astype(np.float32))
    assert stats["points per scan"] == 100
    assert stats["range 5-10 m"] == 0.5 and stats["range 20-40 m"] == 0.5
    assert stats["ground fraction (z < -1.4 m)"] == 0.5
    assert stats["height -2 to -1.6 m"] == 0.5 and stats["height 2 to inf m"] == 0.5
    assert stats["intensity 0.2-0.3"] == 0.5 and stats["intensity 0.5-1"] == 0.5


def test_tolerances_follow_the_docstring():
    assert realism.tolerance("points per scan", 120000) == pytest.approx(24000)
    assert realism.tolerance("range 5-10 m", 0.4) == 0.1
    assert realism.tolerance("range 40-80 m", 0.04) == 0.03
    assert realism.tolerance("z 5th percentile (m)", -2.0) == 0.2
    assert realism.tolerance("Scan Context 3-5 m", 0.4) == pytest.approx(0.1)
    rows = realism.compare({"points per scan": 100.0}, {"points per scan": 125.0})
    assert rows[0]["within"] is False


def test_a_world_against_itself_is_within_every_tolerance(small_world, tmp_path):
    rows = realism.report(small_world, small_world, tmp_path / "side.png", frames=4)
    names = [r["statistic"] for r in rows]
    assert "points per scan" in names and "image edge density" in names
    assert "Scan Context 12-14 m" in names
    finite = [r for r in rows if np.isfinite(r["real"])]
    assert len(finite) >= 20 and all(r["within"] for r in finite)
    assert (tmp_path / "side.png").stat().st_size > 10000


def test_cli_against_real_kitti(small_world, shared_data, tmp_path, capsys):
    png = tmp_path / "r.png"
    code = realism.main(
        [
            "--real",
            str(shared_data / "kitti" / "00"),
            "--synthetic",
            str(small_world),
            "--png",
            str(png),
            "--frames",
            "4",
        ]
    )
    assert code == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("statistic") and "within tolerance" in out[-2]
    rows = json.loads(out[-1])["realism"]
    real_points = next(r["real"] for r in rows if r["statistic"] == "points per scan")
    assert 110000 < real_points < 130000  # the eight real HDL-64 scans
    assert png.is_file()


def test_missing_folder_is_one_sentence(tmp_path, capsys):
    assert realism.main(["--real", str(tmp_path), "--synthetic", str(tmp_path)]) == 2
    assert "no velodyne" in capsys.readouterr().err


@pytest.mark.parametrize(
    "flag, value, words",
    [
        ("--frames", "0", ["--frames: 0, expected an integer >= 1"]),
        ("--frames", "-3", ["--frames: -3"]),
        ("--png", "r.xyz", ["r.xyz: OpenCV cannot write '.xyz' files", ".png"]),
        ("--png", "r", ["a name without an extension"]),
    ],
)
def test_bad_frames_and_png_are_refused_before_any_scan_is_read(
    tmp_path, capsys, flag, value, words
):
    # The folders hold no scans: reading them first would say "no velodyne" instead.
    value = str(tmp_path / value) if flag == "--png" else value
    argv = ["--real", str(tmp_path / "real"), "--synthetic", str(tmp_path / "syn")]
    assert realism.main([*argv, flag, value]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    for word in words:
        assert word in err, err
    assert list(tmp_path.iterdir()) == []
