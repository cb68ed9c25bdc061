"""resample_points / clean_points: the rows kept and picked, non-finite and far rows included."""

import numpy as np
import pytest

from lcpr_jax.data.preprocess import clean_points, resample_points


def _plain_clean(points, max_range):
    """The rule written plainly: finite rows, within max_range when it is > 0."""
    xyz = np.asarray(points, np.float32)[:, :3]
    keep = np.isfinite(xyz).all(axis=1)
    if max_range > 0:
        keep &= np.einsum("ij,ij->i", xyz, xyz) <= max_range * max_range
    return xyz[keep]


def _scan(bad: bool, dtype):
    rng = np.random.default_rng(4)
    scan = np.c_[rng.normal(0, 20, (3000, 3)), rng.uniform(0, 1, 3000)].astype(dtype)
    if bad:
        rows, cols = rng.integers(0, 3000, 60), rng.integers(0, 3, 60)
        scan[rows, cols] = np.tile([np.nan, np.inf, -np.inf], 20)
        scan[rng.integers(0, 3000, 5), 3] = np.nan  # the intensity column is not looked at
    return scan


@pytest.mark.parametrize("bad", [False, True])
@pytest.mark.parametrize("max_range", [0.0, 25.0])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_clean_and_resample_follow_the_plain_rule(bad, max_range, dtype):
    scan = _scan(bad, dtype)
    expected = _plain_clean(scan, max_range)
    got = clean_points(scan, max_range)
    np.testing.assert_array_equal(got, expected)
    assert got.flags.c_contiguous and not np.shares_memory(got, scan)
    if bad:
        assert len(expected) < len(scan)
    for num in (1000, 5000):  # without and with replacement
        out = resample_points(scan, num, np.random.default_rng(0), max_range=max_range)
        rng = np.random.default_rng(0)
        idx = rng.choice(len(expected), num, replace=num > len(expected))
        if num <= len(expected):
            idx.sort()
        np.testing.assert_array_equal(out, expected[idx])
