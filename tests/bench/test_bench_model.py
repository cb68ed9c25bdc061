"""bench_model's `jax cached` rows: the JAX model's FPS / kNN swapped for cached indices."""

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from lcpr_jax.models import point_embed
from lcpr_jax.ops import farthest_point_sample, gather_points, knn_indices

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

from bench_model import CachedJaxPointOps  # noqa: E402


def test_cached_point_ops_give_the_real_indices_and_only_those():
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (2, 64, 3)).astype(np.float32)
    m = SimpleNamespace(num_centres=(16, 8), num_neighbours=4, fps_start_index=0)
    fps, knn = point_embed.farthest_point_sample, point_embed.knn_indices
    with CachedJaxPointOps(points, m):
        xyz = points
        for num in m.num_centres:
            idx = point_embed.farthest_point_sample(xyz, num, 0)
            np.testing.assert_array_equal(idx, farthest_point_sample(xyz, num, 0))
            centres = gather_points(xyz, idx)
            nbr = point_embed.knn_indices(centres, xyz, 4)
            np.testing.assert_array_equal(nbr, knn_indices(centres, xyz, 4))
            xyz = centres
        with pytest.raises(KeyError, match="no indices"):
            point_embed.farthest_point_sample(points[:1], 16, 0)  # another batch
        with pytest.raises(KeyError, match="no indices"):
            point_embed.knn_indices(xyz, xyz, 4)  # a call no stage makes
    assert (point_embed.farthest_point_sample, point_embed.knn_indices) == (fps, knn)
