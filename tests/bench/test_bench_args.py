"""The bench scripts' count arguments refuse what cannot be a size at parse time."""

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"
sys.path.insert(0, str(BENCH))

from bench_args import count, counts  # noqa: E402


def test_counts_are_whole_numbers_of_one_or_more():
    assert count("16") == 16 and counts("1,16") == [1, 16]
    for bad in ("0", "-1", "x", "1.5"):
        with pytest.raises(Exception, match="expected an integer >= 1|not an integer"):
            count(bad)
    with pytest.raises(Exception, match="-1: expected"):
        counts("1,-1")


def test_a_bench_script_stops_at_parse_time():
    """bench_ops used to reach NumPy with --points -1 (a traceback after the imports)."""
    proc = subprocess.run(
        [sys.executable, str(BENCH / "bench_ops.py"), "--points", "-1"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "argument --points: -1: expected an integer >= 1" in proc.stderr
