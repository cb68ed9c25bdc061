"""Sequence consistency: diagonal means checked by hand, both directions, and the searches."""

import numpy as np

from lcpr_jax.evaluation import sequence
from lcpr_jax.handcrafted import scan_context as sc


def test_diagonal_mean_matches_hand_computed_forward_and_reverse():
    d = np.arange(20, dtype=np.float64).reshape(4, 5) % 7  # any matrix without structure
    s = sequence.diagonal_mean(d, 3)
    # (0, 1): forward d[0,1], d[1,2], d[2,3]; reverse d[0,1], d[1,0] (d[2,-1] is outside).
    forward = (d[0, 1] + d[1, 2] + d[2, 3]) / 3
    reverse = (d[0, 1] + d[1, 0]) / 2
    assert np.isclose(s[0, 1], min(forward, reverse))
    # (1, 4): forward d[1,4] alone (d[2,5] is outside); reverse d[1,4], d[2,3], d[3,2].
    assert np.isclose(s[1, 4], min(d[1, 4], (d[1, 4] + d[2, 3] + d[3, 2]) / 3))
    # The last query has a window of one frame.
    np.testing.assert_allclose(s[3], d[3])
    np.testing.assert_allclose(sequence.diagonal_mean(d, 1), d)


def test_reverse_revisit_wins_over_a_single_lucky_frame():
    # Queries 0..4 revisit database frames 9..5 backwards (distance 0.2 each); database
    # frame 2 is a single-frame lookalike of query 0 (0.1) whose neighbours do not match.
    d = np.ones((5, 10))
    for k in range(5):
        d[k, 9 - k] = 0.2
    d[0, 2] = 0.1
    assert int(np.argmin(d[0])) == 2
    s = sequence.diagonal_mean(d, 4)
    assert int(np.argmin(s[0])) == 9
    assert np.isclose(s[0, 9], 0.2)
    assert np.isclose(s[0, 2], (0.1 + 1 + 1) / 3)  # reverse: d[0,2], d[1,1], d[2,0]


def test_matrix_neighbours_loop_mask_and_padding():
    rng = np.random.default_rng(0)
    d = rng.random((8, 8))
    nb = sequence.matrix_neighbours(d, k=3, min_gap=5)
    assert list(nb.db_sizes) == [0, 0, 0, 0, 0, 1, 2, 3]
    assert (nb.indices[:5] == -1).all()
    assert nb.indices[5, 0] == 0 and (nb.indices[5, 1:] == -1).all()
    row = d[7, :3]
    assert list(nb.indices[7]) == list(np.argsort(row))
    np.testing.assert_allclose(nb.distances[7], np.sort(row))


def test_scan_context_matrix_matches_pairwise_distance():
    rng = np.random.default_rng(1)
    descs = rng.random((4, sc.NUM_RINGS, sc.NUM_SECTORS)).astype(np.float32)
    m = sequence.scan_context_matrix(descs[:2], descs)
    for i in range(2):
        for j in range(4):
            assert np.isclose(m[i, j], sc.distance(descs[i], descs[j]))
