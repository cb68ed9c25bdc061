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
