"""The model summary: parameter totals add up and XLA reports forward FLOPs."""

import os
import re
import subprocess
import sys
from pathlib import Path

import jax
import pytest

from lcpr_jax.models import build_model
from lcpr_jax.models.summary import count, input_specs, summarize
from tests.models.helpers import get_config


def test_summary_counts_every_parameter_and_flops():
    cfg = get_config("tiny+image_only")
    text = summarize(cfg, batch=2)
    model = build_model(cfg.model)
    images, points = input_specs(cfg, 2)
    params = jax.eval_shape(model.init, jax.random.key(0), images, points)["params"]
    total = int(re.search(r"^total\s+([\d,]+)$", text, re.M).group(1).replace(",", ""))
    assert total == count(params) > 0
    branch = int(re.search(r"^branch image\s+([\d,]+)$", text, re.M).group(1).replace(",", ""))
    assert branch == total  # image_only: every block serves the image branch
    gflop = float(re.search(r"forward FLOPs .*: ([\d.]+) GFLOP,", text).group(1))
    assert gflop > 0


REPO = Path(__file__).resolve().parents[2]
TINY = "--config=configs/default.py:tiny"


@pytest.mark.parametrize(
    "args, words",
    [
        ([TINY, "--batch", "-1"], ["--batch=-1", "not a positive integer"]),
        ([TINY, "--config.model.name=bogus"], ["model.name='bogus'", "expected one of"]),
        (["--config", "configs/default.py:bogusvar"], ["config variant 'bogusvar'"]),
        (["--config.model.nosuch=1"], ["--config.model.nosuch=1: the config has no key"]),
        ([TINY, "--config.data.num_points=0"], ["data.num_points: 0, expected an integer >= 1"]),
        ([TINY, "extra"], ["unexpected arguments ['extra']"]),
    ],
)
def test_cli_bad_input_is_one_sentence(args, words):
    result = subprocess.run(
        [sys.executable, "-m", "lcpr_jax.models.summary", *args],
        cwd=REPO,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2, result.stderr[-2000:]
    assert result.stdout == "" and len(result.stderr.splitlines()) == 1, result.stderr[-2000:]
    assert result.stderr.startswith("error: "), result.stderr
    for word in words:
        assert word in result.stderr, result.stderr
