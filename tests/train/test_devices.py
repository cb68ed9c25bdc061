"""pmap and shard_map train steps over 2 host devices equal the single-device step."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent / "multi_device_check.py"


def _run(branches: str, loss: str = "lazy_triplet") -> dict:
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), branches, loss],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _check(out: dict, params_tol: float = 1e-5) -> None:
    assert out["moved"] > 1e-3  # two SGD steps changed the parameters: the comparison bites
    for kind in ("pmap", "shard_map"):
        # Cross-replica BatchNorm + averaged gradients: the global batch's step.
        assert out[kind]["params"] < params_tol, (kind, out)
        assert out[kind]["batch_stats"] < 1e-5, (kind, out)
        assert out[kind]["loss"] < 1e-5, (kind, out)
    assert "batch_size=3 does not divide by the 2 devices" in out["error"]


def test_pmap_and_shard_map_equal_single_device_image_branch():
    # The image branch alone (BatchNorm in the conv stem and NeXtVLAD) keeps the three
    # compilations within the test budget; the full network is the slow test below.
    _check(_run("image"))


def test_batch_hard_mines_negatives_over_the_whole_global_batch():
    # batch_hard takes negatives from every tuple of the batch: each device must see the
    # other devices' descriptors too (it saw only its own share before: loss 0.78 vs 0.98).
    _check(_run("image", loss="batch_hard"))


@pytest.mark.slow
def test_pmap_and_shard_map_equal_single_device_full_network():
    # The full network's parameters end 7.6e-5 apart on an AVX-512 AMD EPYC (float32 sums in
    # another order, after 0.064 of movement), its statistics and loss under 1e-6: a step that
    # averaged gradients or BatchNorm statistics wrongly would be off by the movement itself.
    _check(_run("image,points,fusion"), params_tol=5e-4)
