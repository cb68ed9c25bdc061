"""Descriptors of every frame of a cached sequence, by one jitted forward of fixed batch shape."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from lcpr_jax.data.cache import SequenceCache
from lcpr_jax.data.preprocess import model_inputs
from lcpr_jax.data.range_cache import lidar_extras, supplied_extras
from lcpr_jax.errors import DataError
from lcpr_jax.models.inputs import check_inputs, check_lidar_only


def make_forward(apply_fn_or_model, method: str | None = None) -> Callable:
    """A jitted `(variables, images, points, **extra) -> descriptors` (array or dict of
    arrays); extra: `range_images` when data.range_image asks (`range_cache.lidar_extras`).

    Accepts a Flax module (its `apply` with `train=False`, optionally `method`) or a
    function already of that form.
    """
    if _is_module(apply_fn_or_model):
        module = apply_fn_or_model
        kwargs = {"method": method} if method else {}

        def forward(variables, images, points, **extra):
            return module.apply(variables, images, points, train=False, **kwargs, **extra)

    else:
        if method:
            raise ValueError("embed: `method` needs a Flax module, not an apply function")
        forward = apply_fn_or_model
    return jax.jit(forward)


def descriptor_apply(model, descriptor_of: tuple[str, ...] = ()) -> Callable:
    """`(variables, images, points, **extra) -> [B, D]`, not jitted: the network's global
    descriptor, or with `descriptor_of` (eval.branches) that of those branches alone
    (`descriptor_of_branches`), as training's validation and the evaluation both score it."""

    def apply(variables, images, points, **extra):
        if descriptor_of:
            return model.apply(
                variables, images, points, descriptor_of, train=False,
                method="descriptor_of_branches", **extra,
            )  # fmt: skip
        return model.apply(variables, images, points, train=False, **extra)

    return apply


class BranchParallelForward:
    """`make_forward(model)`'s function, with the forward's independent parts run at the same
    time on two threads (JAX releases the GIL while a jitted call runs).

    For LCPRNet with all three branches: XLA's CPU runtime ran one forward's ops almost one
    after the other, so at batch 1 the second core idled through the point part's FPS and
    kNN loops. Here a worker thread runs the image part while the caller runs the point
    part; then the worker runs the image-to-points interaction block and the point
    NeXtVLAD while the caller runs the points-to-image block; the caller ends with IRFFN,
    the fusion NeXtVLAD and the global descriptor. Descriptors equal make_forward's (the
    same ops; 0.0 difference at paper size). Eval mode only (the loop detector's case).
    """

    def __init__(self, model):
        from concurrent.futures import ThreadPoolExecutor

        def jit_method(name, *static):
            def run(m, *args):
                return getattr(m, name)(*args, *static, False)

            return jax.jit(lambda v, *args: model.apply(v, *args, method=run))

        def tail(m, image_seq, point_seq, image_raw, point_raw):
            raw = {**image_raw, **point_raw}
            raw["fusion"] = m.fusion_tail_part(image_seq, point_seq, False)
            return m.global_descriptor(raw)

        def image_once(v, first, copies):
            # Eval mode: every row's image part is its own (BatchNorm's running statistics),
            # so one row's tokens broadcast are the repeated rows' tokens.
            out = model.apply(v, first, method=lambda m, x: m.image_part(x, False))
            return jax.tree.map(lambda a: jnp.broadcast_to(a, (copies, *a.shape[1:])), out)

        self._interaction = bool(model.interaction)
        self._image = jit_method("image_part")
        self._image_once = jax.jit(image_once, static_argnums=2)
        self._points = jit_method("point_sequence_part")
        self._point_raw = jit_method("point_raw_part")
        self._image_to_points = jit_method("interaction_part", "image_to_points")
        self._points_to_image = jit_method("interaction_part", "points_to_image")
        self._tail = jax.jit(lambda v, *parts: model.apply(v, *parts, method=tail))
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="branch_parallel")

    @staticmethod
    def applies_to(model) -> bool:
        """Whether `model` has these parts, all three branches and one turn of the cloud."""
        names = ("image_part", "point_sequence_part", "interaction_part", "fusion_tail_part")
        parts = all(hasattr(model, n) for n in names) and hasattr(model, "interaction")
        # Its parts describe one turn of the cloud; point_turns > 1 takes the plain forward.
        one_turn = getattr(model, "point_turns", 1) == 1
        return (
            parts
            and one_turn
            and set(getattr(model, "branches", ())) == {"image", "points", "fusion"}
        )

    def _run(self, fn, *args):
        """`fn(*args)` on the worker thread, waited for there: a future of its result."""
        return self._pool.submit(lambda: jax.block_until_ready(fn(*args)))

    def __call__(self, variables, images, points, one_image: bool = False, **extra):
        """one_image: the rows of `images` are one image repeated (the loop detector's point
        draws), so the image part runs on the first row only."""
        if extra:
            raise ValueError(f"{type(self).__name__}: no extra inputs, got {sorted(extra)}")
        if one_image and len(images) > 1:
            image = self._run(self._image_once, variables, images[:1], len(images))
        else:
            image = self._run(self._image, variables, images)
        point_tokens, point_seq = self._points(variables, points)
        return self._tail(variables, *self._interact(variables, image, point_tokens, point_seq))

    def _interact(self, variables, image, point_tokens, point_seq):
        """(image sequence, point sequence, image raw, point raw) for the fusion tail."""
        run = self._run
        image_tokens, image_raw = image.result()
        if self._interaction:
            side = run(
                lambda: (
                    self._image_to_points(variables, image_tokens, point_seq),
                    self._point_raw(variables, point_tokens),
                )
            )
            new_points = self._points_to_image(variables, point_seq, image_tokens)
            new_image, point_raw = side.result()
        else:
            new_image, new_points = image_tokens, point_seq
            point_raw = self._point_raw(variables, point_tokens)
        return new_image, new_points, image_raw, point_raw


def _is_module(obj) -> bool:
    return hasattr(obj, "apply") and hasattr(obj, "init")


def _check_cache(cache: SequenceCache, data_config) -> None:
    want_hw = tuple(data_config.image_size)
    # A LiDAR-only cache has no images to compare (image_size is then not used).
    got_hw = want_hw if cache.lidar_only else tuple(cache.images.shape[1:3])
    if got_hw != want_hw or cache.points.shape[1] != data_config.num_points:
        raise DataError(
            f"cache {cache.path}: images {got_hw} and {cache.points.shape[1]} points per scan, "
            f"expected {want_hw} and {data_config.num_points} from data.image_size/num_points"
        )


def embed_sequence(
    apply_fn_or_model,
    variables,
    cache: SequenceCache,
    data_config,
    batch_size: int = 16,
    progress: bool = True,
    method: str | None = None,
    forward: Callable | None = None,
    distribute: bool = True,
):
    """Descriptors of every frame of `cache`, in frame order.

    Frames go through `preprocess.model_inputs` (the training inputs) in batches of
    `batch_size`; the last batch is padded by repeating its last frame, so the
    forward compiles once.

    Args:
      apply_fn_or_model: a Flax module or `fn(variables, images, points)`.
      variables: the model variables.
      cache: the sequence (uint8 images `[N, H, W, 3]`, points `[N, P, 3]` metres).
      data_config: supplies image_size, num_points, point_scale.
      method: e.g. "branch_descriptors" (then a dict of arrays is returned).
      forward: an already jitted forward from `make_forward` (reuses its compilation).
      distribute: in a multi-process run (`jax.process_count() > 1`), each process embeds
        a contiguous share of the frames and all receive every descriptor (an all-gather);
        every process must call this with the same arguments. `variables` must then be
        local arrays (e.g. `lcpr_jax.multihost.local_copy`).
    Returns:
      float32 `[N, D]`, or {name: float32 `[N, D_name]`} when the forward returns a dict.
    """
    _check_cache(cache, data_config)
    if _is_module(apply_fn_or_model):  # the model says whether it reads the data's extras
        check_inputs(apply_fn_or_model, supplied_extras(data_config))
        if cache.lidar_only:
            check_lidar_only(apply_fn_or_model, cache.name)
    if forward is None:
        forward = make_forward(apply_fn_or_model, method)
    n = len(cache)
    if n == 0:
        raise DataError(f"cache {cache.path}: no frames to embed")
    if distribute and jax.process_count() > 1:
        return _embed_shared(cache, data_config, batch_size, progress, forward, variables)
    return _embed_rows(cache, 0, n, data_config, batch_size, progress, forward, variables)


def _embed_shared(cache, data_config, batch_size, progress, forward, variables):
    """This process's share of the frames, then an all-gather of every process's share."""
    from jax.experimental import multihost_utils

    from lcpr_jax.multihost import process_rows

    count = jax.process_count()
    per = -(-len(cache) // count)  # every process's share, padded to this for the gather
    start, stop = process_rows(len(cache))
    # A process without frames (fewer frames than processes) still joins the all-gather.
    lo = start if stop > start else 0
    mine = _embed_rows(
        cache, lo, max(stop, lo + 1), data_config, batch_size, progress, forward, variables
    )

    def padded(a):
        a = a[: stop - start]
        return np.concatenate([a, np.zeros((per - len(a),) + a.shape[1:], a.dtype)])

    gathered = multihost_utils.process_allgather(jax.tree_util.tree_map(padded, mine))
    # [processes, per, D] in process order -> [N, D]
    return jax.tree_util.tree_map(
        lambda g: np.asarray(g).reshape((count * per,) + g.shape[2:])[: len(cache)], gathered
    )


def _embed_rows(cache, first, last, data_config, batch_size, progress, forward, variables):
    """Descriptors of frames `[first, last)` in batches of `batch_size` (last one padded)."""
    n = last
    chunks = []
    starts = range(first, n, batch_size)
    if progress and jax.process_index() == 0:
        from tqdm import tqdm

        starts = tqdm(starts, desc=f"embed {cache.name}", unit="batch", leave=False)
    for start in starts:
        stop = min(start + batch_size, n)
        rows = None if cache.lidar_only else cache.images[start:stop]
        images, points = model_inputs(rows, cache.points[start:stop], data_config.point_scale)
        extra = lidar_extras(cache, slice(start, stop), data_config)
        pad = batch_size - (stop - start)
        if pad:
            images, points, extra = jax.tree_util.tree_map(
                lambda a, pad=pad: np.concatenate([a, np.repeat(a[-1:], pad, axis=0)]),
                (images, points, extra),
            )
        out = forward(variables, images, points, **extra)
        chunks.append(jax.tree_util.tree_map(lambda a, m=stop - start: np.asarray(a)[:m], out))
    return jax.tree_util.tree_map(
        lambda *parts: np.concatenate(parts).astype(np.float32, copy=False), *chunks
    )
