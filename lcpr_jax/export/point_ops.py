"""FPS and kNN for export: the same indices as `lcpr_jax.ops`, written for a symbolic batch.

`lcpr_jax.ops.farthest_point_sample` groups the batch two clouds at a time and
`lcpr_jax.ops.knn_indices` selects through a min tree in a `lax.scan` of scatters; both
need a batch size known while tracing (`min(2, B)`, `lax.map` over groups of clouds). These versions
run the whole batch in one loop over the samples and select neighbours with `top_k`, whose
ONNX counterpart (TopK) also breaks ties by the lower index. tests/export compares their
indices with the ops.
"""

import jax
import jax.numpy as jnp
from jax import lax


def squared_distance(dx: jax.Array, dy: jax.Array, dz: jax.Array) -> jax.Array:
    """`dx*dx + dy*dy + dz*dz` rounded as NumPy rounds it, in operators ONNX has:
    `max(p*p, 0)` keeps each product rounded on its own (no fused multiply-add), where
    lcpr_jax.ops.distance clears the sign bit with a bitcast that ONNX Runtime lacks."""
    return jnp.maximum(dx * dx, 0.0) + jnp.maximum(dy * dy, 0.0) + jnp.maximum(dz * dz, 0.0)


# Width of the first level of the two-level argmax (as lcpr_jax.ops.fps).
_BLOCK = 128
# FPS picks per loop iteration in the ONNX formulation.
_UNROLL = 8


def _first_argmax(values: jax.Array) -> jax.Array:
    """Index of the first maximum of each row of `[B, M]` (M a multiple of `_BLOCK`): `[B]`.

    Two levels (the first block holding the maximum, then the first equal lane) keep the
    vectorised CPU path of lcpr_jax.ops.fps and its lowest-index rule.
    """
    b, m = values.shape
    blocks = values.reshape(b, m // _BLOCK, _BLOCK)
    block_max = blocks.max(axis=2)  # [B, M / BLOCK]
    best = block_max.max(axis=1, keepdims=True)  # [B, 1]
    nb = m // _BLOCK
    block = jnp.min(jnp.where(block_max == best, jnp.arange(nb, dtype=jnp.int32), nb), axis=1)
    inside = jnp.take_along_axis(blocks, block[:, None, None], axis=1)[:, 0]  # [B, BLOCK]
    lane = jnp.arange(_BLOCK, dtype=jnp.int32)
    offset = jnp.min(jnp.where(inside == best, lane, _BLOCK), axis=1)
    return block * _BLOCK + offset


def farthest_point_sample(points: jax.Array, num_samples: int, start_index: int = 0) -> jax.Array:
    """float32 `[B, N, 3]` -> int32 `[B, S]`, the indices of `lcpr_jax.ops.farthest_point_sample`.

    B may be symbolic; the loop runs over the S - 1 picks with the whole batch in its carry.
    """
    _, num_points, _ = points.shape
    if not 1 <= num_samples <= num_points or not 0 <= start_index < num_points:
        raise ValueError(
            f"farthest_point_sample: num_samples={num_samples}, start_index={start_index} "
            f"for N={num_points}"
        )
    padded_n = -(-num_points // _BLOCK) * _BLOCK
    xyz = lax.stop_gradient(points).astype(jnp.float32)
    # Padding points start at -inf running distance, so they are never picked.
    xyz = jnp.pad(xyz, ((0, 0), (0, padded_n - num_points), (0, 0)))
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]  # [B, M] each
    init = jnp.where(jnp.arange(padded_n) < num_points, jnp.inf, -jnp.inf).astype(jnp.float32)
    min_dist = jnp.zeros_like(x) + init[None]
    first = jnp.zeros_like(x[:, 0], jnp.int32) + jnp.int32(start_index)

    def step(carry, _):
        min_dist, last = carry
        pick = lambda c: jnp.take_along_axis(c, last[:, None], axis=1)  # noqa: E731
        dx, dy, dz = x - pick(x), y - pick(y), z - pick(z)
        # The same rounding as the ops: each product and sum rounded on its own.
        min_dist = jnp.minimum(min_dist, squared_distance(dx, dy, dz))
        nxt = _first_argmax(min_dist)
        return (min_dist, nxt), nxt

    _, picked = lax.scan(step, (min_dist, first), None, length=num_samples - 1)
    return jnp.concatenate([first[:, None], picked.T], axis=1)


def farthest_point_sample_few_nodes(
    points: jax.Array, num_samples: int, start_index: int = 0
) -> jax.Array:
    """The same indices as `farthest_point_sample`, with few operations per pick.

    For ONNX: onnxruntime pays a fixed cost per node and loop iteration (the gathers and
    the two-level argmax above make ~50 nodes, 2.8 ms a pick at paper size), so the last
    pick's coordinates are read by a one-hot sum (exact: one value plus zeros) and the
    next pick is one ArgMax (first index of the maximum, the same tie rule).
    """
    _, num_points, _ = points.shape
    if not 1 <= num_samples <= num_points or not 0 <= start_index < num_points:
        raise ValueError(
            f"farthest_point_sample: num_samples={num_samples}, start_index={start_index} "
            f"for N={num_points}"
        )
    coords = jnp.moveaxis(lax.stop_gradient(points).astype(jnp.float32), -1, 0)  # [3, B, N]
    lane = jnp.arange(num_points, dtype=jnp.int32)
    min_dist = jnp.full_like(coords[0], jnp.inf)
    first = jnp.zeros_like(coords[0, :, 0], jnp.int32) + jnp.int32(start_index)

    def pick(min_dist, last):
        hit = lane[None, None] == last[None, :, None]  # [1, B, N]
        centre = jnp.sum(jnp.where(hit, coords, 0.0), axis=2, keepdims=True)  # [3, B, 1]
        diff = coords - centre
        sq = jnp.maximum(diff * diff, 0.0)  # rounded on its own, as ops.distance
        min_dist = jnp.minimum(min_dist, sq[0] + sq[1] + sq[2])
        return min_dist, jnp.argmax(min_dist, axis=1).astype(jnp.int32)

    def step(carry, _):
        # _UNROLL picks per loop iteration: onnxruntime's Loop costs about as much per
        # iteration as the body's nodes. Picks past S - 1 are computed and dropped.
        min_dist, last = carry
        picks = []
        for _ in range(_UNROLL):
            min_dist, last = pick(min_dist, last)
            picks.append(last)
        return (min_dist, last), jnp.stack(picks, axis=1)  # [B, _UNROLL]

    rounds = -(-(num_samples - 1) // _UNROLL)
    _, picked = lax.scan(step, (min_dist, first), None, length=rounds)  # [rounds, B, U]
    picked = jnp.moveaxis(picked, 0, 1).reshape(-1, rounds * _UNROLL)[:, : num_samples - 1]
    return jnp.concatenate([first[:, None], picked], axis=1)


def knn_indices(queries: jax.Array, points: jax.Array, k: int) -> jax.Array:
    """`[B, S, 3]` queries, `[B, N, 3]` points -> int32 `[B, S, k]`, as `lcpr_jax.ops.knn_indices`.

    Direct differences (no |q|^2 - 2 q.p + |p|^2 cancellation), then `top_k` of the negated
    distances: nearest first, equal distances by the lower index. Holds `[B, S, N]`
    distances at once (256 MiB for 16 clouds of 512 queries among 8192 points).
    """
    num_points = points.shape[1]
    if not 1 <= k <= num_points:
        raise ValueError(f"knn_indices: k={k}, want 1 <= k <= N={num_points}")
    q = lax.stop_gradient(queries).astype(jnp.float32)
    p = lax.stop_gradient(points).astype(jnp.float32)
    diff = lambda i: q[:, :, None, i] - p[:, None, :, i]  # noqa: E731  [B, S, N]
    dist = squared_distance(diff(0), diff(1), diff(2))
    _, idx = lax.top_k(-dist, k)
    return idx.astype(jnp.int32)


def azimuth_order(centres: jax.Array) -> jax.Array:
    """int32 `[B, S]`: the stable argsort of atan2(y, x), as `lcpr_jax.models.point_embed`.

    Written as `top_k` of the negated angles over all S entries (ties by the lower index,
    i.e. stable), which ONNX expresses as one TopK.
    """
    angle = jnp.arctan2(centres[..., 1], centres[..., 0])
    # top_k orders -0.0 below 0.0 where the sort holds them equal: make every zero +0.0.
    key = jnp.where(angle == 0, jnp.float32(0), -angle)
    _, order = lax.top_k(key, centres.shape[1])
    return order.astype(jnp.int32)
