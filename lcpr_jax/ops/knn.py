"""Exact k nearest neighbours under jit: one pass of block minima, then k rounds of a min tree.

Layout (chosen by measurement on XLA's CPU backend, jax 0.10): the pass over all query-point
pairs keeps the queries on the minor axis, where XLA vectorises the fused distance and the
minimum over each block of points without storing the `[S, N]` distances; the k rounds keep
each query's tree row-contiguous, so a round gathers one contiguous group of block minima and
one contiguous block of coordinates per query. The whole batch's pass runs at once (inside
a `lax.map` body the same fusion ran 2x slower); the rounds run a few clouds at a time.
"""

from functools import partial

import jax
import jax.numpy as jnp
from jax import lax

from lcpr_jax.ops.distance import squared_distance

# Sentinel above every distance's bit pattern (+inf is 0x7f800000, NaN 0x7fc00000).
_BIG = jnp.iinfo(jnp.int32).max


def _config(num_points: int) -> tuple[int, int, int]:
    """(points per block, blocks per group, clouds per round batch) for N points.

    Measured at k = 32 (16 clouds): 8192 points 32 / 16 / 2, 512 points 16 / 8 / 4.
    """
    if num_points >= 2048:
        return 32, 16, 2
    return 16, 8, 4


def _distance_bits(dx: jax.Array, dy: jax.Array, dz: jax.Array) -> jax.Array:
    """`dx*dx + dy*dy + dz*dz` rounded as NumPy rounds it, as int32 bits.

    The bits of a float32 >= 0 order as the values do (+inf and NaN above every finite one),
    so the min tree compares integers, which XLA's CPU backend reduces faster than floats.
    """
    return lax.bitcast_convert_type(squared_distance(dx, dy, dz), jnp.int32)


def _first(values: jax.Array, target: jax.Array) -> jax.Array:
    """Lowest position along the last axis where `values` equals `target[..., None]`."""
    n = values.shape[-1]
    lane = lax.broadcasted_iota(jnp.int32, values.shape, values.ndim - 1)
    return jnp.min(jnp.where(values == target[..., None], lane, n), axis=-1)


def _block_minima(queries, points, block: int, width: int):
    """Per query the minimum distance bits of each block and of each group of blocks.

    `queries` `[C, S, 3]`, `points` `[C, P, 3]` with P a whole number of groups: returns
    `leaves` int32 `[C, S, P / block / width, width]` and `upper` `[C, S, P / block / width]`.
    """
    c, s, _ = queries.shape
    num_blocks = points.shape[1] // block
    coords = jnp.moveaxis(points, 2, 0).reshape(3, c, num_blocks, block)
    q = jnp.moveaxis(queries, 2, 0)  # [3, C, S]
    # Materialised first: with the transposes fused into it, the pass is not vectorised.
    coords, q = lax.optimization_barrier((coords, q))
    diff = [coords[i][..., None] - q[i][:, None, None] for i in range(3)]  # [C, nb, block, S]
    leaves = _distance_bits(*diff).min(axis=2)  # [C, nb, S]
    upper = leaves.reshape(c, num_blocks // width, width, s).min(axis=2)
    leaves = jnp.swapaxes(leaves, 1, 2).reshape(c, s, num_blocks // width, width)
    return leaves, jnp.swapaxes(upper, 1, 2)


def _select(queries, blocks, leaves, upper, k: int, block: int):
    """k rounds of the min tree: int32 `[C, S, k]`, nearest first, ties by the lowest index.

    Each round takes the smallest (distance, index) pair not taken yet. Every entry of the
    tree is the minimum distance over the untaken points below it; a point's index orders
    the blocks and groups, so the first group and block holding the minimum hold its lowest
    index. Untaken points are those after the last taken pair in (distance, index) order,
    so the taken ones need no mark; only the chosen block's leaf and group entry change.
    Distances are recomputed from the block's coordinates with the same rounding as the
    first pass, so both agree bit for bit.
    """
    c, s, num_groups, width = leaves.shape
    cloud = jnp.arange(c)[:, None]
    row = jnp.arange(s)[None]
    lane = jnp.arange(block, dtype=jnp.int32)
    slot = jnp.arange(width, dtype=jnp.int32)
    group_rows = leaves.reshape(c * s * num_groups, width)
    coords = blocks.reshape(c * num_groups * width, 3 * block)
    qx, qy, qz = (queries[..., i : i + 1] for i in range(3))

    def take_one(carry, _):
        leaves, upper, last_d, last_i = carry
        best = upper.min(axis=-1)  # [C, S]
        group = _first(upper, best)
        in_group = leaves.reshape(group_rows.shape)[(cloud * s + row) * num_groups + group]
        slot_taken = _first(in_group, best)
        blk = group * width + slot_taken
        pts = coords[cloud * (num_groups * width) + blk].reshape(c, s, 3, block)
        d = _distance_bits(pts[:, :, 0] - qx, pts[:, :, 1] - qy, pts[:, :, 2] - qz)
        index = blk[..., None] * block + lane
        ld, li, b = last_d[..., None], last_i[..., None], best[..., None]
        untaken = (d > ld) | ((d == ld) & (index > li))
        pos = _first(jnp.where(untaken, d, _BIG), best)
        taken = blk * block + pos
        left = (d > b) | ((d == b) & (lane > pos[..., None]))
        new_leaf = jnp.where(left, d, _BIG).min(axis=-1)
        new_upper = jnp.where(slot == slot_taken[..., None], new_leaf[..., None], in_group)
        leaves = leaves.at[cloud, row, group, slot_taken].set(new_leaf)
        upper = upper.at[cloud, row, group].set(new_upper.min(axis=-1))
        return (leaves, upper, best, taken), taken

    start = jnp.full((c, s), -1, jnp.int32)
    _, out = lax.scan(take_one, (leaves, upper, start, start), None, length=k)
    return jnp.moveaxis(out, 0, 2)


@partial(jax.jit, static_argnames=("k",))
def knn_indices(queries: jax.Array, points: jax.Array, k: int) -> jax.Array:
    """Indices of the `k` nearest points of each query, nearest first.

    Args:
      queries: float32 `[B, S, 3]`.
      points: float32 `[B, N, 3]`.
      k: neighbours per query, 1 <= k <= N.
    Returns:
      int32 `[B, S, k]`. Exact: squared distances `dx*dx + dy*dy + dz*dz` in float32, in
      increasing order, equal distances by the lowest point index, so a query that is one of
      the points finds itself first (the lowest index among its duplicates).

    Holds `[B, S, N / 16]` block minima (8 MiB for 16 clouds of 512 queries among 8192
    points), never the `[S, N]` distances.
    """
    if queries.ndim != 3 or queries.shape[-1] != 3 or points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(
            f"knn_indices: queries {queries.shape} and points {points.shape}, "
            "want [B, S, 3] and [B, N, 3]"
        )
    if queries.shape[0] != points.shape[0]:
        raise ValueError(
            f"knn_indices: queries batch {queries.shape[0]} != points batch {points.shape[0]}"
        )
    batch, num_queries, _ = queries.shape
    num_points = points.shape[1]
    if not 1 <= k <= num_points:
        raise ValueError(f"knn_indices: k={k}, want 1 <= k <= N={num_points}")

    block, width, clouds = _config(num_points)
    groups = -(-num_points // (block * width))
    clouds = min(clouds, batch)
    padded_b = -(-batch // clouds) * clouds
    # Indices carry no gradient; stopping it here keeps autodiff out of the loops.
    q = lax.stop_gradient(queries).astype(jnp.float32)
    p = lax.stop_gradient(points).astype(jnp.float32)
    # Padding points sit at +inf, after every real point, so they are never among the k <= N
    # nearest; padding clouds are dropped at the end.
    pad_n = groups * width * block - num_points
    q = jnp.pad(q, ((0, padded_b - batch), (0, 0), (0, 0)))
    p = jnp.pad(p, ((0, padded_b - batch), (0, pad_n), (0, 0)), constant_values=jnp.inf)
    leaves, upper = _block_minima(q, p, block, width)
    blocks = jnp.swapaxes(p.reshape(padded_b, groups * width, block, 3), 2, 3)
    if clouds == padded_b:
        idx = _select(q, blocks, leaves, upper, k, block)
    else:

        def split(x):
            return x.reshape(padded_b // clouds, clouds, *x.shape[1:])

        def one_batch(args):
            return _select(*args, k, block)

        idx = lax.map(one_batch, (split(q), split(blocks), split(leaves), split(upper)))
    return idx.reshape(padded_b, num_queries, k)[:batch]
