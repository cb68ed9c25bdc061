"""Triplet, lazy triplet and batch-hard losses against NumPy, and safe gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lcpr_jax import losses
from lcpr_jax.errors import ConfigError


def _desc(b, t, d, seed=0):
    x = np.random.default_rng(seed).normal(size=(b, t, d)).astype(np.float32)
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def _np_dist(a, b):
    return np.sqrt(np.sum((a - b) ** 2, axis=-1))


def np_triplet(x, m):
    q, p, n = x[:, 0], x[:, 1], x[:, 2:]
    h = np.maximum(m + _np_dist(q, p)[:, None] - _np_dist(q[:, None], n), 0)
    return h.mean(), (h > 0).mean()


def np_lazy(x, m):
    q, p, n = x[:, 0], x[:, 1], x[:, 2:]
    h = np.maximum(m + _np_dist(q, p) - _np_dist(q[:, None], n).min(1), 0)
    return h.mean(), (h > 0).mean()


def _np_batch_hard_distances(x):
    """(d to its tuple partner, d to its nearest negative) of each batch-hard anchor."""
    b, t, _ = x.shape
    pairs = []
    for i in range(b):
        for a, partner in ((0, 1), (1, 0)):
            anchor = x[i, a]
            negs = [x[i, k] for k in range(2, t)]
            negs += [x[j, k] for j in range(b) if j != i for k in range(t)]
            d_neg = min(_np_dist(anchor, n) for n in negs)
            pairs.append((_np_dist(anchor, x[i, partner]), d_neg))
    return pairs


def np_batch_hard(x, m):
    h = np.array([max(m + d_pos - d_neg, 0.0) for d_pos, d_neg in _np_batch_hard_distances(x)])
    return h.mean(), (h > 0).mean()


@pytest.mark.parametrize(
    "name,ref", [("triplet", np_triplet), ("lazy_triplet", np_lazy), ("batch_hard", np_batch_hard)]
)
@pytest.mark.parametrize("shape,margin", [((1, 3, 8), 0.5), ((4, 4, 16), 0.1), ((3, 6, 5), 2.0)])
def test_losses_match_numpy(name, ref, shape, margin):
    x = _desc(*shape, seed=sum(shape))
    loss, active = losses.get_loss(name)(jnp.asarray(x), margin)
    want_loss, want_active = ref(x, margin)
    np.testing.assert_allclose(loss, want_loss, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(active, want_active, rtol=1e-6)


def test_batch_hard_uses_other_tuples_as_negatives():
    # Tuple 1's query equals tuple 0's query: batch-hard must find it (distance 0),
    # lazy triplet (own negatives only) must not.
    x = _desc(2, 3, 8)
    x[1, 0] = x[0, 0]
    hard, _ = losses.batch_hard_loss(jnp.asarray(x), 0.5)
    lazy, _ = losses.lazy_triplet_loss(jnp.asarray(x), 0.5)
    assert float(hard) > float(lazy)
    np.testing.assert_allclose(hard, np_batch_hard(x, 0.5)[0], rtol=1e-5)


@pytest.mark.parametrize("name", losses.LOSSES)
def test_gradient_finite_when_query_equals_positive(name):
    x = _desc(2, 4, 8)
    x[:, 1] = x[:, 0]  # d(q, p) = 0: a plain sqrt has an infinite derivative here
    grad = jax.grad(lambda d: losses.get_loss(name)(d, 2.0)[0])(jnp.asarray(x))
    assert np.isfinite(np.asarray(grad)).all()
    assert np.abs(np.asarray(grad)).sum() > 0  # the negatives still get a gradient


def test_safe_distance_values_and_zero():
    a = jnp.array([[0.0, 0.0], [3.0, 4.0]])
    np.testing.assert_allclose(losses.safe_distance(a, jnp.zeros_like(a)), [0.0, 5.0])


def test_unknown_loss_and_bad_shape():
    with pytest.raises(ConfigError, match="train.loss='hinge'"):
        losses.get_loss("hinge")
    with pytest.raises(ConfigError, match=r"\[B, T, D\]"):
        losses.triplet_loss(jnp.zeros((2, 2, 4)), 0.5)


def _hand_made_batch():
    """2 tuples of T=3 on a line (x metres): tuple 0 = (0, 3, 100), tuple 1 = (4, 1, 30);
    d_pos 5, d_neg 50. Frame rows: 0..2 tuple 0, 3..5 tuple 1."""
    x = np.array([[0.0, 3.0, 100.0], [4.0, 1.0, 30.0]])
    positions = np.zeros((2, 3, 3))
    positions[..., 0] = x
    return positions, np.zeros((2, 3), np.int32)


def test_batch_hard_masks_from_hand_made_positions():
    positions, groups = _hand_made_batch()
    pos, neg = losses.batch_hard_masks(
        jnp.asarray(positions.reshape(6, 3)), jnp.asarray(groups.reshape(6)), 3, 5.0, 50.0
    )
    pos, neg = np.asarray(pos), np.asarray(neg)
    # anchors: q0 (x=0), q1 (x=4), p0 (x=3), p1 (x=1); frames x = 0, 3, 100, 4, 1, 30
    np.testing.assert_array_equal(pos[0], [0, 1, 0, 1, 1, 0])  # q0: 3, 4, 1 within 5 m
    np.testing.assert_array_equal(neg[0], [0, 0, 1, 0, 0, 0])  # only 100 is beyond 50 m
    np.testing.assert_array_equal(pos[1], [1, 1, 0, 0, 1, 0])  # q1 at 4: 0, 3, 1
    np.testing.assert_array_equal(neg[1], [0, 0, 1, 0, 0, 0])  # 30 m is neither
    assert not (pos & neg).any()
    # Another group: never a positive, always a negative, whatever the coordinates.
    groups[1] = 1
    pos, neg = losses.batch_hard_masks(
        jnp.asarray(positions.reshape(6, 3)), jnp.asarray(groups.reshape(6)), 3, 5.0, 50.0
    )
    np.testing.assert_array_equal(np.asarray(pos)[0], [0, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(np.asarray(neg)[0], [0, 0, 1, 1, 1, 1])


def test_batch_hard_with_positions_never_takes_a_near_frame_as_negative():
    positions, groups = _hand_made_batch()
    x = _desc(2, 3, 8, seed=5)
    # Tuple 1's query shows tuple 0's place (4 m away): position-blind batch_hard takes it as
    # a negative at distance 0 (a full margin of loss); with positions it is a positive.
    x[1, 0] = x[0, 0]
    blind, _ = losses.batch_hard_loss(jnp.asarray(x), 0.5)
    loss, active = losses.batch_hard_loss(
        jnp.asarray(x), 0.5, jnp.asarray(positions), jnp.asarray(groups), 5.0, 50.0
    )
    # NumPy reference: hardest positive / hardest negative from the masks above.
    frames = x.reshape(6, 8)
    xs = positions.reshape(6, 3)[:, 0]
    hinges = []
    for row in (0, 3, 1, 4):  # q0, q1, p0, p1
        partner = {0: 1, 3: 4, 1: 0, 4: 3}[row]
        near = [j for j in range(6) if j != row and (abs(xs[j] - xs[row]) <= 5 or j == partner)]
        far = [j for j in range(6) if abs(xs[j] - xs[row]) > 50 and j != partner]
        dp = max(_np_dist(frames[row], frames[j]) for j in near)
        dn = min(_np_dist(frames[row], frames[j]) for j in far)
        hinges.append(max(0.5 + dp - dn, 0.0))
    np.testing.assert_allclose(loss, np.mean(hinges), rtol=1e-5)
    np.testing.assert_allclose(active, np.mean(np.array(hinges) > 0), rtol=1e-6)
    assert float(blind) >= 0.5 and float(loss) != pytest.approx(float(blind))
    grad = jax.grad(
        lambda d: losses.batch_hard_loss(
            d, 0.5, jnp.asarray(positions), jnp.asarray(groups), 5.0, 50.0
        )[0]
    )(jnp.asarray(x))
    assert np.isfinite(np.asarray(grad)).all()


def test_tuple_distances():
    x = _desc(3, 4, 8, seed=2)
    out = losses.tuple_distances(jnp.asarray(x))
    np.testing.assert_allclose(out["pos_dist"], _np_dist(x[:, 0], x[:, 1]).mean(), rtol=1e-5)
    want = _np_dist(x[:, :1], x[:, 2:]).min(1).mean()
    np.testing.assert_allclose(out["neg_dist"], want, rtol=1e-5)


def np_batch_hard_global(x, m, g):
    """np_batch_hard plus each anchor's positive against the batch's closest negative pair."""
    pairs = _np_batch_hard_distances(x)
    closest = min(d_neg for _, d_neg in pairs)
    return np_batch_hard(x, m)[0] + np.mean([max(g + d - closest, 0.0) for d, _ in pairs])


def test_batch_hard_global_margin_adds_the_batch_wide_term():
    x = _desc(4, 4, 16, seed=2)
    plain, active = losses.batch_hard_loss(jnp.asarray(x), 0.1)
    both, active_both = losses.batch_hard_loss(jnp.asarray(x), 0.1, global_margin=0.3)
    np.testing.assert_allclose(both, np_batch_hard_global(x, 0.1, 0.3), rtol=1e-5)
    assert float(both) > float(plain)  # the batch-wide term is active on random descriptors
    assert float(active_both) == float(active)  # "active" stays the triplet term's fraction
    # Positives far inside every other-place distance: the extra term vanishes.
    tight = x.copy()
    tight[:, 1] = tight[:, 0]
    no_extra, _ = losses.batch_hard_loss(jnp.asarray(tight), 0.0, global_margin=1e-3)
    np.testing.assert_allclose(no_extra, 0.0, atol=1e-6)
