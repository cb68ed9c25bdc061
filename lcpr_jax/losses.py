"""Metric-learning losses on tuple descriptors `[B, T, D]` (T order: query, positive, negatives).

All distances are Euclidean on the (already L2-normalised) descriptors. Each loss
returns `(loss, active)`: the scalar mean loss and the fraction of hinge terms
that are still positive (a training-progress signal: it falls towards 0).
"""

from __future__ import annotations

import jax.numpy as jnp

from lcpr_jax.errors import ConfigError

LOSSES = ("triplet", "lazy_triplet", "batch_hard")
_EPS = 1e-12


def safe_distance(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """Euclidean distance over the last axis, with gradient 0 (not NaN) where a == b.

    sqrt has an infinite derivative at 0, and a query equal to its positive (the
    same frame twice, or a collapsed network) would otherwise poison the update.
    """
    sq = jnp.sum(jnp.square(a - b), axis=-1)
    positive = sq > _EPS
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)


def _split(desc: jnp.ndarray):
    if desc.ndim != 3 or desc.shape[1] < 3:
        raise ConfigError(
            f"tuple descriptors of shape {desc.shape}: expected [B, T, D] with T >= 3 "
            "(query, positive, at least one negative)"
        )
    return desc[:, 0], desc[:, 1], desc[:, 2:]


def triplet_loss(desc: jnp.ndarray, margin: float):
    """Mean over tuples and negatives of `[m + d(q, p) - d(q, n_j)]+`.

    Args:
      desc: float32 `[B, T, D]`.
    Returns:
      (loss scalar, fraction of active (tuple, negative) terms).
    """
    q, p, n = _split(desc)
    d_pos = safe_distance(q, p)  # [B]
    d_neg = safe_distance(q[:, None], n)  # [B, T-2]
    hinge = jnp.maximum(margin + d_pos[:, None] - d_neg, 0.0)
    return jnp.mean(hinge), jnp.mean((hinge > 0).astype(jnp.float32))


def lazy_triplet_loss(desc: jnp.ndarray, margin: float):
    """PointNetVLAD's lazy triplet: mean over tuples of `[m + d(q, p) - min_j d(q, n_j)]+`.

    Args:
      desc: float32 `[B, T, D]`.
    Returns:
      (loss scalar, fraction of active tuples).
    """
    q, p, n = _split(desc)
    d_pos = safe_distance(q, p)
    d_neg = jnp.min(safe_distance(q[:, None], n), axis=1)
    hinge = jnp.maximum(margin + d_pos - d_neg, 0.0)
    return jnp.mean(hinge), jnp.mean((hinge > 0).astype(jnp.float32))


def batch_hard_mask(batch_size: int, tuple_size: int) -> jnp.ndarray:
    """bool `[2B, B*T]`: which frames count as negatives of each anchor in `batch_hard_loss`.

    Anchors are every tuple's query (rows 0..B-1) and positive (rows B..2B-1).
    Their negatives are their own tuple's negatives plus every frame of the other
    tuples: the batch carries no positions, so frames of other tuples are assumed
    to be other places (true unless two tuples of a batch sample the same place,
    which random tuples from a route of hundreds of frames rarely do).
    """
    frame_tuple = jnp.repeat(jnp.arange(batch_size), tuple_size)  # [B*T]
    frame_slot = jnp.tile(jnp.arange(tuple_size), batch_size)  # [B*T]
    anchor_tuple = jnp.tile(jnp.arange(batch_size), 2)  # [2B]
    same_tuple = anchor_tuple[:, None] == frame_tuple[None, :]
    return jnp.where(same_tuple, frame_slot[None, :] >= 2, True)


def batch_hard_masks(positions, groups, tuple_size: int, d_pos: float, d_neg: float):
    """bool `[2B, B*T]` (positives, negatives) of each anchor in `batch_hard_loss`, from where
    the batch's frames are.

    Args:
      positions: float `[B*T, 3]` metres, the frames in batch order (tuple by tuple).
      groups: int `[B*T]` mining group of each frame (frames of different groups are in
        different world frames: their positions do not compare, they are other places).
      tuple_size: T.
    A frame is a positive of an anchor when it is in the anchor's group within `d_pos`
    metres of it (the anchor itself excluded, its tuple partner always included); a negative
    when it is in another group or farther than `d_neg`. Frames in between are neither.
    """
    n = positions.shape[0]
    b = n // tuple_size
    anchor_rows = jnp.concatenate([jnp.arange(b) * tuple_size, jnp.arange(b) * tuple_size + 1])
    partner_rows = jnp.concatenate([jnp.arange(b) * tuple_size + 1, jnp.arange(b) * tuple_size])
    sq = jnp.sum(jnp.square(positions[anchor_rows][:, None] - positions[None]), axis=-1)
    same_group = groups[anchor_rows][:, None] == groups[None]
    frames = jnp.arange(n)[None]
    partner = frames == partner_rows[:, None]
    pos = (same_group & (sq <= d_pos * d_pos) & (frames != anchor_rows[:, None])) | partner
    neg = (~same_group | (sq > d_neg * d_neg)) & ~partner
    return pos, neg


def batch_hard_loss(
    desc: jnp.ndarray,
    margin: float,
    positions: jnp.ndarray | None = None,
    groups: jnp.ndarray | None = None,
    d_pos: float = 0.0,
    d_neg: float = 0.0,
    global_margin: float = 0.0,
):
    """Batch-hard triplet: for each anchor (query or positive of a tuple),
    `[m + max over its positives d(anchor, p) - min over its negatives d(anchor, n)]+`.

    With `global_margin` g > 0 each anchor also adds `[g + max over its positives d(anchor,
    p) - min over every anchor's negatives d(a, n)]+` (the second term of a quadruplet
    loss, batch-hard): its positives must be closer than the closest pair of different
    places anywhere in the batch, so that one distance threshold separates revisits from
    other places for every query, which is what max F1 and recall at 100 % precision
    measure. The triplet term alone only orders each anchor's own distances.

    Without `positions` the only positive of a query is its tuple's positive and vice versa,
    and the negatives are `batch_hard_mask`'s. With `positions` (float `[B, T, 3]` metres)
    and `groups` (int `[B, T]`) the batch knows where its frames are: `batch_hard_masks`.

    Args:
      desc: float32 `[B, T, D]`.
    Returns:
      (loss scalar, fraction of active anchors).
    """
    q, p, _ = _split(desc)
    b, t, d = desc.shape
    anchors = jnp.concatenate([q, p], axis=0)  # [2B, D]
    frames = desc.reshape(b * t, d)
    d_all = safe_distance(anchors[:, None], frames[None])  # [2B, B*T]
    if positions is None:
        partners = jnp.concatenate([p, q], axis=0)
        d_pos_term = safe_distance(anchors, partners)  # [2B]
        neg_mask = batch_hard_mask(b, t)
    else:
        pos_mask, neg_mask = batch_hard_masks(
            positions.reshape(b * t, -1), groups.reshape(b * t), t, d_pos, d_neg
        )
        d_pos_term = jnp.max(jnp.where(pos_mask, d_all, -jnp.inf), axis=1)
    d_neg_term = jnp.min(jnp.where(neg_mask, d_all, jnp.inf), axis=1)
    # An anchor whose batch holds no negative (impossible for mined tuples) adds nothing.
    hinge = jnp.maximum(margin + d_pos_term - d_neg_term, 0.0)
    loss = jnp.mean(hinge)
    if global_margin > 0:
        closest_other_place = jnp.min(d_neg_term)
        loss = loss + jnp.mean(jnp.maximum(global_margin + d_pos_term - closest_other_place, 0.0))
    return loss, jnp.mean((hinge > 0).astype(jnp.float32))


def tuple_distances(desc: jnp.ndarray) -> dict:
    """What training is doing, loss-independently: mean descriptor distance of each tuple's
    query to its positive (`pos_dist`) and to its nearest own negative (`neg_dist`).

    Args:
      desc: float32 `[B, T, D]`.
    Returns:
      {"pos_dist", "neg_dist"}: float32 scalars.
    """
    q, p, n = _split(desc)
    return {
        "pos_dist": jnp.mean(safe_distance(q, p)),
        "neg_dist": jnp.mean(jnp.min(safe_distance(q[:, None], n), axis=1)),
    }


def get_loss(name: str):
    """The loss function for `config.train.loss`: `fn(desc [B, T, D], margin) -> (loss, active)`."""
    fns = {
        "triplet": triplet_loss,
        "lazy_triplet": lazy_triplet_loss,
        "batch_hard": batch_hard_loss,
    }
    if name not in fns:
        raise ConfigError(f"train.loss={name!r}: expected one of {list(LOSSES)}")
    return fns[name]
