"""Parameter-free point operations: farthest point sampling, kNN, grouping; `range_image` the
spherical range-image projection (NumPy and jnp twins)."""

from lcpr_jax.ops.fps import farthest_point_sample
from lcpr_jax.ops.grouping import gather_points, sample_and_group
from lcpr_jax.ops.knn import knn_indices

__all__ = ["farthest_point_sample", "gather_points", "knn_indices", "sample_and_group"]
