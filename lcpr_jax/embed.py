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

        self._interaction = bool(model.interaction)
        self._image = jit_method("image_part")
        self._points = jit_method("point_sequence_part")
        self._point_raw = jit_method("point_raw_part")
        self._image_to_points = jit_method("interaction_part", "image_to_points")
        self._points_to_image = jit_method("interaction_part", "points_to_image")
        self._tail = jax.jit(lambda v, *parts: model.apply(v, *parts, method=tail))
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="branch_parallel")

    @staticmethod
    def applies_to(model) -> bool:
        """Whether `model` has these parts and all three branches."""
        names = ("image_part", "point_sequence_part", "interaction_part", "fusion_tail_part")
        parts = all(hasattr(model, n) for n in names) and hasattr(model, "interaction")
        return parts and set(getattr(model, "branches", ())) == {"image", "points", "fusion"}

    def _run(self, fn, *args):
        """`fn(*args)` on the worker thread, waited for there: a future of its result."""
        return self._pool.submit(lambda: jax.block_until_ready(fn(*args)))

    def __call__(self, variables, images, points, **extra):
        if extra:
            raise ValueError(f"{type(self).__name__}: no extra inputs, got {sorted(extra)}")
        image = self._run(self._image, variables, images)
        point_tokens, point_seq = self._points(variables, points)
        return self._finish(variables, image, point_tokens, point_seq)

    def _finish(self, variables, image, point_tokens, point_seq):
        """The interaction blocks and the fusion tail, once the point part is dispatched and
        the image part is running (`image`: its future)."""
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


class SplitPointForward(BranchParallelForward):
    """BranchParallelForward whose point part also runs on both threads.

    At paper size, batch 1, the point part (FPS + kNN, the two grouping stages, the point
    encoder) was ~32 ms of a ~62 ms one-core forward and the image part beside it ~9, so
    one thread worked alone for most of the frame. Here the caller starts with FPS + kNN of
    both stages, the per-point MLPs and stage 0's first product while the worker runs the
    image part; then each grouping stage's centres, and each point-encoder layer's tokens,
    are split between the two threads (rows are independent given the stage's projected
    points, or the layer's keys and values, which both threads compute). The same
    functions as the module's eval mode (`point_embed.stage_rows`,
    `transformer.encoder_layer_rows`): descriptors equal `make_forward`'s up to rounding.

    share: the caller's fraction of the first stage's centres (it reaches that stage before
    the worker finishes the image part); later splits are halves. The folded point weights
    are computed once per `variables` object (the loop detector passes the same one).
    """

    def __init__(
        self,
        model,
        share: float = 0.75,
        tail_share: float = 0.6,
        split_encoder: bool = True,
        split_tail: bool = True,
    ):
        from lcpr_jax.models import fusion_stage, netvlad, transformer
        from lcpr_jax.models import point_embed as pe

        super().__init__(model)
        self._share, self._tail_share = float(share), float(tail_share)
        self._split_encoder, self._split_tail = bool(split_encoder), bool(split_tail)
        stages = list(zip(model.num_centres, strict=True))
        k, start = model.num_neighbours, model.fps_start_index
        heads, ratio, depth = model.num_heads, model.mlp_ratio, model.depth
        self._num_centres = tuple(model.num_centres)
        self._depth = depth

        def geometry(points):
            out, xyz = [], points
            for (num,) in stages:
                cidx, centres, nbr = pe.stage_geometry(xyz, num, k, start)
                out.append((cidx, centres, nbr))
                xyz = centres
            return out

        def project(folded_stage, xyz, parts, mlp):
            f = pe.point_features(xyz, mlp) if mlp is not None else jnp.concatenate(parts, 1)
            return pe.stage_projection(xyz, f, folded_stage)

        def rows(projected, nbr, cidx, folded_stage, lo, hi, centres=None, pos=None):
            f = pe.stage_rows(projected, nbr[:, lo:hi], cidx[:, lo:hi], folded_stage)
            return f if pos is None else pe.add_position(f, centres[:, lo:hi], pos)

        def layer(params, parts, lo, hi, last):
            x = jnp.concatenate(parts, axis=1)
            out = transformer.encoder_layer_rows(params[f"layer{last[0]}"], x, lo, hi, heads, ratio)
            return transformer.final_norm(params, out) if last[1] else out

        def sequence(parts, centres):
            tokens = jnp.concatenate(parts, axis=1)
            order = pe.azimuth_order(centres)
            return tokens, jnp.take_along_axis(tokens, order[..., None], axis=1)

        self._fold = jax.jit(pe.folded_point_embed)
        self._geometry = jax.jit(geometry)
        self._project = jax.jit(project)
        self._rows = jax.jit(rows, static_argnames=("lo", "hi"))
        self._layer = jax.jit(layer, static_argnames=("lo", "hi", "last"))
        self._sequence = jax.jit(sequence)
        self._folded = None  # (variables, folded point weights)

        vlad = (model.vlad_expansion, model.vlad_groups, model.vlad_clusters)
        irffn = model.fusion_stage == "irffn"
        branches, output_dim = tuple(model.branches), model.vlad_output_dim

        def tail_rows(params, stats, image_seq, point_seq, lo, hi):
            fused = jnp.concatenate([image_seq, point_seq], axis=1)
            if irffn:
                rows = fusion_stage.irffn_rows(params["fusion"], stats["fusion"], fused, lo, hi)
            else:
                rows = fused[:, lo:hi]
            return netvlad.nextvlad_token_sums(
                params["fusion_vlad"], stats["fusion_vlad"], rows, *vlad
            )

        def tail_finish(params, stats, sums, raw):
            weighted = sums[0][0] + sums[1][0]
            assigned = sums[0][1] + sums[1][1]
            raw = dict(raw)
            vp, vs = params["fusion_vlad"], stats["fusion_vlad"]
            raw["fusion"] = netvlad.nextvlad_from_sums(vp, vs, weighted, assigned, output_dim)
            return netvlad.l2_normalize(jnp.concatenate([raw[b] for b in branches], axis=-1))

        self._tail_rows = jax.jit(tail_rows, static_argnames=("lo", "hi"))
        self._tail_finish = jax.jit(tail_finish)

    @staticmethod
    def applies_to(model) -> bool:
        """BranchParallelForward's models whose point part is LCPRNet's PointEmbed and
        TransformerEncoder."""
        fields = ("num_centres", "num_neighbours", "fps_start_index", "depth", "num_heads")
        if not all(hasattr(model, f) for f in fields + ("vlad_groups", "fusion_stage")):
            return False
        return BranchParallelForward.applies_to(model) and model.fusion_stage in ("irffn", "concat")

    def _point_weights(self, variables):
        if self._folded is None or self._folded[0] is not variables:
            pe_params = variables["params"]["point_embed"]
            pe_stats = variables["batch_stats"]["point_embed"]
            self._folded = (variables, self._fold(pe_params, pe_stats))
        return self._folded[1]

    def __call__(self, variables, images, points, **extra):
        if extra:
            raise ValueError(f"{type(self).__name__}: no extra inputs, got {sorted(extra)}")
        folded = self._point_weights(variables)
        encoder = variables["params"]["point_encoder"]
        image = self._run(self._image, variables, images)
        geometry = self._geometry(points)
        xyz, parts, mlp = points, None, folded["mlp"]
        for s, (cidx, centres, nbr) in enumerate(geometry):
            stage = folded["stages"][s]
            projected = self._project(stage, xyz, parts, mlp)
            num = self._num_centres[s]
            cut = max(1, min(num - 1, round(num * (self._share if s == 0 else 0.5))))
            last = s == len(geometry) - 1
            pos = (centres, folded["pos"]) if last else (None, None)
            other = self._run(
                lambda p=projected, n=nbr, c=cidx, st=stage, lo=cut, hi=num, q=pos: self._rows(
                    p, n, c, st, lo=lo, hi=hi, centres=q[0], pos=q[1]
                )
            )
            mine = self._rows(projected, nbr, cidx, stage, lo=0, hi=cut, centres=pos[0], pos=pos[1])
            parts, xyz, mlp = (jax.block_until_ready(mine), other.result()), centres, None
        tokens = parts[0].shape[1] + parts[1].shape[1]
        cut = tokens // 2
        for i in range(self._depth):
            last = (i, i == self._depth - 1)
            if not self._split_encoder:  # the caller alone (its intra-op threads only)
                parts = (self._layer(encoder, parts, lo=0, hi=tokens, last=last),)
                continue
            other = self._run(
                lambda x=parts, last=last: self._layer(encoder, x, lo=cut, hi=tokens, last=last)
            )
            mine = self._layer(encoder, parts, lo=0, hi=cut, last=last)
            parts = (jax.block_until_ready(mine), other.result())
        point_tokens, point_seq = self._sequence(parts, xyz)
        new_image, new_points, image_raw, point_raw = self._interact(
            variables, image, point_tokens, point_seq
        )
        # The fusion tail's token rows on both threads (the caller's interaction block is
        # the shorter one, so it takes more rows), then the NeXtVLAD's rest on the caller.
        if not self._split_tail:
            return self._tail(variables, new_image, new_points, image_raw, point_raw)
        params, stats = variables["params"], variables["batch_stats"]
        total = new_image.shape[1] + new_points.shape[1]
        cut = max(1, min(total - 1, round(total * self._tail_share)))
        other = self._run(
            lambda: self._tail_rows(params, stats, new_image, new_points, lo=cut, hi=total)
        )
        mine = self._tail_rows(params, stats, new_image, new_points, lo=0, hi=cut)
        sums = (jax.block_until_ready(mine), other.result())
        return self._tail_finish(params, stats, sums, {**image_raw, **point_raw})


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
