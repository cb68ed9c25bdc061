"""PCA whitening: what it does to the training descriptors, that it survives a file, and
the one-sentence errors of bad input."""

import numpy as np
import pytest

from lcpr_jax.errors import CheckpointError, DataError
from lcpr_jax.retrieval import metrics
from lcpr_jax.retrieval.whitening import Whitening, fit_whitening, load_whitening


def _anisotropic(n=400, d=16, seed=0):
    """Descriptors whose variance is mostly along three directions shared by all places."""
    rng = np.random.default_rng(seed)
    basis = np.linalg.qr(rng.normal(size=(d, d)))[0]
    scales = np.r_[np.full(3, 10.0), np.full(d - 3, 0.5)]
    return rng.normal(size=(n, d)) * scales @ basis.T + 3.0


def test_full_whitening_gives_the_training_descriptors_identity_covariance():
    x = _anisotropic()
    w = fit_whitening(x, power=-0.5)
    # Before the final normalisation the whitened training set has unit covariance.
    y = (x - w.mean) @ w.projection
    np.testing.assert_allclose(np.cov(y, rowvar=False), np.eye(16), atol=1e-8)
    out = w(x)
    assert out.dtype == np.float32 and out.shape == (400, 16)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-6)
    # One descriptor in, one out, the same as the row of a batch.
    np.testing.assert_allclose(w(x[7]), out[7], atol=1e-6)


def test_dims_keeps_the_largest_principal_directions():
    x = _anisotropic()
    w = fit_whitening(x, power=-0.25, dims=3)
    assert (w.input_dim, w.output_dim) == (16, 3)
    # The three kept directions are the high-variance ones: they span almost all of x.
    centred = x - w.mean
    basis = np.linalg.qr(w.projection)[0]
    kept = np.linalg.norm(centred @ basis, axis=1) ** 2
    assert kept.sum() / (np.linalg.norm(centred, axis=1) ** 2).sum() > 0.9


def test_whitening_helps_where_a_shared_direction_drowns_the_places():
    """Revisits differ from their first pass only slightly along every direction, but all
    frames vary a lot along a few nuisance directions: raw distances confuse places,
    whitened ones (fitted on other frames of the same kind) do not."""
    rng = np.random.default_rng(1)
    d, n_places = 32, 60
    place = rng.normal(0, 1.0, (n_places, d))

    def frames(order, nuisance_scale):
        nuisance = np.zeros((len(order), d))
        nuisance[:, :2] = rng.normal(0, nuisance_scale, (len(order), 2))
        return place[order] + nuisance + rng.normal(0, 0.3, (len(order), d))

    train = frames(rng.integers(0, n_places, 500), 12.0)
    order = np.r_[np.arange(n_places), np.arange(n_places)]
    seq = frames(order, 12.0)
    positions = np.stack([order * 20.0, np.zeros(len(order))], 1)
    raw = metrics.loop_closure_pr(seq, positions, 5.0, 30)
    white = metrics.loop_closure_pr(fit_whitening(train)(seq), positions, 5.0, 30)
    assert white.max_f1 > raw.max_f1 + 0.2


def test_save_and_load_round_trip(tmp_path):
    w = fit_whitening(_anisotropic(), power=-0.25, dims=8)
    path = w.save(tmp_path / "eval" / "whitening.npz")
    back = load_whitening(path)
    assert isinstance(back, Whitening) and back.power == -0.25 and back.fitted_on == 400
    x = _anisotropic(seed=3)
    np.testing.assert_array_equal(back(x), w(x))
    assert not list(tmp_path.glob("eval/*.tmp*"))


def test_bad_input_gets_one_sentence(tmp_path):
    with pytest.raises(DataError, match="NaN or inf"):
        fit_whitening(np.full((4, 3), np.nan))
    with pytest.raises(DataError, match=r"needs \[N >= 2, D\]"):
        fit_whitening(np.ones((1, 3)))
    with pytest.raises(DataError, match="power 0.5 is outside"):
        fit_whitening(_anisotropic(), power=0.5)
    w = fit_whitening(_anisotropic())
    with pytest.raises(DataError, match="fitted on 16-d descriptors"):
        w(np.ones((2, 8)))
    broken = tmp_path / "whitening.npz"
    broken.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(CheckpointError, match=f"whitening file {broken}: unreadable"):
        load_whitening(broken)
    with pytest.raises(CheckpointError, match="not found"):
        load_whitening(tmp_path / "missing.npz")
