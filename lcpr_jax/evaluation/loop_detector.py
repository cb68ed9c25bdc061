"""Online loop closure: feed (image, scan) frames one at a time, get the best earlier match."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lcpr_jax.data.preprocess import RESAMPLE_SEED, model_inputs, resample_points, resize_image
from lcpr_jax.data.range_cache import range_image_params, supplied_extras
from lcpr_jax.errors import ConfigError, DataError, checked_count
from lcpr_jax.evaluation import verify
from lcpr_jax.evaluation.point_draws import normalised_mean
from lcpr_jax.evaluation.pose_graph import Loop
from lcpr_jax.models.inputs import (
    IMAGES,
    RANGE_IMAGES,
    check_inputs,
    lidar_only_models,
    reads_images,
    takes,
)
from lcpr_jax.ops.range_image import project
from lcpr_jax.runs.saved_evaluation import (
    has_saved_whitening,
    saved_point_draws,
    saved_threshold,
    saved_whitening,
    with_saved_branch_weighting,
    with_saved_descriptor,
)


@dataclass(frozen=True)
class Match:
    """The best earlier frame: its index in the order frames were added, and the distance."""

    index: int
    distance: float


class LoopDetector:
    """Keeps the descriptor of every frame and searches the ones at least `min_gap` frames old.

    Example:
      detector = LoopDetector.from_checkpoint("runs/demo", threshold=0.6)
      for image, scan in frames:            # uint8 [h, w, 3] RGB, float [n, >=3] metres
          loop = detector.add(image, scan)
          if loop is not None:
              print(loop.query, "closes a loop with", loop.match, loop.distance)

    threshold None: every best match is returned (the caller thresholds `distance`).
    verify_top_k > 0: the best verify_top_k candidates are registered to the frame's scan
    (evaluation/verify.py) and, of those with fitness at least `min_fitness`, the one of
    lowest verify.loop_distance (1 - fitness + `translation_weight` per metre of registered
    translation; 0: highest fitness) is returned with `T_match_query`; the descriptor
    threshold is then not used (the fitness decides).
    Candidates are registered in distance order and the first reaching `stop_fitness`
    (default verify.DEFAULT_STOP_FITNESS; None: none) ends the search; `max_sc_distance`
    rejects a candidate whose Scan Context distance is above it before any ICP;
    `min_constraint` one whose registration may slide (verify.horizontal_constraint).
    sequence_length L > 1: distances are means over L-frame diagonals (evaluation/sequence.py),
    so `add` answers for frame len(self) - L, L - 1 frames late.
    whitening: a retrieval.whitening.Whitening applied to every descriptor `describe` makes
    (from_checkpoint(..., whitening=True) loads the one evaluate.py fitted).
    point_draws K > 1: a frame's descriptor is the normalised mean over K random draws of
    its scan's points, run as one batch of K (as evaluate.py with eval.point_draws; about
    K times the point part's work a frame).
    """

    def __init__(
        self,
        model,
        variables,
        data_config,
        threshold=None,
        min_gap: int = 50,
        verify_top_k: int = 0,
        min_fitness: float | None = None,
        sequence_length: int = 0,
        voxel: float | None = None,
        stop_fitness: float | None = verify.DEFAULT_STOP_FITNESS,
        max_sc_distance: float | None = None,
        translation_weight: float = verify.DEFAULT_TRANSLATION_WEIGHT,
        min_constraint: float | None = verify.DEFAULT_MIN_CONSTRAINT,
        whitening=None,
        point_draws: int = 1,
    ):
        from lcpr_jax.embed import BranchParallelForward, make_forward

        self.whitening = whitening
        self.point_draws = checked_count(point_draws, "loop detector point_draws")

        self.verify_top_k = int(verify_top_k)
        self.min_fitness = verify.DEFAULT_FITNESS if min_fitness is None else float(min_fitness)
        self.voxel = verify.DEFAULT_VOXEL if voxel is None else float(voxel)
        self.stop_fitness = float(stop_fitness) if stop_fitness else None  # None, 0: all
        self.max_sc_distance = float(max_sc_distance) if max_sc_distance else None
        self.translation_weight = float(translation_weight or 0.0)
        self.min_constraint = float(min_constraint) if min_constraint else None
        self._prepared = None  # PreparedFrames over _scans (evaluation/online_loops.py)
        self.sequence_length = max(int(sequence_length), 1)
        self._scans = []  # downsampled scans with normals, when verifying
        self.data_config = data_config
        # A LiDAR-only model (lidar_only, pointnetvlad, ...) takes frames with image None.
        self._reads_images = reads_images(model)
        check_inputs(model, supplied_extras(data_config))  # a model that reads none refuses
        # None: no range images (the model may still project the resampled points itself).
        takes_them = bool(supplied_extras(data_config)) and takes(model, RANGE_IMAGES)
        self._range_params = range_image_params(data_config) if takes_them else None
        self.threshold = None if threshold is None else _checked_threshold(threshold)
        self.min_gap = _checked_min_gap(min_gap)
        self._variables = variables
        # LCPRNet with all three branches: its image and point parts at the same time (the
        # same descriptors; a batch-1 frame uses the second core, embed.BranchParallelForward).
        parallel = BranchParallelForward.applies_to(model) and self._range_params is None
        self._forward = BranchParallelForward(model) if parallel else make_forward(model)
        # K point draws of a frame share its image: the image part then runs once, not K times.
        self._one_image = parallel and self.point_draws > 1
        self._db = np.zeros((0, 0), np.float32)
        self._sq_norms = np.zeros(0, np.float32)
        self._count = 0

    @classmethod
    def from_variables(cls, config, variables, threshold=None, min_gap: int = 50, **options):
        """A detector for `config` (model + data sections) and already loaded variables;
        `options`: verify_top_k, min_fitness, sequence_length, voxel, stop_fitness,
        max_sc_distance, translation_weight, min_constraint, whitening, point_draws (see
        the class)."""
        from lcpr_jax.models import build_model

        model = build_model(config.model)
        return cls(model, variables, config.data, threshold, min_gap, **options)

    @classmethod
    def from_checkpoint(
        cls,
        workdir,
        which: str = "best",
        threshold=None,
        min_gap: int = 50,
        whitening: bool | None = None,
        point_draws: int | None = None,
        **options,
    ):
        """Loads `workdir`'s checkpoint (contract: runs.checkpoints.load_variables).

        threshold None: the max-F1 threshold that `evaluate.py` wrote to
        `workdir/eval/results.json` for the full descriptor, when there is one.
        whitening: True loads the whitening evaluate.py fitted (eval.whiten_power) and takes
        the "+ whitening" row's threshold (ConfigError when that evaluation was of another
        checkpoint or fitted none); None (default) does so when there is one for this
        checkpoint; False uses the descriptor as the network gives it.
        point_draws None: the eval.point_draws evaluate.py used for this checkpoint (its
        threshold was found with them), else 1. The model.branch_weighting is the one
        evaluate.py used for this checkpoint too, else the run's, and so is the descriptor
        (of the branches eval.branches named, when evaluate.py was given it).
        """
        from lcpr_jax.runs.checkpoints import load_variables

        if whitening is None:
            whitening = has_saved_whitening(workdir, which)
        white = saved_whitening(workdir, which) if whitening else None
        config, variables = load_variables(workdir, which)
        with_saved_branch_weighting(config, workdir, which)
        config, variables = with_saved_descriptor(config, variables, workdir, which)
        from lcpr_jax.models import build_model
        from lcpr_jax.runs.checkpoint_fit import check_variables_fit

        check_variables_fit(
            variables, build_model(config.model), config.data, f"checkpoint {which} of {workdir}"
        )
        if threshold is None:
            threshold = saved_threshold(workdir, whitened=white is not None)
        if point_draws is None:
            point_draws = saved_point_draws(workdir, which)
        return cls.from_variables(
            config,
            variables,
            threshold,
            min_gap,
            whitening=white,
            point_draws=point_draws,
            **options,
        )

    @classmethod
    def from_export(
        cls,
        path,
        threshold=None,
        min_gap: int = 50,
        whitening=None,
        point_draws: int | None = None,
    ):
        """A detector on an export of `python -m lcpr_jax.export` (no model code).

        path: the export folder or its `descriptor.jaxexport` (run by JAX), or its
        `descriptor.onnx` (run by onnxruntime); model.json beside it gives the
        preprocessing and what evaluate.py found for the exported checkpoint (its
        "evaluation" section, written when the run was evaluated before the export).
        whitening: a whitening.npz path or a retrieval.whitening.Whitening, applied after
        the exported network; None (default): the export's own whitening.npz when it has
        one; False: none.
        threshold None: the evaluated max-F1 threshold of the descriptor as it is then
        used (whitened or not); none recorded: every best match is returned.
        point_draws None: the draws of the points the threshold was found with (1 when
        none is recorded).
        """
        from lcpr_jax.export import load
        from lcpr_jax.export.jax_artifact import JAX_FILE
        from lcpr_jax.export.model_card import (
            CARD_FILE,
            data_config,
            evaluated,
            export_folder,
            read_card,
        )
        from lcpr_jax.export.onnx_artifact import ONNX_FILE, OnnxDescriptor
        from lcpr_jax.retrieval.whitening import Whitening, load_whitening

        if Path(path).name == CARD_FILE:
            path = Path(path).parent  # model.json named: the export it describes
        card = read_card(path)
        settings = evaluated(card)
        if whitening is None and settings["whitening"] is not None:
            whitening = export_folder(path) / settings["whitening"]["file"]
        if whitening is False:
            whitening = None
        elif whitening is not None and not isinstance(whitening, Whitening):
            whitening = load_whitening(whitening)
        if threshold is None:
            saved_white = settings["whitening"] or {}
            threshold = settings["threshold"] if whitening is None else saved_white.get("threshold")
        if point_draws is None:
            point_draws = settings["point_draws"]
        options = dict(whitening=whitening, point_draws=point_draws)
        data = data_config(card)
        stand_in = _ExportedInputs(card)
        path = Path(path)
        if path.is_dir() and not (path / JAX_FILE).is_file() and (path / ONNX_FILE).is_file():
            path = path / ONNX_FILE  # exported with --formats onnx alone
        run = OnnxDescriptor(path) if path.suffix == ".onnx" else load(path)
        detector = cls(stand_in, {}, data, threshold, min_gap, **options)
        # The exported function replaces the forward (onnxruntime runs outside jit); it
        # always takes images, zeros for a LiDAR-only network (they are not read).
        detector._forward = lambda _v, images, points, **extra: run(
            stand_in.images_for(images, points), points, *extra.values()
        )
        return detector

    def __len__(self) -> int:
        return self._count

    @property
    def descriptors(self) -> np.ndarray:
        """float32 `[len(self), D]`, the descriptors added so far."""
        return self._db[: self._count]

    def preprocess(self, image, scan):
        """One frame -> network inputs `[K, H, W, 3]`, `[K, P, 3]` (K = point_draws: the
        same image, K draws of the points), made as the cache is; the images are None for a
        model that reads none (`image` is then not looked at)."""
        d = self.data_config
        if image is None and self._reads_images:
            raise DataError(
                "loop detector image: None (a LiDAR-only frame), but this model needs images; "
                f"the variants that run without: {', '.join(lidar_only_models())}"
            )
        image = np.asarray(image) if self._reads_images else None
        if image is not None and (
            image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8 or not image.size
        ):
            raise DataError(
                f"loop detector image: shape {image.shape} dtype {image.dtype}, "
                "expected uint8 [h, w, 3] RGB"
            )
        scan = np.asarray(scan)
        if scan.ndim != 2 or scan.shape[1] < 3:
            raise DataError(f"loop detector scan: shape {scan.shape}, expected [n, >=3] metres")
        # Draw 0 is the one a detector of a single draw takes: same scan, same descriptor.
        seeds = [RESAMPLE_SEED] + [[RESAMPLE_SEED, k] for k in range(1, self.point_draws)]
        try:
            points = np.stack(
                [
                    resample_points(
                        scan,
                        d.num_points,
                        np.random.default_rng(seed),
                        max_range=d.get("max_range", 0.0),
                        ground_normalise=d.get("ground_normalise", False),
                    )
                    for seed in seeds
                ]
            )
        except ValueError as err:
            raise DataError(f"loop detector scan: {err}") from err
        if image is None:
            return model_inputs(None, points, d.point_scale)
        resized = resize_image(image, tuple(d.image_size))
        return model_inputs(np.repeat(resized[None], len(seeds), axis=0), points, d.point_scale)

    def lidar_extras(self, scan) -> dict:
        """{"range_images": float32 `[K, H, W]`} of the full scan (the same for each of the
        K = point_draws rows) when data.range_image asks (as the cache stores them for
        training), else {}."""
        if self._range_params is None:
            return {}
        image = project(np.asarray(scan, np.float32), **self._range_params)
        return {"range_images": np.repeat(image[None], self.point_draws, axis=0)}

    def describe(self, image, scan) -> np.ndarray:
        """float32 `[D]` descriptor of one frame (not added to the database), whitened
        when the detector has a whitening."""
        images, points = self.preprocess(image, scan)
        descriptor = pool_draws(self.forward(images, points, **self.lidar_extras(scan)))
        return descriptor if self.whitening is None else self.whitening(descriptor)

    def forward(self, images, points, **extra):
        """The network's rows for one preprocessed frame (`preprocess`, `lidar_extras`): one
        descriptor a point draw, before pooling and whitening."""
        if self._one_image:
            return self._forward(self._variables, images, points, one_image=True)
        return self._forward(self._variables, images, points, **extra)

    def search(self, descriptor, num_frames: int | None = None) -> Match | None:
        """Best match of `descriptor` among frames 0 .. num_frames - min_gap, thresholded."""
        n = self._count if num_frames is None else num_frames
        limit = n - self.min_gap + 1
        if limit <= 0:
            return None
        q = np.asarray(descriptor, np.float32)
        # |q - p|^2 with the stored norms: one matrix-vector product over the database.
        # einsum, not `@`: OpenBLAS threads spin after each call and, on a busy 2-core
        # machine, slowed this 10 000 x D product (and the next forward) by up to 10x.
        sq = self._sq_norms[:limit] - 2.0 * np.einsum("md,d->m", self._db[:limit], q)
        sq += np.einsum("d,d->", q, q)
        best = int(np.argmin(sq))
        dist = float(np.sqrt(max(float(sq[best]), 0.0)))
        if self.threshold is not None and dist > self.threshold:
            return None
        return Match(best, dist)

    def add_descriptor(self, descriptor, scan=None) -> Loop | None:
        """Adds a precomputed descriptor (and, when verifying, the frame's `[n, >=3]` scan)
        as the next frame and returns its loop (see the class for sequence_length)."""
        from lcpr_jax.evaluation.online_loops import closure

        q = np.asarray(descriptor, np.float32).reshape(-1)
        if self.verify_top_k > 0:
            if scan is None:
                raise DataError("loop detector: verify_top_k > 0 needs each frame's scan")
            from lcpr_jax.data.verify_cache import downsample_with_normals

            self._scans.append(downsample_with_normals(np.asarray(scan), self.voxel))
        self._append(q)
        return closure(self)

    def _append(self, q: np.ndarray) -> None:
        if self._count == len(self._db):
            # Amortised growth: doubling keeps adds O(1) on average.
            grown = np.zeros((max(1024, 2 * len(self._db)), len(q)), np.float32)
            if self._count:
                grown[: self._count] = self._db[: self._count]
            norms = np.zeros(len(grown), np.float32)
            norms[: self._count] = self._sq_norms[: self._count]
            self._db, self._sq_norms = grown, norms
        self._db[self._count] = q
        self._sq_norms[self._count] = np.einsum("d,d->", q, q)
        self._count += 1

    def add(self, image, scan) -> Loop | None:
        """Describes the frame, adds it to the database and returns the Loop of the newest
        frame with a full window (this one when sequence_length <= 1): the best frame at
        least `min_gap` earlier, when within the threshold or accepted by verification.

        Args:
          image: uint8 `[h, w, 3]` RGB, any size (resized to data.image_size); None (or
            anything: it is not read) for a model that reads no images (LiDAR-only).
          scan: `[n, >=3]` x, y, z (then any extra columns) in metres, sensor frame.
        """
        return self.add_descriptor(self.describe(image, scan), scan)


def pool_draws(rows) -> np.ndarray:
    """float32 `[D]`: the one row of a frame's forward (as it is: one draw's descriptor), or
    the normalised mean of its point draws' rows, as evaluate.py pools a cache's."""
    rows = np.asarray(rows)
    return rows[0].astype(np.float32) if len(rows) == 1 else normalised_mean(rows)


def _checked_threshold(value) -> float:
    """A detector's threshold as a float; ConfigError unless a finite number >= 0."""
    try:
        threshold = float(value)
    except (TypeError, ValueError):
        threshold = float("nan")
    if not np.isfinite(threshold) or threshold < 0:
        raise ConfigError(
            f"loop detector threshold: {value!r}, expected a descriptor distance >= 0 "
            "(or None: every best match)"
        )
    return threshold


def _checked_min_gap(value) -> int:
    """A detector's min_gap as an int; ConfigError unless a whole number >= 0."""
    whole = isinstance(value, int | np.integer | float) and float(value).is_integer()
    if isinstance(value, bool) or not whole or value < 0:
        raise ConfigError(f"loop detector min_gap: {value!r}, expected frames, an integer >= 0")
    return int(value)


class _ExportedInputs:
    """What LoopDetector asks of its model, answered from an export's model.json: the
    inputs the exported function takes and which of them the network reads."""

    def __init__(self, card: dict):
        self.inputs = tuple(str(spec["name"]) for spec in card["inputs"])
        shape = next(spec["shape"] for spec in card["inputs"] if spec["name"] == IMAGES)
        self._image_shape = tuple(int(n) for n in shape[1:])
        # Exports written before the card said so: their images were read (LCPR, late
        # fusion) or, for a LiDAR-only network, need a frame's image all the same.
        reads = bool(card.get("reads_images", True))
        self._read = tuple(n for n in self.inputs if n != IMAGES or reads)

    def inputs_read(self) -> tuple[str, ...]:
        return self._read

    def images_for(self, images, points):
        """`images`, or zeros of the exported shape where the frame had none (LiDAR-only)."""
        if images is not None:
            return images
        return np.zeros((len(points), *self._image_shape), np.float32)

    def __call__(self, *args, **kwargs):  # never run: from_export replaces the forward
        raise NotImplementedError("an export's stand-in is not a network")
