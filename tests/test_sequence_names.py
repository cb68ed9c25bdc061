"""Sequence names stay names on the command line (`--config.eval.sequences=00` is the
sequence '00', not the number 0), and a name found nowhere gets one sentence listing the
sequences that are there."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from lcpr_jax.command_line import quote_sequence_names, sequence_names
from tests.data.test_lidar_only import write_lidar_only_sequence

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "text, names",
    [
        ("00", ("00",)),
        ("05", ("05",)),
        ("7", ("7",)),
        ("00,02", ("00", "02")),
        ("(00, 02)", ("00", "02")),
        ("('00',)", ("00",)),
        ("05 06", ("05", "06")),
        ("2012-01-08,2012-01-15", ("2012-01-08", "2012-01-15")),
        ("05-val", ("05-val",)),
        ("()", ()),
    ],
)
def test_sequence_names_as_written(text, names):
    assert sequence_names(text) == names


def test_only_sequence_fields_are_rewritten():
    argv = [
        "--config.eval.sequences=00",
        "--config.data.train_sequences",
        "03,04",
        "--config.data.synthetic_sequences=(('00','urban-loop',0,10),)",
        "--config.train.max_steps=00",
        "--config.model.branches=image,points",
        "--config.eval.branches=points,fusion",
    ]
    assert quote_sequence_names(argv) == [
        "--config.eval.sequences=('00',)",
        "--config.data.train_sequences=('03', '04')",
        "--config.data.synthetic_sequences=(('00','urban-loop',0,10),)",
        "--config.train.max_steps=00",
        "--config.model.branches=('image', 'points')",  # names too, as typed
        "--config.eval.branches=('points', 'fusion')",
    ]


def _train(root: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO), "JAX_PLATFORMS": "cpu"}
    return subprocess.run(
        [
            sys.executable,
            str(REPO / "train.py"),
            f"--config={REPO / 'configs' / 'default.py'}:tiny",
            f"--workdir={root / 'run'}",
            "--config.data.format=generic",
            f"--config.data.root={root}",
            *args,
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def _error_line(result) -> str:
    assert result.returncode != 0 and "Traceback" not in result.stderr, result.stderr[-3000:]
    lines = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1, result.stderr[-3000:]
    return lines[0]


def test_train_py_reads_00_as_a_name_and_lists_found_sequences(tmp_path):
    """`00` reaches the reader as '00' (the camera model then stops on the LiDAR-only
    sequence, naming it); `0` is found nowhere and the sentence lists '00' and '06'."""
    write_lidar_only_sequence(tmp_path, "00", num_frames=12)
    write_lidar_only_sequence(tmp_path, "06", num_frames=12)
    line = _error_line(
        _train(tmp_path, "--config.data.train_sequences=00", "--config.data.val_sequences=06")
    )
    assert "sequence '00' is LiDAR-only" in line and "lidar_only, pointnetvlad" in line, line
    line = _error_line(_train(tmp_path, "--config.data.train_sequences=(0,)"))
    assert "generic sequence '0': no folder" in line and "are '00', '06'" in line, line
