"""The evaluate run: every method on every evaluation sequence, then results.json, tables, plots.

Rows: the full LCPR descriptor, each of its branches alone, the untrained network,
Scan Context, any extra trained runs (ablations, paper Tables IV and V), and the fused
descriptor and Scan Context "+ verification" / "+ sequence" (evaluation/loop_rows.py).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from lcpr_jax.errors import DataError
from lcpr_jax.evaluation import plots, report
from lcpr_jax.evaluation.plan import EvalSet, eval_sets, needed_sequences, same_inputs
from lcpr_jax.evaluation.row_names import BRANCH_LABELS, SCAN_CONTEXT, TINY_IMAGES, UNTRAINED
from lcpr_jax.evaluation.scoring import score_sets
from lcpr_jax.evaluation.whitening_choice import (
    choose_power,
    sequences_of,
    validation_sets,
    whitening_powers,
)
from lcpr_jax.models.descriptor_branches import descriptor_branches
from lcpr_jax.retrieval import metrics
from lcpr_jax.retrieval.eval_settings import check_eval_settings, check_loop_length
from lcpr_jax.retrieval.whitening import WHITENED_ROW, WHITENING_FILE


def _network_forward(model, with_branches: bool, descriptor_of: tuple[str, ...] = ()):
    """One jitted forward returning the full descriptor (that of the branches
    `descriptor_of` alone when given, eval.branches) and, optionally, each branch's."""
    import jax

    from lcpr_jax.embed import descriptor_apply

    full = descriptor_apply(model, descriptor_of)

    def forward(variables, images, points, **extra):
        out = {"full": full(variables, images, points, **extra)}
        if with_branches:
            out.update(
                model.apply(
                    variables, images, points, train=False, method="branch_descriptors", **extra
                )
            )
        return out

    return jax.jit(forward)


def random_variables(model, data_config, seed: int) -> dict:
    """The untrained network: `model.init` from `seed` on one zero frame (no image for a
    model that reads none)."""
    import jax

    from lcpr_jax.models.inputs import reads_images

    h, w = data_config.image_size
    images = np.zeros((1, h, w, 3), np.float32) if reads_images(model) else None
    points = np.zeros((1, data_config.num_points, 3), np.float32)
    init = jax.jit(lambda rng, i, p: model.init(rng, i, p, train=False))
    return init(jax.random.key(seed), images, points)


def _embed_all(
    forward, variables, caches: dict, data_config, batch_size, progress, draws=()
) -> dict:
    """{sequence: {"full" | branch: float32 [N, D]}}; with `draws` (point_draws.open_draws
    of the same sequences) each descriptor is the normalised mean over `caches` and them."""
    from lcpr_jax.embed import embed_sequence
    from lcpr_jax.evaluation.point_draws import average

    per_draw = [
        {
            name: embed_sequence(
                None, variables, cache, data_config, batch_size, progress, forward=forward
            )
            for name, cache in draw.items()
            if name in caches
        }
        for draw in (caches, *draws)
    ]
    return per_draw[0] if len(per_draw) == 1 else average(per_draw)


def _score_scan_context(caches: dict, sets: list[EvalSet], protocol: str, e) -> dict:
    from lcpr_jax.handcrafted import scan_context as sc

    descs = {n: sc.describe_many(np.asarray(c.points)) for n, c in caches.items()}
    out = {}
    for s in sets:
        q = np.concatenate([descs[n] for n in s.queries])
        q_pos = np.concatenate([np.asarray(caches[n].positions) for n in s.queries])
        if protocol == "loop":
            nb = sc.loop_neighbours(q, e.min_gap)
            out[s.name] = metrics.loop_closure_pr(None, q_pos, e.d_pos, e.min_gap, neighbours=nb)
        else:
            db = np.concatenate([descs[n] for n in s.database])
            db_pos = np.concatenate([np.asarray(caches[n].positions) for n in s.database])
            nb = sc.split_neighbours(db, q)
            out[s.name] = metrics.split_pr(None, db_pos, None, q_pos, e.d_pos, neighbours=nb)
    return out


def _descriptors_of(names, data_config, e, forward, variables, caches, embedded, progress, draws):
    """({sequence: {key: [N, D]}}, {sequence: SequenceCache}) of `names`: the network's
    descriptors (those in `embedded` reused, the rest embedded with `draws` draws) and each
    sequence's cache (those in `caches` reused, the rest opened). DataError when one cannot
    be read."""
    from lcpr_jax.data.pipeline import ensure_caches
    from lcpr_jax.evaluation.point_draws import open_draws
    from lcpr_jax.multihost import main_first

    to_embed = [n for n in names if n not in embedded]
    missing = [n for n in names if n not in caches]
    opened = (
        main_first("whiten-caches", lambda: ensure_caches(data_config, missing)) if missing else []
    )
    extra_draws = open_draws(data_config, to_embed, draws)
    all_caches = {**caches, **dict(zip(missing, opened, strict=True))}
    descs = _embed_all(
        forward,
        variables,
        {n: all_caches[n] for n in to_embed},
        data_config,
        e.batch_size,
        progress,
        extra_draws,
    )
    return {n: embedded[n] if n in embedded else descs[n] for n in names}, all_caches


def _fit_whitenings(
    data_config,
    e,
    forward,
    variables,
    caches: dict,
    embedded: dict,
    progress: bool,
    draws: int = 1,
    keys=("full",),
):
    """{key: Whitening} for each of `forward`'s outputs `keys` ("full", a branch), fitted on
    the network's descriptors of data_config.train_sequences (e.whiten_power, e.whiten_dims)
    embedded once for all keys; with e.whiten_power_choices, each key's power is the one
    its validation descriptors score best with (evaluation/whitening_choice.py). None with
    a note when the config names no training sequence or they cannot be read.
    `caches`: sequences already open (tests inject theirs); the rest are opened here.
    `embedded`: {sequence: {key: [N, D]}} this network's descriptors already computed (not
    redone).
    `draws`: eval.point_draws, so that the whitening is fitted on the descriptors it whitens."""
    from lcpr_jax.retrieval.whitening import fit_whitening

    names = [str(s) for s in data_config.get("train_sequences", ())]
    if not names:
        print("note: eval.whiten_power is set but data.train_sequences is empty", file=sys.stderr)
        return None
    _say(f"fitting the whitening on {', '.join(names)}", progress)

    def descriptors_of(sequences, opened):
        return _descriptors_of(
            sequences, data_config, e, forward, variables, opened, embedded, progress, draws
        )

    try:
        descs, caches = descriptors_of(names, caches)
    except DataError as err:
        # Evaluating on other data (its recipe's training sequences absent): the other rows
        # are still worth having.
        print(f"note: no '{WHITENED_ROW.strip()}' row: {err}", file=sys.stderr)
        return None
    powers, dims = whitening_powers(e), int(e.get("whiten_dims", 0))
    fits = {
        key: {
            p: fit_whitening(np.concatenate([descs[n][key] for n in names]), p, dims)
            for p in powers
        }
        for key in keys
    }
    first = {key: fit[powers[0]] for key, fit in fits.items()}
    if len(powers) == 1:
        return first
    sets = validation_sets(data_config)
    if not sets:
        print(
            "note: eval.whiten_power_choices is set but data.val_sequences and data.val_splits "
            f"are empty: whitening power {powers[0]:g} (eval.whiten_power)",
            file=sys.stderr,
        )
        return first
    val_names = sequences_of(sets)
    _say(f"choosing the whitening power on {', '.join(s.name for _, s in sets)}", progress)
    try:
        val_descs, caches = descriptors_of(val_names, caches)
    except DataError as err:
        print(f"note: whitening power {powers[0]:g} (eval.whiten_power): {err}", file=sys.stderr)
        return first
    return {
        key: choose_power(fit, {n: val_descs[n][key] for n in val_names}, caches, sets, e)
        for key, fit in fits.items()
    }


def _power_record(white) -> dict:
    """results.json's record of a row's whitening power: {"power"} and, when it was chosen
    on validation sequences, {"validation": {power: mean validation max F1}}."""
    record = {"power": white.power}
    if white.validation:
        record["validation"] = {f"{p:g}": round(f1, 4) for p, f1 in white.validation}
    return record


def _power_record_text(white) -> str:
    scores = ", ".join(f"{p:g}: {f1:.3f}" for p, f1 in white.validation)
    return f"whitening power {white.power:g} (mean validation max F1 {scores})"


def _check_lidar_only(model, caches: dict, model_config) -> None:
    """ConfigError naming the sequence when a camera model meets a LiDAR-only cache."""
    from lcpr_jax.models.inputs import check_lidar_only

    for name, cache in caches.items():
        if cache.images is None:
            check_lidar_only(model, name, model_config.get("name", "lcpr"))


def _method_name(model_config) -> str:
    name = str(model_config.get("name", "lcpr"))
    return "LCPR" if name == "lcpr" else name


def split_run(run) -> tuple[Path, str]:
    """`DIR` or `DIR@latest` / `DIR@best` (a `--runs` entry) -> (DIR, which checkpoint)."""
    text = str(run)
    head, sep, tail = text.rpartition("@")
    if sep and tail in ("best", "latest"):
        return Path(head), tail
    return Path(text), "best"


def _run_label(run_config, run_dir: Path, taken, which: str = "best") -> str:
    """A row name: the config variant (ablation, baseline), else the model, else the folder;
    "(latest)" added for a run's latest checkpoint."""
    variant = str(run_config.get("variant", "") or "")
    if variant and variant != "default":
        label = variant
    elif _method_name(run_config.model) != "LCPR":
        label = _method_name(run_config.model)
    else:
        label = run_dir.name
    label = label if which == "best" else f"{label} ({which})"
    return label if label not in taken else f"{label} ({run_dir.name})"


def evaluate(
    config,
    workdir: str | os.PathLike,
    checkpoint: str = "best",
    protocol: str | None = None,
    sequences=None,
    runs=(),
    scan_context: bool | None = None,
    tsne: bool | None = None,
    branches: bool = True,
    progress: bool = True,
    caches: dict | None = None,
    model=None,
    out_dir: str | os.PathLike | None = None,
    whitenings: dict | None = None,
) -> dict:
    """Evaluates the run in `workdir` (and `runs`) and writes `workdir/eval/`.

    Args:
      config: the run's config (model, data, eval sections).
      workdir: the training workdir; results go to `workdir/eval/`.
      checkpoint: "best", "latest", a step folder, or "none" (random init from config.seed).
      protocol: "loop" | "split" (default config.eval.protocol).
      sequences: overrides config.eval's sequences (split: database first, then queries).
      runs: further training workdirs, one row each, named by their config variant; each
        scored at its best checkpoint, or at its latest when written `DIR@latest`.
      scan_context, tsne: default config.eval.scan_context / config.eval.tsne.
      branches: add one row per branch of a multi-branch network.
      caches: {sequence: SequenceCache} already opened (tests); default ensure_caches, which
        prepares (and for the synthetic world generates) what is missing. With
        eval.point_draws > 1 the other draws are opened from config.data all the same.
      model: a Linen module used instead of build_model (tests), for `runs` too.
      out_dir: where results go (default `workdir/eval`), e.g. one folder per dataset when
        a KITTI-trained run is evaluated on other data.
      whitenings: {row name: Whitening or None} fitted by an earlier call on the same runs
        and checkpoints, reused instead of embedding their training sequences again; this
        call's fits are added (the cross-scene benchmark passes one dict to all its calls).
    Returns:
      the results dict also written to results.json.
    Raises:
      CheckpointError, DataError, ConfigError with a one-sentence message.
    """
    from lcpr_jax.data.pipeline import ensure_caches
    from lcpr_jax.data.range_cache import supplied_extras
    from lcpr_jax.evaluation.point_draws import open_draws, point_draws
    from lcpr_jax.models import build_model
    from lcpr_jax.models.added_keys import model_value
    from lcpr_jax.models.inputs import check_inputs
    from lcpr_jax.runs.checkpoint_fit import check_variables_fit

    e = config.eval
    protocol = protocol or e.protocol
    sets = eval_sets(config, protocol, sequences)
    check_eval_settings(e)  # before a checkpoint is read or a frame embedded
    whitening_powers(e)
    scan_context = e.scan_context if scan_context is None else scan_context
    tsne = e.get("tsne", False) if tsne is None else tsne
    out_dir = Path(out_dir) if out_dir else Path(workdir) / "eval"
    needed = needed_sequences(sets)

    injected = model
    model = injected if injected is not None else build_model(config.model)
    check_inputs(model, supplied_extras(config.data), config.model.get("name", "lcpr"))
    model_branches = tuple(config.model.get("branches", ()))
    # Baselines with several branches (late fusion) get branch rows too.
    with_branches = branches and len(model_branches) > 1 and hasattr(model, "branch_descriptors")
    descriptor_of = descriptor_branches(e, config.model, model)
    forward = _network_forward(model, with_branches, descriptor_of)
    scores: dict[str, dict] = {}
    base = _method_name(config.model)
    suffix = "" if checkpoint != "none" else f" ({UNTRAINED})"

    # Checkpoints first: a missing one is reported before any data is generated or cached.
    if checkpoint != "none":
        from lcpr_jax.runs.checkpoints import load_variables

        _, variables = load_variables(workdir, checkpoint)
        check_variables_fit(variables, model, config.data, f"checkpoint {checkpoint} of {workdir}")
        primary = base
    run_vars = []
    for run in runs or ():
        from lcpr_jax.runs.checkpoints import load_variables

        run_dir, which = split_run(run)
        run_vars.append((run_dir, which, *load_variables(run_dir, which)))
    if caches is None:
        from lcpr_jax.multihost import main_first  # --multihost: process 0 first

        opened = main_first("eval-caches", lambda: ensure_caches(config.data, needed))
        caches = dict(zip(needed, opened, strict=True))
    _check_lidar_only(model, caches, config.model)
    if protocol == "loop":
        for s in sets:
            check_loop_length(s.name, len(caches[s.queries[0]]), e.min_gap)
    draws = point_draws(e)
    # Draws 1 .. K-1 of every sequence's points (draw 0: `caches`); network rows average them.
    extra_draws = open_draws(config.data, needed, draws)
    untrained = random_variables(model, config.data, int(config.seed))
    if checkpoint == "none":
        variables, primary = untrained, f"{base} ({UNTRAINED})"
    drawn = f" ({draws} draws of the points)" if draws > 1 else ""
    _say(f"embedding {', '.join(needed)} with {primary}{drawn}", progress)
    descs = _embed_all(forward, variables, caches, config.data, e.batch_size, progress, extra_draws)
    descs_primary = {n: d["full"] for n, d in descs.items()}
    fitted = {} if whitenings is None else whitenings
    powers: dict[str, dict] = {}  # {whitened row: its power (and how it was chosen)}
    whiten = float(e.get("whiten_power", 0.0)) != 0.0

    def whiten_rows(rows, data_config, row_forward, row_variables, row_caches, row_descs):
        """The Whitening of each of `rows` ({row name: forward output key}), fitted on the
        row's own descriptors of its own training sequences (all keys from one embedding)
        unless an earlier call fitted it, so that every whitened row gets the same
        post-processing. {row: Whitening or None (no such row)}."""
        todo = {row: key for row, key in rows.items() if row not in fitted}
        if todo:
            fits = _fit_whitenings(
                data_config, e, row_forward, row_variables, row_caches, row_descs, progress,
                draws, tuple(todo.values()),
            )  # fmt: skip
            fitted.update({row: None if fits is None else fits[key] for row, key in todo.items()})
            for row in todo:
                if fitted[row] is not None and fitted[row].validation:
                    _say(f"{row + WHITENED_ROW}: {_power_record_text(fitted[row])}", progress)
        return {row: fitted[row] for row in rows}

    def add_row(row, key, white, row_descs, row_caches):
        """Scores `row` (output `key` of `row_descs`), then row + WHITENED_ROW when `white`."""
        per_seq = {n: d[key] for n, d in row_descs.items()}
        scores[row] = score_sets(per_seq, row_caches, sets, protocol, e)
        if white is not None:
            powers[row + WHITENED_ROW] = _power_record(white)
            whitened = {n: white(d) for n, d in per_seq.items()}
            scores[row + WHITENED_ROW] = score_sets(whitened, row_caches, sets, protocol, e)

    branch_rows = (
        {f"{base} {BRANCH_LABELS.get(b, b)}{suffix}": b for b in model_branches}
        if with_branches
        else {}
    )
    # The branch rows are whitened too (eval.whiten_branches), each by its own fit, so that
    # "LCPR + whitening" meets its branches alike.
    to_whiten = {primary: "full"}
    if e.get("whiten_branches", True):
        to_whiten.update(branch_rows)
    white = whiten_rows(to_whiten, config.data, forward, variables, caches, descs) if whiten else {}
    whitening = white.get(primary)
    add_row(primary, "full", whitening, descs, caches)
    for row, b in branch_rows.items():
        add_row(row, b, white.get(row), descs, caches)
    if checkpoint != "none":
        _say("embedding with the untrained network", progress)
        raw = _embed_all(
            forward, untrained, caches, config.data, e.batch_size, progress, extra_draws
        )
        per_seq = {n: d["full"] for n, d in raw.items()}
        scores[f"{base} ({UNTRAINED})"] = score_sets(per_seq, caches, sets, protocol, e)

    for run_dir, which, run_config, run_variables in run_vars:
        label = _run_label(run_config, run_dir, scores, which)
        _say(f"embedding with run {label} ({run_dir})", progress)
        if same_inputs(run_config.data, config.data):
            run_caches, run_draws = caches, extra_draws
        else:
            run_caches = dict(zip(needed, ensure_caches(run_config.data, needed), strict=True))
            run_draws = open_draws(run_config.data, needed, draws)
        run_model = injected if injected is not None else build_model(run_config.model)
        _check_lidar_only(run_model, run_caches, run_config.model)
        check_inputs(run_model, supplied_extras(run_config.data), run_config.model.get("name"))
        run_fwd = _network_forward(run_model, False)
        run_descs = _embed_all(
            run_fwd, run_variables, run_caches, run_config.data, e.batch_size, progress, run_draws
        )
        run_white = (
            whiten_rows(
                {label: "full"}, run_config.data, run_fwd, run_variables, run_caches, run_descs
            )
            if whiten
            else {}
        )
        add_row(label, "full", run_white.get(label), run_descs, run_caches)

    if scan_context:
        _say(SCAN_CONTEXT, progress)
        scores[SCAN_CONTEXT] = _score_scan_context(caches, sets, protocol, e)
    if e.get("tiny_images", False) and not any(c.lidar_only for c in caches.values()):
        from lcpr_jax.handcrafted import tiny_images

        _say(TINY_IMAGES, progress)
        descs_tiny = {n: tiny_images.describe_many(c.images) for n, c in caches.items()}
        scores[TINY_IMAGES] = score_sets(descs_tiny, caches, sets, protocol, e)
    if e.get("verify_top_k", 0) > 0 or e.get("sequence_length", 0) > 1:
        from lcpr_jax.evaluation.loop_rows import add_rows  # "+ verification", "+ sequence"

        add_rows(
            scores,
            config,
            caches,
            sets,
            protocol,
            descs_primary,
            primary,
            scan_context,
            progress and _is_main_process(),
        )

    results = {
        "protocol": protocol,
        "d_pos": float(e.d_pos),
        "min_gap": int(e.min_gap),
        "checkpoint": str(checkpoint),
        "variant": str(config.get("variant", "")),
        "branch_weighting": str(model_value(config.model, "branch_weighting")),
        "descriptor_branches": list(descriptor_of),  # [] for all of the network's branches
        "primary": primary,
        "sequences": [s.name for s in sets],
        "point_draws": draws,
        "whitening_powers": powers,
        "database": {s.name: list(s.database) for s in sets} if protocol == "split" else {},
        "methods": {
            name: {seq: res.to_dict() for seq, res in per_set.items()}
            for name, per_set in scores.items()
        },
    }
    table = report.markdown_table(results)
    if not _is_main_process():  # several processes (--multihost): process 0 writes
        return {**results, "table": table, "figures": []}
    if whitening is not None:
        # Saved first: results.json's "+ whitening" threshold is only usable with it.
        whitening.save(out_dir / WHITENING_FILE)
        results["whitening"] = {
            "file": WHITENING_FILE,
            "power": whitening.power,
            "dims": whitening.output_dim,
            "fitted_on": [str(s) for s in config.data.train_sequences],
            "frames": whitening.fitted_on,
        }
    report.write_json(results, out_dir / "results.json")
    (out_dir / "results.md").write_text(table)
    figures = []
    for s in sets:
        curves = {name: per_set[s.name] for name, per_set in scores.items()}
        figures.append(
            plots.plot_pr_curves(curves, out_dir / f"pr_{s.name}.png", f"{protocol}: {s.name}")
        )
    if tsne:
        first = sets[0].queries[0]
        path = plots.plot_tsne(
            descs_primary[first], caches[first].positions, out_dir / f"tsne_{first}.png"
        )
        if path is None:
            print("note: t-SNE skipped: scikit-learn is not installed", file=sys.stderr)
        else:
            figures.append(path)
    results["table"] = table
    results["figures"] = [str(f) for f in figures]
    return results


def _is_main_process() -> bool:
    import jax

    return jax.process_index() == 0


def _say(message: str, progress: bool) -> None:
    if progress and _is_main_process():
        print(message, file=sys.stderr, flush=True)
