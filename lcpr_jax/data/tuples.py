"""Training tuples (query, positive, negatives) mined from positions, and the batch iterator.

Mining rule (DESIGN.md section 2), per query frame q:
- positives: frames within `d_pos` metres of q, except q itself and frames of q's own
  sequence less than `time_exclusion_s` from q (those are the same pass, not a revisit).
  When q has no such revisit positive and `data.neighbour_positives` is true (default),
  its positives are the frames within `d_pos` that the time window excluded, so a
  sequence without revisits still trains; otherwise q is skipped.
- negatives: frames farther than `d_neg` metres from q.
- queries without a positive or with fewer than `num_negatives` negatives are skipped.
Positions of different sequences are only compared when `data.shared_world_frame` is true
(NCLT sessions, synthetic towns driven twice), or, for some of them, when `data.frame_groups`
lists them together (the summer and winter sessions of one synthetic town among other
towns); otherwise each sequence is mined on its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from lcpr_jax.data.augment import (
    augment_image,
    augment_points,
    check_augment_settings,
    drop_and_jitter_points,
)
from lcpr_jax.data.cache import SequenceCache
from lcpr_jax.data.mining import MinedTuples
from lcpr_jax.data.prefetch import Prefetcher
from lcpr_jax.data.preprocess import model_inputs
from lcpr_jax.data.range_cache import lidar_extras, range_image_params
from lcpr_jax.errors import ConfigError, DataError


@dataclass
class TupleIndex:
    """Mined tuples over frames numbered globally (cache k's frames follow cache k-1's).

    Negatives are not listed (on long sessions most pairs are negatives); they are drawn
    from the query's group and checked against `d_neg` when a batch is made.
    """

    queries: np.ndarray  # int64 [Q] global frame ids
    positives: list  # Q sorted int64 arrays of global ids
    group_start: np.ndarray  # int64 [Q] first global id of the query's mining group
    group_stop: np.ndarray  # int64 [Q] one past its last id
    num_far: np.ndarray  # int64 [Q] frames of the group farther than d_neg
    positions: np.ndarray  # float64 [N, 3] all frames
    d_neg: float

    def negatives(self, k: int) -> np.ndarray:
        """All negatives of query number k (tests; batches sample without listing)."""
        start, stop = int(self.group_start[k]), int(self.group_stop[k])
        return start + np.flatnonzero(self._far(self.queries[k], np.arange(start, stop)))

    def _far(self, q: int, ids: np.ndarray) -> np.ndarray:
        diff = self.positions[ids] - self.positions[q]
        return np.einsum("ij,ij->i", diff, diff) > self.d_neg * self.d_neg

    def sample_negatives(self, rng: np.random.Generator, k: int, n: int) -> np.ndarray:
        """n distinct negatives of query number k, uniformly."""
        if n == 0:
            return np.zeros(0, np.int64)
        start, stop = int(self.group_start[k]), int(self.group_stop[k])
        q = int(self.queries[k])
        if self.num_far[k] <= 4 * n or 2 * self.num_far[k] < stop - start:
            negatives = self.negatives(k)
            # (replace only if rounding at exactly d_neg left fewer than the tree counted)
            return rng.choice(negatives, n, replace=len(negatives) < n)
        # Most of the group is far: rejection sampling needs few draws.
        chosen: list[int] = []
        while len(chosen) < n:
            cand = rng.integers(start, stop, size=2 * n)
            for c in cand[self._far(q, cand)].tolist():
                if c not in chosen:
                    chosen.append(c)
                    if len(chosen) == n:
                        break
        return np.array(chosen, np.int64)


def mine_tuples(
    positions: list,
    timestamps: list,
    d_pos: float,
    d_neg: float,
    time_exclusion_s: float,
    num_negatives: int,
    neighbour_positives: bool = True,
    shared_world_frame: bool = False,
    world_groups=None,
) -> TupleIndex:
    """Positives and negative counts of every frame from per-sequence `positions [N_k, 3]`
    and `timestamps [N_k]` (see the module docstring for the rule). `world_groups`: one
    number per sequence, consecutive sequences of equal number share a world frame (default:
    all one when `shared_world_frame`, else each its own)."""
    sizes = [len(p) for p in positions]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    seq_of = np.repeat(np.arange(len(sizes)), sizes)
    all_pos = np.concatenate([np.asarray(p, np.float64).reshape(-1, 3) for p in positions])
    all_t = np.concatenate([np.asarray(t, np.float64) for t in timestamps])
    if world_groups is None:
        world_groups = [0] * len(sizes) if shared_world_frame else list(range(len(sizes)))
    groups = []
    for k, g in enumerate(world_groups):
        if k and g == world_groups[k - 1]:
            groups[-1] = (groups[-1][0], int(offsets[k + 1]))
        else:
            groups.append((int(offsets[k]), int(offsets[k + 1])))
    queries, positives, starts, stops, num_far = [], [], [], [], []
    for start, stop in groups:
        if stop - start < 2:
            continue
        tree = cKDTree(all_pos[start:stop])
        within_pos = tree.query_ball_point(all_pos[start:stop], d_pos)
        num_near = tree.query_ball_point(all_pos[start:stop], d_neg, return_length=True)
        for local, cand in enumerate(within_pos):
            q = start + local
            cand = np.asarray(cand, np.int64) + start
            cand = cand[cand != q]
            same = seq_of[cand] == seq_of[q]
            revisit = cand[~same | (np.abs(all_t[cand] - all_t[q]) >= time_exclusion_s)]
            pos = revisit if len(revisit) or not neighbour_positives else cand
            far = (stop - start) - int(num_near[local])
            if len(pos) == 0 or far < num_negatives:
                continue
            queries.append(q)
            positives.append(np.sort(pos))
            starts.append(start)
            stops.append(stop)
            num_far.append(far)
    as_ids = lambda x: np.array(x, np.int64)
    return TupleIndex(
        as_ids(queries),
        positives,
        as_ids(starts),
        as_ids(stops),
        as_ids(num_far),
        all_pos,
        float(d_neg),
    )


def sequence_world_groups(names, data_config) -> list[int]:
    """One mining group number per sequence of `names`: 0 for all when
    `data.shared_world_frame`; otherwise sequences listed together in `data.frame_groups`
    (tuples of names) share their first one's number, the rest have their own. A group's
    sequences must follow each other in `names` (DataError naming them otherwise)."""
    names = [str(n) for n in names]
    if bool(data_config.get("shared_world_frame", False)):
        return [0] * len(names)
    out = list(range(len(names)))
    for group in data_config.get("frame_groups", ()) or ():
        members = [i for i, n in enumerate(names) if n in {str(g) for g in group}]
        if not members:
            continue
        if members != list(range(members[0], members[0] + len(members))):
            raise DataError(
                f"data.frame_groups {tuple(group)}: these sequences are not consecutive in "
                f"{names}, expected a group's sequences one after another"
            )
        for i in members:
            out[i] = members[0]
    return out


def check_batch_settings(data_config) -> None:
    """ConfigError naming the value when a `data` setting `TupleBatches` reads makes no
    sense: the radii (`d_pos` <= `d_neg`), the time exclusion, the negatives a tuple, the
    point scale, the prefetch depth and the augmentation ranges. Needs no data, so training
    runs it before generating any (train/preflight.py)."""
    d_pos, d_neg = float(data_config.d_pos), float(data_config.d_neg)
    if not d_pos > 0:
        raise ConfigError(f"data.d_pos={d_pos}: expected a positive radius in metres")
    if not d_neg >= d_pos:
        raise ConfigError(
            f"data.d_neg={d_neg}: expected at least data.d_pos={d_pos} (a negative lies "
            "farther from the query than any positive)"
        )
    exclusion = float(data_config.time_exclusion_s)
    if not exclusion >= 0:
        raise ConfigError(f"data.time_exclusion_s={exclusion}: expected 0 (off) or more seconds")
    negatives = data_config.num_negatives
    if int(negatives) != negatives or int(negatives) < 1:
        raise ConfigError(f"data.num_negatives={negatives}: expected a whole number, 1 or more")
    scale = float(data_config.point_scale)
    if not scale > 0:
        raise ConfigError(f"data.point_scale={scale}: expected a positive number of metres")
    if int(data_config.prefetch) < 0:
        raise ConfigError(f"data.prefetch={data_config.prefetch}: expected 0 (off) or more batches")
    check_augment_settings(data_config)


class TupleBatches:
    """Batches of training tuples from opened caches.

    Each batch is {"images": float32 [B, T, H, W, 3] standardised (no "images" key when the
    caches are LiDAR-only), "points": float32 [B, T, P, 3] divided by data.point_scale,
    "positions" float32 [B, T, 3] metres (relative to the first training frame), "groups"
    int32 [B, T] mining group of each frame, and "range_images" float32 [B, T, H', W'] when
    data.range_image asks}, T = 2 + data.num_negatives in the order
    query, positive, negatives. Batch b of epoch e depends only on (seed, e, b), so
    `restore(state())` resumes mid-epoch exactly, with or without prefetching. After
    `set_mined` (hard mining) batches draw from the mined pool, which `state()` carries.
    An epoch is a shuffled pass over the queries; the last partial batch is dropped.
    """

    def __init__(
        self,
        caches: list[SequenceCache],
        data_config,
        batch_size: int,
        seed: int,
        shuffle: bool = True,
    ):
        if not caches:
            raise DataError("TupleBatches: no cache given, expected at least one sequence")
        shapes = {
            (None if c.lidar_only else c.images.shape[1:], c.points.shape[1:]) for c in caches
        }
        if len({s[0] is None for s in shapes}) > 1:
            raise DataError(
                f"caches {[str(c.path) for c in caches]}: some are LiDAR-only and some have "
                "images, expected all one or the other (set data.lidar_only to train on points)"
            )
        if len(shapes) != 1:
            raise DataError(
                f"caches {[str(c.path) for c in caches]}: different input sizes {shapes}, "
                "expected one image size and point count"
            )
        check_batch_settings(data_config)
        self.caches = caches
        self.batch_size = int(batch_size)
        self.seed = int(seed)
        self.shuffle = shuffle
        self.num_negatives = int(data_config.num_negatives)
        self.tuple_size = 2 + self.num_negatives
        self.point_scale = float(data_config.point_scale)
        self.augment = bool(data_config.augment)
        self.yaw_deg = float(data_config.augment_yaw_deg)
        self.translation_m = float(data_config.augment_translation_m)
        self.image_augment = {
            "crop": float(data_config.get("augment_crop", 0.0)),
            "colour_jitter": float(data_config.augment_color_jitter),
            "gamma": float(data_config.get("augment_gamma", 0.0)),
            "hue": float(data_config.get("augment_hue", 0.0)),
            "blur": float(data_config.get("augment_blur", 0.0)),
            "noise": float(data_config.get("augment_noise", 0.0)),
        }
        self.point_dropout = float(data_config.get("augment_point_dropout", 0.0))
        self.point_jitter_m = float(data_config.get("augment_point_jitter", 0.0))
        self.prefetch = int(data_config.prefetch)
        self.with_range_images = range_image_params(data_config) is not None
        if self.with_range_images:
            for c in caches:
                lidar_extras(c, slice(0, 0), data_config)  # DataError now if one lacks them
        world_groups = sequence_world_groups([c.name for c in caches], data_config)
        self.index = mine_tuples(
            [c.positions for c in caches],
            [c.timestamps for c in caches],
            float(data_config.d_pos),
            float(data_config.d_neg),
            float(data_config.time_exclusion_s),
            self.num_negatives,
            neighbour_positives=bool(data_config.get("neighbour_positives", True)),
            world_groups=world_groups,
        )
        sizes = [len(c) for c in caches]
        self._offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        # Mining group of every frame: positions of different groups do not compare.
        self.frame_groups = np.repeat(world_groups, sizes).astype(np.int32)
        # Hard mining (lcpr_jax.data.mining): None until the first refresh (random tuples).
        self.random_fraction = float(data_config.get("random_negative_fraction", 0.25))
        self._mined: MinedTuples | None = None
        if len(self) == 0:
            raise DataError(
                f"sequences {[c.name for c in caches]}: only {len(self.index.queries)} queries "
                f"have a positive within d_pos={data_config.d_pos} m and {self.num_negatives} "
                f"negatives beyond d_neg={data_config.d_neg} m, expected at least batch size "
                f"{self.batch_size}"
            )
        self._epoch = 0
        self._batch = 0

    def __len__(self) -> int:
        return len(self.index.queries) // self.batch_size

    @property
    def epoch(self) -> int:
        return self._epoch

    @property
    def mined(self) -> MinedTuples | None:
        return self._mined

    def set_mined(self, mined: MinedTuples | None) -> None:
        """Draws the following batches' negatives (and positives) from `mined`; None: random.

        Call it between iterations (no `iterate_epoch` generator alive): batches already
        made ahead by a prefetcher would otherwise have used the old pool.
        """
        if mined is not None and len(mined.negatives) != len(self.index.queries):
            raise DataError(
                f"mined tuples for {len(mined.negatives)} queries, these caches give "
                f"{len(self.index.queries)}"
            )
        self._mined = mined

    def state(self) -> dict:
        """Where the consumer is: {"epoch", "batch" (next batch of that epoch), ...}, and the
        mined pool in force (so a resumed run draws the same tuples)."""
        out = {
            "epoch": self._epoch,
            "batch": self._batch,
            "seed": self.seed,
            "batches_per_epoch": len(self),
        }
        if self._mined is not None:
            out["mined"] = self._mined.to_json()
        return out

    def restore(self, state: dict) -> None:
        """Continues where `state()` was taken: the next batch is the one that would have come
        next, given the same caches and seed (the seed stays this object's own: processes of a
        multi-host run restore one saved state with their own seeds)."""
        if int(state.get("batches_per_epoch", len(self))) != len(self):
            raise DataError(
                f"batch iterator state {state}: made for {state['batches_per_epoch']} batches "
                f"an epoch, these caches give {len(self)}"
            )
        self._epoch, self._batch = int(state["epoch"]), int(state["batch"])
        self.set_mined(MinedTuples.from_json(state["mined"]) if state.get("mined") else None)

    def _order(self, epoch: int) -> np.ndarray:
        n = len(self.index.queries)
        if not self.shuffle:
            return np.arange(n)
        return np.random.default_rng([self.seed, epoch]).permutation(n)

    def tuple_ids(self, epoch: int, batch: int) -> tuple[np.ndarray, np.random.Generator]:
        """Global frame ids `[B, T]` of batch `batch` of `epoch`, and the rng that goes on
        to draw its augmentation."""
        rng = np.random.default_rng([self.seed, epoch, batch, 1])
        picks = self._order(epoch)[batch * self.batch_size : (batch + 1) * self.batch_size]
        ids = np.empty((len(picks), self.tuple_size), np.int64)
        idx, mined = self.index, self._mined
        for row, k in enumerate(picks):
            ids[row, 0] = idx.queries[k]
            if mined is None:
                ids[row, 1] = rng.choice(idx.positives[k])
                ids[row, 2:] = idx.sample_negatives(rng, k, self.num_negatives)
            else:
                ids[row, 1:] = self._mined_tuple(rng, k, mined)
        return ids, rng

    def _mined_tuple(self, rng: np.random.Generator, k: int, mined: MinedTuples) -> np.ndarray:
        """Positive and negatives of query number k from the mined pool: each negative slot is
        a random negative with probability `data.random_negative_fraction`, otherwise one
        of the query's hardest (distinct, drawn uniformly from its pool)."""
        n = self.num_negatives
        positive = mined.positives[k] if mined.positives is not None else -1
        if positive < 0:
            positive = rng.choice(self.index.positives[k])
        pool = mined.negatives[k][mined.negatives[k] >= 0]
        num_hard = min(int((rng.random(n) >= self.random_fraction).sum()), len(pool))
        hard = rng.choice(pool, num_hard, replace=False)
        # n distinct random negatives, so n - num_hard remain after dropping the hard ones.
        rand = self.index.sample_negatives(rng, k, n)
        rand = rand[~np.isin(rand, hard)][: n - num_hard]
        return np.concatenate([[positive], hard, rand]).astype(np.int64)

    def _locate(self, gid: int):
        k = int(np.searchsorted(self._offsets, gid, side="right") - 1)
        return self.caches[k], gid - int(self._offsets[k])

    def _frame(self, gid: int):
        cache, local = self._locate(gid)
        return None if cache.lidar_only else cache.images[local], cache.points[local]

    def _range_image(self, gid: int) -> np.ndarray:
        cache, local = self._locate(gid)
        return np.asarray(cache.range_images[local], np.float32)  # present: checked in __init__

    def make_batch(self, epoch: int, batch: int) -> dict:
        ids, rng = self.tuple_ids(epoch, batch)
        first_img, first_pts = self._frame(int(ids[0, 0]))
        images = None if first_img is None else np.empty((*ids.shape, *first_img.shape), np.float32)
        points = np.empty((*ids.shape, *first_pts.shape), np.float32)
        for pos, gid in np.ndenumerate(ids):
            img, pts = self._frame(int(gid))
            if self.augment:
                if img is not None:
                    img = augment_image(img, rng, self.image_augment)
                pts = augment_points(pts, rng, self.yaw_deg, self.translation_m)
                if self.point_dropout > 0 or self.point_jitter_m > 0:
                    pts = drop_and_jitter_points(pts, rng, self.point_dropout, self.point_jitter_m)
            if img is not None:
                images[pos] = img
            points[pos] = pts
        images, points = model_inputs(images, points, self.point_scale)
        # Where the frames are (metres, relative to the first training frame, so float32
        # keeps millimetres on UTM-sized coordinates, and every process of a multi-host run,
        # whose batch_hard gathers all batches, uses one origin) and their mining groups.
        where = self.index.positions[ids] - self.index.positions[0]
        batch = {
            "points": points,
            "positions": where.astype(np.float32),
            "groups": self.frame_groups[ids],
        }
        if images is not None:  # None: LiDAR-only caches
            batch["images"] = images
        if self.with_range_images:
            # Not augmented: OverlapTransformer's descriptor does not change under a yaw
            # turn by whole columns, and a translation has no range-image equivalent.
            batch["range_images"] = np.stack(
                [self._range_image(int(gid)) for gid in ids.ravel()]
            ).reshape(ids.shape + self.caches[0].range_images.shape[1:])
        return batch

    def iterate_epoch(self):
        """Yields the rest of the current epoch's batches, then moves to the next epoch."""
        epoch, start = self._epoch, self._batch
        if self.prefetch <= 0:
            for b in range(start, len(self)):
                batch = self.make_batch(epoch, b)
                self._batch = b + 1
                yield batch
        else:
            fetcher = Prefetcher(
                lambda b: self.make_batch(epoch, b), range(start, len(self)), self.prefetch
            )
            try:
                for b, batch in fetcher:
                    self._batch = b + 1
                    yield batch
            finally:
                fetcher.close()
        self._epoch, self._batch = epoch + 1, 0

    def __iter__(self):
        return self.iterate_epoch()
