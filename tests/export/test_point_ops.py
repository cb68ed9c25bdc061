"""The export formulations of FPS, kNN and the azimuth sort give the ops' exact indices."""

import jax
import numpy as np
import pytest

from lcpr_jax import ops
from lcpr_jax.data.scans import read_kitti_bin
from lcpr_jax.export import point_ops
from lcpr_jax.models.point_embed import azimuth_order
from tests.export.frames import KITTI_SCANS


def _clouds(batch, n, seed, quantise=False):
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(batch, n, 3)).astype(np.float32)
    if quantise:  # many equal distances and duplicate points: the tie rules matter
        pts = np.round(pts * 2) / 2
    return pts


@pytest.mark.parametrize("batch", [1, 3])
@pytest.mark.parametrize("quantise", [False, True])
def test_fps_and_knn_indices_equal_the_ops(batch, quantise):
    pts = _clouds(batch, 1000, seed=batch, quantise=quantise)
    want = np.asarray(ops.farthest_point_sample(pts, 64, 5))
    for fps in (point_ops.farthest_point_sample, point_ops.farthest_point_sample_few_nodes):
        got = np.asarray(jax.jit(fps, static_argnums=(1, 2))(pts, 64, 5))
        np.testing.assert_array_equal(got, want)
    centres = np.take_along_axis(pts, want[..., None], axis=1)
    want_knn = np.asarray(ops.knn_indices(centres, pts, 16))
    got_knn = np.asarray(jax.jit(point_ops.knn_indices, static_argnums=2)(centres, pts, 16))
    np.testing.assert_array_equal(got_knn, want_knn)


def test_azimuth_order_equals_the_stable_argsort():
    centres = _clouds(2, 256, seed=7, quantise=True)  # equal angles: stability matters
    np.testing.assert_array_equal(
        np.asarray(point_ops.azimuth_order(centres)), np.asarray(azimuth_order(centres))
    )


def test_indices_on_real_kitti_scans_under_a_symbolic_batch(shared_data):
    # 8192 points of each scan (every k-th, in scan order), scaled as the network sees them.
    scans = [read_kitti_bin(p)[:, :3] for p in KITTI_SCANS[:2]]
    n = 8192
    pts = np.stack([s[:: len(s) // n][:n] for s in scans]) / np.float32(50.0)

    def both(p):
        centres_idx = point_ops.farthest_point_sample(p, 512, 0)
        centres = jax.vmap(lambda v, i: v[i])(p, centres_idx)
        return centres_idx, point_ops.knn_indices(centres, p, 32)

    (b,) = jax.export.symbolic_shape("b")
    exported = jax.export.export(jax.jit(both))(jax.ShapeDtypeStruct((b, n, 3), np.float32))
    got_fps, got_knn = exported.call(pts)
    want_fps = np.asarray(ops.farthest_point_sample(pts, 512, 0))
    np.testing.assert_array_equal(np.asarray(got_fps), want_fps)
    centres = np.take_along_axis(pts, want_fps[..., None], axis=1)
    np.testing.assert_array_equal(
        np.asarray(got_knn), np.asarray(ops.knn_indices(centres, pts, 32))
    )
