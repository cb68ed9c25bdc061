"""Every network declares the inputs it takes; the check refuses data extras a model ignores."""

import pytest

from lcpr_jax.errors import ConfigError
from lcpr_jax.models.baselines.build import BASELINE_CLASSES
from lcpr_jax.models.inputs import (
    IMAGES,
    POINTS,
    RANGE_IMAGES,
    check_inputs,
    model_inputs,
    models_taking,
)
from lcpr_jax.models.lcpr import LCPRNet


@pytest.mark.parametrize("cls", [LCPRNet, *BASELINE_CLASSES.values()], ids=lambda c: c.__name__)
def test_every_model_declares_known_inputs(cls):
    declared = model_inputs(cls)
    assert declared and set(declared) <= {IMAGES, POINTS, RANGE_IMAGES}


def test_only_overlap_transformer_takes_range_images():
    assert models_taking(RANGE_IMAGES) == ["overlap_transformer"]


def test_check_refuses_range_images_for_a_model_that_reads_none():
    supplied = {RANGE_IMAGES: "data.range_image.height=16"}
    check_inputs(BASELINE_CLASSES["overlap_transformer"](), supplied, "overlap_transformer")
    check_inputs(LCPRNet(), {}, "lcpr")  # nothing beyond images and points: always fine
    with pytest.raises(ConfigError, match=r"height=16: model.name='lcpr' takes no range images"):
        check_inputs(LCPRNet(), supplied, "lcpr")


def test_a_model_without_a_declaration_is_named():
    class Bare:
        pass

    with pytest.raises(TypeError, match="Bare: a model must declare"):
        model_inputs(Bare())
