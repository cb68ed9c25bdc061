"""range_image.project: OverlapNet's spherical projection, and its jnp twin."""

import jax
import numpy as np
import pytest

from lcpr_jax.ops.range_image import project, project_batch, project_jnp

H, W = 64, 900


def _spherical(r, yaw_deg, pitch_deg):
    """x, y, z of points at range r, azimuth atan2(y, x) = yaw, elevation pitch (degrees)."""
    yaw, pitch = np.deg2rad(yaw_deg), np.deg2rad(pitch_deg)
    return np.stack(
        [r * np.cos(pitch) * np.cos(yaw), r * np.cos(pitch) * np.sin(yaw), r * np.sin(pitch)], -1
    ).astype(np.float32)


@pytest.mark.parametrize(
    "yaw, column",
    [
        (179.9, 0),
        (-179.9, W - 1),
        (0.1, W // 2 - 1),
        (-0.1, W // 2),
        (90.1, W // 4 - 1),
        (-90.1, 3 * W // 4),
    ],
)
def test_known_directions_land_in_their_column(yaw, column):
    # Column 0 looks at yaw +180 degrees; columns run clockwise (towards negative yaw).
    image = project(_spherical(np.array([10.0]), np.array([yaw]), np.array([0.0])))
    rows, cols = np.nonzero(image >= 0)
    assert cols.tolist() == [column]
    # Elevation 0 lies 3/28 of the way down a +3..-25 degree field of view.
    assert rows.tolist() == [int(np.floor(3.0 / 28.0 * H))]
    assert image[rows[0], cols[0]] == pytest.approx(10.0, rel=1e-6)


def test_rows_span_the_vertical_field_of_view():
    pts = _spherical(np.full(3, 20.0), np.zeros(3), np.array([2.9, -24.9, -40.0]))
    rows = [np.nonzero(project(p[None]) >= 0)[0][0] for p in pts]
    # Beyond the field of view clamps to the last row, as OverlapNet.
    assert rows == [0, H - 1, H - 1]


def test_nearest_point_wins_whatever_the_order():
    near, far = _spherical(np.array([5.0, 30.0]), np.array([45.0, 45.0]), np.array([-5.0, -5.0]))
    for pts in (np.stack([near, far]), np.stack([far, near])):
        image = project(pts)
        assert np.count_nonzero(image >= 0) == 1
        assert image.max() == pytest.approx(5.0, rel=1e-6)


def test_empty_pixels_are_minus_one_and_far_points_are_dropped():
    pts = _spherical(np.array([10.0, 60.0, 0.0]), np.array([10.0, -60.0, 0.0]), np.zeros(3))
    image = project(pts, max_range=50.0)
    assert image.shape == (H, W) and image.dtype == np.float32
    assert np.count_nonzero(image != -1.0) == 1  # the 60 m point and the origin are dropped


def test_jnp_projection_equals_numpy_and_yaw_rolls_columns():
    rng = np.random.default_rng(0)
    # Directions at pixel centres, so rounding cannot move a point across a pixel border.
    cols = rng.integers(0, W, 3000)
    rows = rng.integers(0, H, 3000)
    yaw = 180.0 - (cols + 0.5) * 360.0 / W
    pitch = 3.0 - (rows + 0.5) * 28.0 / H
    pts = _spherical(rng.uniform(1.0, 49.0, 3000), yaw, pitch)
    batch = np.stack([pts, pts[::-1] * 0.5])
    expected = project_batch(batch)
    got = np.asarray(jax.jit(project_jnp)(batch))
    # Same pixels filled; ranges equal up to float32 rounding (XLA fuses multiply-adds).
    np.testing.assert_array_equal(got >= 0, expected >= 0)
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    assert (expected[0] >= 0).sum() > 2000
    # A yaw rotation by m columns rolls the image by m columns.
    m = 37
    turned = _spherical(np.linalg.norm(pts, axis=1), yaw + m * 360.0 / W, pitch)
    rolled = np.roll(expected[0], -m, axis=1)
    np.testing.assert_array_equal(project(turned) >= 0, rolled >= 0)
    np.testing.assert_allclose(project(turned), rolled, rtol=1e-5)
