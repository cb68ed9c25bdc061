"""Parity of the paper-size LCPR export and of the baselines' exports (slow: each
conversion takes tens of seconds)."""

import numpy as np
import pytest

from lcpr_jax.data.range_cache import range_image_params
from lcpr_jax.export.run import export_variables
from lcpr_jax.ops.range_image import project
from tests.conftest import SHARED_DATA
from tests.export.frames import (
    config_for,
    generated_frames,
    kitti_frames,
    network_inputs,
    variables_for,
)
from tests.export.parity import TOLERANCE, exported_differences, model_descriptors

# Every baseline exports: overlap_transformer takes range images of the full scans as a
# third input (model.json lists it), the others images and points.
BASELINES = ("netvlad", "pointnetvlad", "overlap_transformer", "late_fusion", "projection_fusion")


def _frames():
    """16 frames: 8 real KITTI ones when ../shared/data is there, the rest generated."""
    real = kitti_frames(8) if SHARED_DATA.is_dir() else []
    return generated_frames(16 - len(real)) + real


def _check(config, tmp_path):
    variables = variables_for(config)
    out = tmp_path / "export"
    card = export_variables(config, variables, out, {"step": 0, "which": "init"})
    frames = _frames()
    inputs = network_inputs(config, frames)
    if len(card["inputs"]) == 3:  # range images of the full scans, as the detector makes them
        params = range_image_params(config.data)
        inputs = (*inputs, np.stack([project(s.astype(np.float32), **params) for _, s in frames]))
    want = model_descriptors(config, variables, inputs)
    diffs = exported_differences(out, inputs, want)
    assert max(diffs.values()) < TOLERANCE, diffs
    return card, diffs


@pytest.mark.slow
def test_paper_size_lcpr(tmp_path):
    card, diffs = _check(config_for("paper"), tmp_path)
    print("paper", card["seconds"], diffs)


@pytest.mark.slow
@pytest.mark.parametrize("baseline", BASELINES)
def test_baseline(baseline, tmp_path):
    card, diffs = _check(config_for(f"tiny+{baseline}"), tmp_path)
    print(baseline, card["seconds"], diffs)


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["tiny", "tiny+pointnetvlad", "tiny+late_fusion"])
def test_two_turns_of_the_cloud(variant, tmp_path):
    """model.point_turns=2 (docs/cross_scene.md, "Two turns"): the export traces the turned
    copies and their mean as the model runs them, at batch 1 and 16."""
    config = config_for(variant)
    with config.unlocked():
        config.model.point_turns = 2
    card, diffs = _check(config, tmp_path)
    print(variant, "two turns", card["seconds"], diffs)
