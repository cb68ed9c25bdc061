"""LoopDetector.from_export on the .jaxexport and on the .onnx gives the trained detector's
descriptors and matches."""

import numpy as np

from lcpr_jax.evaluation.loop_detector import LoopDetector
from tests.export.frames import generated_frames
from tests.export.parity import TOLERANCE


def test_detectors_on_the_exports_agree_with_the_trained_one(tiny_export):
    trained = LoopDetector.from_variables(
        tiny_export.config, tiny_export.variables, threshold=None, min_gap=2
    )
    on_jax = LoopDetector.from_export(tiny_export.out, min_gap=2)
    on_onnx = LoopDetector.from_export(tiny_export.out / "descriptor.onnx", min_gap=2)
    frames = generated_frames(4, seed=11)
    frames.append(frames[0])  # a revisit of frame 0
    for image, scan in frames:
        matches = [d.add(image, scan) for d in (trained, on_jax, on_onnx)]
        if matches[0] is None:
            assert matches[1] is None and matches[2] is None
        else:
            assert matches[1].index == matches[2].index == matches[0].index
    assert trained.descriptors.shape == (5, 96)
    for detector in (on_jax, on_onnx):
        assert np.abs(detector.descriptors - trained.descriptors).max() < TOLERANCE
    assert trained.add(*frames[0]).index == 0


def test_a_saved_whitening_goes_with_the_export(tiny_export, tmp_path):
    from lcpr_jax.retrieval.whitening import fit_whitening

    whitening = fit_whitening(np.random.default_rng(0).normal(size=(200, 96)), -0.5)
    path = whitening.save(tmp_path / "whitening.npz")
    trained = LoopDetector.from_variables(
        tiny_export.config, tiny_export.variables, min_gap=2, whitening=whitening
    )
    on_onnx = LoopDetector.from_export(
        tiny_export.out / "descriptor.onnx", min_gap=2, whitening=path
    )
    for image, scan in generated_frames(3, seed=12):
        trained.add(image, scan)
        on_onnx.add(image, scan)
    # Whitening amplifies the small directions: allow a few times the export's tolerance.
    assert np.abs(on_onnx.descriptors - trained.descriptors).max() < 20 * TOLERANCE
    np.testing.assert_allclose(np.linalg.norm(on_onnx.descriptors, axis=1), 1.0, atol=1e-5)


def test_the_export_carries_what_the_evaluation_found(tmp_path):
    """model.json records the evaluated draws, thresholds and whitening (copied beside the
    files), the export and from_checkpoint describe with the evaluated branch weighting,
    and from_export's defaults then run the detector from_checkpoint runs."""
    from lcpr_jax.export.model_card import read_card
    from lcpr_jax.export.run import export_checkpoint
    from tests.export.conftest import write_evaluated_run
    from tests.export.frames import config_for, variables_for

    config = config_for("tiny")
    variables = variables_for(config)
    workdir = tmp_path / "run"
    write_evaluated_run(workdir, config, variables)
    out = tmp_path / "export"
    export_checkpoint(workdir, "best", out, formats=("jax",))
    section = read_card(out)["evaluation"]
    assert section["point_draws"] == 3 and section["threshold"] == 0.7
    assert section["whitening"]["file"] == "whitening.npz"
    assert section["whitening"]["threshold"] == 0.9
    assert (out / "whitening.npz").read_bytes() == (workdir / "eval/whitening.npz").read_bytes()

    trained = LoopDetector.from_checkpoint(workdir, min_gap=2)
    exported = LoopDetector.from_export(out, min_gap=2)
    raw = LoopDetector.from_export(out, min_gap=2, whitening=False)
    # one draw each: the mean over draws is taken of the global descriptors
    one_draw = LoopDetector.from_export(out, min_gap=2, whitening=False, point_draws=1)
    as_trained = LoopDetector.from_variables(config, variables)
    assert trained.point_draws == exported.point_draws == raw.point_draws == 3
    assert trained.threshold == exported.threshold == 0.9 and raw.threshold == 0.7
    assert exported.whitening is not None and raw.whitening is None
    for image, scan in generated_frames(3, seed=13):
        for detector in (trained, exported, one_draw, as_trained):
            detector.add(image, scan)
    # Whitening amplifies the small directions: allow a few times the export's tolerance.
    assert np.abs(exported.descriptors - trained.descriptors).max() < 20 * TOLERANCE
    equal = np.concatenate([_unit(part) for part in np.split(as_trained.descriptors, 3, 1)], 1)
    assert np.abs(one_draw.descriptors - _unit(equal)).max() < TOLERANCE
    assert np.abs(one_draw.descriptors - as_trained.descriptors).max() > 100 * TOLERANCE


def _unit(x):
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def test_an_export_of_an_unevaluated_run_says_so(tiny_export):
    from lcpr_jax.export.model_card import NOT_EVALUATED, read_card

    assert read_card(tiny_export.out)["evaluation"] == NOT_EVALUATED
    detector = LoopDetector.from_export(tiny_export.out, min_gap=2)
    assert detector.threshold is None and detector.point_draws == 1
    assert detector.whitening is None


def test_a_lidar_only_export_of_onnx_alone_takes_frames_without_images(tmp_path):
    """An export of a network that reads no images (its ONNX still has the input) runs on
    frames with image None, and its folder serves when it holds only descriptor.onnx."""
    import json

    from lcpr_jax.export.__main__ import main
    from tests.export.conftest import write_run
    from tests.export.frames import config_for, variables_for

    config = config_for("tiny+lidar_only")
    variables = variables_for(config)
    workdir, out = tmp_path / "run", tmp_path / "run" / "export"
    write_run(workdir, config, variables)
    assert main(["--workdir", str(workdir), "--out", str(out), "--formats", "onnx"]) == 0
    assert not (out / "descriptor.jaxexport").exists()
    assert json.loads((out / "model.json").read_text())["reads_images"] is False
    trained = LoopDetector.from_variables(config, variables, min_gap=2)
    exported = LoopDetector.from_export(out, min_gap=2)
    for _, scan in generated_frames(3, seed=13):
        trained.add(None, scan)
        exported.add(None, scan)
    assert np.abs(exported.descriptors - trained.descriptors).max() < TOLERANCE


def test_a_missing_export_is_named_and_model_json_names_its_export(tiny_export, tmp_path):
    import pytest

    from lcpr_jax.errors import DataError

    with pytest.raises(DataError, match=f"{tmp_path / 'none'}: no such export folder or file"):
        LoopDetector.from_export(tmp_path / "none")
    by_card = LoopDetector.from_export(tiny_export.out / "model.json", min_gap=2)
    assert by_card.point_draws == LoopDetector.from_export(tiny_export.out).point_draws


def test_the_detector_and_export_describe_with_the_evaluated_branches(tmp_path):
    """A run evaluated with eval.branches=points,fusion: from_checkpoint and the export run
    that descriptor (its threshold is for it), not the network's three-part one."""
    import json

    from lcpr_jax.export.model_card import read_card
    from lcpr_jax.export.run import export_checkpoint
    from tests.export.conftest import write_run
    from tests.export.frames import config_for, variables_for

    config = config_for("tiny")
    variables = variables_for(config)
    workdir = tmp_path / "run"
    write_run(workdir, config, variables)
    (workdir / "eval").mkdir()
    results = {
        "checkpoint": "best",
        "point_draws": 1,
        "descriptor_branches": ["points", "fusion"],
        "primary": "LCPR",
        "methods": {"LCPR": {"02": {"threshold_at_max_f1": 0.7}}},
    }
    (workdir / "eval" / "results.json").write_text(json.dumps(results))
    out = tmp_path / "export"
    export_checkpoint(workdir, "best", out, formats=("jax",))
    card = read_card(out)
    assert card["branches"] == ["points", "fusion"] and card["descriptor_dim"] == 64
    trained = LoopDetector.from_checkpoint(workdir, min_gap=2)
    exported = LoopDetector.from_export(out, min_gap=2)
    whole = LoopDetector.from_variables(config, variables)
    assert trained.threshold == exported.threshold == 0.7
    for image, scan in generated_frames(3, seed=14):
        for detector in (trained, exported, whole):
            detector.add(image, scan)
    # The three-part descriptor is the raw branches concatenated, image first: its points
    # and fusion columns, normalised, are the points + fusion descriptor.
    third = whole.descriptors.shape[1] // 3
    assert trained.descriptors.shape == (3, 2 * third)
    np.testing.assert_allclose(trained.descriptors, _unit(whole.descriptors[:, third:]), atol=1e-5)
    assert np.abs(exported.descriptors - trained.descriptors).max() < TOLERANCE
