"""LoopDetector: same descriptors as the cached pipeline, min_gap exclusion, thresholding."""

import jax
import numpy as np
import pytest

from configs.default import get_config
from lcpr_jax.data.cache import write_sequence_cache
from lcpr_jax.data.preprocess import resample_points, resize_image
from lcpr_jax.embed import embed_sequence
from lcpr_jax.errors import DataError
from lcpr_jax.evaluation.loop_detector import RESAMPLE_SEED, LoopDetector
from tests.evaluation.toy import ToyNet


@pytest.fixture(scope="module")
def setup():
    config = get_config("tiny")
    model = ToyNet()
    h, w = config.data.image_size
    variables = model.init(
        jax.random.key(0),
        np.zeros((1, h, w, 3), np.float32),
        np.zeros((1, config.data.num_points, 3), np.float32),
    )
    rng = np.random.default_rng(0)
    frames = [
        (
            rng.integers(0, 255, (90, 200, 3), dtype=np.uint8),
            rng.normal(0, 15, (3000, 4)).astype(np.float32),
        )
        for _ in range(4)
    ]
    return config, model, variables, frames


def test_detector_matches_cached_pipeline_and_respects_min_gap(setup, tmp_path):
    config, model, variables, frames = setup
    det = LoopDetector(model, variables, config.data, threshold=None, min_gap=2)
    # Frames 0-3, then frame 1 again: it must come back as frame 1 at distance ~0.
    matches = [det.add(img, scan) for img, scan in frames + [frames[1]]]
    assert matches[:2] == [None, None]
    assert matches[2] is not None and matches[2].index == 0
    assert matches[4].index == 1 and matches[4].distance < 1e-3
    d = config.data
    cache = write_sequence_cache(
        tmp_path / "c",
        np.stack([resize_image(img, d.image_size) for img, _ in frames]),
        np.stack(
            [
                resample_points(s, d.num_points, np.random.default_rng(RESAMPLE_SEED))
                for _, s in frames
            ]
        ),
        np.zeros((4, 3)),
        np.arange(4.0),
        {"sequence": "x"},
    )
    want = embed_sequence(model, variables, cache, d, batch_size=4, progress=False)
    np.testing.assert_allclose(det.descriptors[:4], want, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(det.descriptors, axis=1), 1.0, rtol=1e-4)


def test_threshold_rejects_far_matches(setup):
    config, model, variables, frames = setup
    det = LoopDetector(model, variables, config.data, threshold=1e-4, min_gap=1)
    det.add_descriptor(np.eye(8)[0])
    assert det.add_descriptor(np.eye(8)[1]) is None  # distance sqrt(2) > threshold
    m = det.add_descriptor(np.eye(8)[0])
    assert m is not None and m.index == 0
    with pytest.raises(DataError, match="uint8"):
        det.add(np.zeros((10, 10, 3), np.float32), frames[0][1])


def test_range_image_models_get_the_range_image_of_the_full_scan(setup):
    from lcpr_jax.models import build_model
    from lcpr_jax.ops.range_image import project
    from lcpr_jax.train.state import init_variables

    _, _, _, frames = setup
    config = get_config("tiny+overlap_transformer")
    config.data.num_points = 64
    model = build_model(config.model)
    variables = init_variables(model, jax.random.key(0), config.data.image_size, 64)
    det = LoopDetector.from_variables(config, variables)
    image, scan = frames[0]
    r = config.data.range_image
    ranges = project(scan, r.fov_up, r.fov_down, r.height, r.width, r.max_range)[None]
    images, points = det.preprocess(image, scan)
    forward = jax.jit(lambda v, i, p, r=None: model.apply(v, i, p, range_images=r))
    expected = np.asarray(forward(variables, images, points, ranges))[0]
    np.testing.assert_allclose(det.describe(image, scan), expected, atol=1e-6)
    # Not the range image of the 64 resampled points, which is much emptier.
    sparse = np.asarray(forward(variables, images, points))[0]
    assert np.abs(sparse - expected).max() > 1e-3


def test_whitening_applies_to_every_described_frame(setup):
    from lcpr_jax.retrieval.whitening import fit_whitening

    config, model, variables, frames = setup
    plain = LoopDetector(model, variables, config.data, min_gap=1)
    raw = np.stack([plain.describe(img, scan) for img, scan in frames])
    whitening = fit_whitening(np.random.default_rng(0).normal(size=(50, 8)), -0.5, dims=4)
    det = LoopDetector(model, variables, config.data, min_gap=1, whitening=whitening)
    for img, scan in frames:
        det.add(img, scan)
    assert det.descriptors.shape == (4, 4)
    np.testing.assert_allclose(det.descriptors, whitening(raw), atol=1e-5)


def test_bad_settings_and_an_empty_image_are_one_sentence(setup, tmp_path):
    import json

    from lcpr_jax.errors import CheckpointError, ConfigError
    from lcpr_jax.runs.saved_evaluation import saved_threshold

    config, model, variables, frames = setup
    for threshold in ("abc", float("nan"), -1.0):
        with pytest.raises(ConfigError, match="loop detector threshold"):
            LoopDetector(model, variables, config.data, threshold=threshold)
    for min_gap in (-1, 2.5, "50"):
        with pytest.raises(ConfigError, match="loop detector min_gap"):
            LoopDetector(model, variables, config.data, min_gap=min_gap)
    det = LoopDetector(model, variables, config.data, threshold=np.float32(0.5), min_gap=50.0)
    assert det.threshold == 0.5 and det.min_gap == 50
    with pytest.raises(DataError, match="loop detector image: shape \\(0, 0, 3\\)"):
        det.add(np.zeros((0, 0, 3), np.uint8), frames[0][1])
    # A damaged results.json is said, not read as "no threshold" (every match a loop).
    (tmp_path / "eval").mkdir()
    (tmp_path / "eval" / "results.json").write_text("{trunc")
    with pytest.raises(CheckpointError, match="results.json: unreadable"):
        saved_threshold(tmp_path)
    (tmp_path / "eval" / "results.json").write_text(json.dumps([1, 2]))
    with pytest.raises(CheckpointError, match="not the results evaluate.py writes"):
        saved_threshold(tmp_path)
    bad = {"primary": "LCPR", "methods": {"LCPR": {"00": {"threshold_at_max_f1": "0.5"}}}}
    (tmp_path / "eval" / "results.json").write_text(json.dumps(bad))
    with pytest.raises(
        CheckpointError, match="\"threshold_at_max_f1\" is '0.5', expected a number"
    ):
        saved_threshold(tmp_path)
