"""Checks of the real-geometry recipe (configs/kitti_bev.py, docs/kitti_bev.md).

python bench/kitti_bev_checks.py point-branch --demo runs/demo --out runs/kb_sim2real
    Writes a LiDAR-only run folder holding the point branch of a trained (fused) LCPR
    checkpoint: its point_embed / point_encoder / point_vlad variables, unchanged, and
    its config with model.branches = ("points",) and configs/kitti_bev.py's data section,
    except the network's input keys (num_points, point_scale, ...), which stay as
    trained. Then `evaluate.py --workdir OUT --config configs/kitti_bev.py` scores the
    sim-to-real row on 06 (the point branch of a fused model is exactly this
    descriptor: NeXtVLAD of the point tokens, L2-normalised). The demo folder is only read.

python bench/kitti_bev_checks.py bn --workdir runs/kb_lcpr500 --sequences 05 06
    For the trained checkpoint (best) and the untrained network of a LiDAR-only run:
    loop-protocol max F1, R@100%P and R@1 on each sequence with the descriptors computed
    (a) in eval mode (BatchNorm's running statistics, as evaluate.py) and (b) in train
    mode (BatchNorm on the statistics of each batch of `--batch` frames drawn in a fixed
    random order, as in a training step; the updated statistics are thrown away).
    Trained >> untrained in eval mode on the training sequence but not on the held-out
    one says overfitting; train mode >> eval mode says a train/eval statistics gap.
    Writes OUT/bn_check.json (default WORKDIR/bn_check.json).

python bench/kitti_bev_checks.py checkpoints --workdir runs/kb_pnv [--sequences 06]
    Does `best` pick the checkpoint the evaluation sequence would? Every step folder of
    WORKDIR/checkpoints (train with --config.train.keep_checkpoints=5 to keep them all)
    scored on each sequence as evaluate.py scores it (same forward, batch and metrics,
    range images included), beside its validation max F1 from metrics.jsonl, and the
    Spearman rank correlation of validation against each sequence's max F1.
    Writes OUT/checkpoints_check.json (default WORKDIR/checkpoints_check.json).
python bench/kitti_bev_checks.py mistakes --workdir runs/kb_long_vlad256 --checkpoint 2500
    Where the loop protocol's max F1 is lost on a sequence (default 06): how the revisits
    lie (direction of travel against, and distance to, the nearest frame min_gap older),
    how many revisit queries find a true match first (Recall@1 as a count), and the false positives
    accepted at the max-F1 threshold by their distance from the query (within 50 m: places
    the recipe's d_neg = 50 m never contrasts). `--checkpoint`: best, latest or a step.
    Writes OUT/mistakes.json (default WORKDIR/mistakes.json).
python bench/kitti_bev_checks.py postprocess --workdir runs/kb_dneg10 --checkpoint 3500 3900
    Descriptor post-processing, no retraining: each checkpoint's descriptors scored on each
    of `--sequences` (default 05-val, to choose by, and 06) raw, and PCA-whitened with the
    mean and covariance of its descriptors of the training sequence (default 05-train;
    eigenvalue powers `--powers`, -0.5 = full whitening, and kept dimensions `--dims`),
    then the snapshot ensemble of all the listed checkpoints (their L2-normalised
    descriptors concatenated, raw and whitened) and their weight average (one network:
    parameters and BatchNorm statistics averaged). Only the training sequence is fitted.
    Writes OUT/postprocess.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

POINT_MODULES = ("point_embed", "point_encoder", "point_vlad")


def point_branch(args) -> None:
    import ml_collections

    from configs import kitti_bev
    from lcpr_jax.evaluation.plan import TRAINED_INPUT_KEYS
    from lcpr_jax.runs.checkpoints import Checkpoints, load_variables
    from lcpr_jax.runs.config_store import write_config

    config, variables = load_variables(args.demo, args.checkpoint)
    if "points" not in tuple(config.model.branches):
        sys.exit(
            f"error: {args.demo}: model.branches {tuple(config.model.branches)} has no point branch"
        )
    pruned = {k: {m: v[m] for m in POINT_MODULES if m in v} for k, v in variables.items() if v}
    out = ml_collections.ConfigDict(config.to_dict())
    out.model.branches = ("points",)
    data = kitti_bev.get_config("lidar_only").data.to_dict()
    for key in TRAINED_INPUT_KEYS:
        data[key] = config.data[key]
    out.data = ml_collections.ConfigDict(data)
    out.eval = kitti_bev.get_config("lidar_only").eval
    out.variant = "point branch of " + str(Path(args.demo))
    Path(args.out).mkdir(parents=True, exist_ok=True)
    write_config(args.out, out)
    state = argparse.Namespace(
        params=pruned["params"], batch_stats=pruned.get("batch_stats", {}), step=0, opt_state={}
    )
    ckpts = Checkpoints(args.out, out)
    meta = json.loads((Path(args.demo) / "config.json").read_text()).get("variant", "")
    ckpts.save(
        0, state, {"source": str(args.demo), "source_variant": meta}, latest=False, best=True
    )
    ckpts.close()
    kept = {k: sorted(v) for k, v in pruned.items()}
    print(
        f"wrote {args.out}: {kept}; data {', '.join(f'{k}={data[k]}' for k in TRAINED_INPUT_KEYS)}"
    )


def _load_checkpoint(workdir: Path, which: str):
    """(config, variables) of `which`: best, latest, or a step of WORKDIR/checkpoints."""
    from lcpr_jax.runs.checkpoints import LATEST_DIR, load_variables

    return load_variables(workdir, str(workdir / LATEST_DIR / which) if which.isdigit() else which)


def _descriptors(model, variables, cache, data_config, train: bool, batch: int, seed: int):
    import jax
    import jax.numpy as jnp

    from lcpr_jax.data.preprocess import model_inputs

    n = len(cache)
    order = np.random.default_rng(seed).permutation(n) if train else np.arange(n)
    pad = (-n) % batch
    order_p = np.concatenate([order, order[:pad]])

    @jax.jit
    def fwd(v, pts):
        if train:
            out, _ = model.apply(
                v,
                None,
                pts,
                train=True,
                mutable=["batch_stats"],
                rngs={"dropout": jax.random.key(0)},
            )
            return out
        return model.apply(v, None, pts, train=False)

    chunks = []
    for i in range(0, len(order_p), batch):
        idx = np.sort(order_p[i : i + batch]) if not train else order_p[i : i + batch]
        _, pts = model_inputs(None, np.asarray(cache.points[idx]), data_config.point_scale)
        chunks.append(np.asarray(fwd(variables, jnp.asarray(pts))))
    d = np.concatenate(chunks)[:n]
    out = np.zeros_like(d)
    out[order] = d
    return out


def bn(args) -> None:
    from lcpr_jax.data.pipeline import ensure_caches
    from lcpr_jax.evaluation.run import random_variables
    from lcpr_jax.models import build_model
    from lcpr_jax.retrieval import metrics
    from lcpr_jax.runs.checkpoints import load_variables
    from lcpr_jax.runs.config_store import read_config

    loaded = [(c, load_variables(args.workdir, c)) for c in args.checkpoint]
    config = read_config(args.workdir)
    model = build_model(config.model)
    untrained = random_variables(model, config.data, int(config.seed))
    caches = dict(zip(args.sequences, ensure_caches(config.data, args.sequences), strict=True))
    e = config.eval
    rows = {}
    nets = [(f"trained {c}", v) for c, (_, v) in loaded] + [("untrained", untrained)]
    for name, variables in nets:
        for mode in args.modes:
            for seq, cache in caches.items():
                t0 = time.time()
                d = _descriptors(
                    model, variables, cache, config.data, mode == "train", args.batch, args.seed
                )
                r = metrics.loop_closure_pr(
                    d, np.asarray(cache.positions), float(e.d_pos), int(e.min_gap)
                )
                row = {
                    "max_f1": round(float(r.max_f1), 3),
                    "r_at_100p": round(float(r.recall_at_100_precision), 3),
                    "r_at_1": round(float(r.recall_at["1"]), 3),
                    "revisits": int(r.num_revisits),
                    "seconds": round(time.time() - t0, 1),
                }
                rows[f"{name} {mode}-mode {seq}"] = row
                print(f"{name:14s} {mode:5s}-mode {seq}: {row}", flush=True)
    out = Path(args.out or Path(args.workdir) / "bn_check.json")
    out.write_text(
        json.dumps({"checkpoint": args.checkpoint, "batch": args.batch, "rows": rows}, indent=1)
    )
    print(f"wrote {out}")


def checkpoints(args) -> None:
    from absl import logging
    from scipy.stats import spearmanr

    from lcpr_jax.data.pipeline import ensure_caches
    from lcpr_jax.embed import embed_sequence
    from lcpr_jax.evaluation.run import _network_forward
    from lcpr_jax.models import build_model
    from lcpr_jax.retrieval import metrics
    from lcpr_jax.runs.average import kept_steps
    from lcpr_jax.runs.config_store import read_config
    from lcpr_jax.train.metrics_log import read_metrics

    logging.set_verbosity(logging.ERROR)  # Orbax notes on every restore
    workdir = Path(args.workdir)
    config = read_config(workdir)
    steps = kept_steps(workdir)
    val = {r["step"]: r["val_max_f1"] for r in read_metrics(workdir) if "val_max_f1" in r}
    model = build_model(config.model)
    forward = _network_forward(model, False)
    caches = dict(zip(args.sequences, ensure_caches(config.data, args.sequences), strict=True))
    e = config.eval
    rows = []
    for step in steps:
        _, variables = _load_checkpoint(workdir, str(step))
        row = {"step": step, "val_max_f1": val.get(step)}
        for seq, cache in caches.items():
            t0 = time.time()
            d = embed_sequence(
                None, variables, cache, config.data, int(e.batch_size), False, forward=forward
            )["full"]
            r = metrics.loop_closure_pr(
                d, np.asarray(cache.positions), float(e.d_pos), int(e.min_gap)
            )
            row[seq] = {
                "max_f1": round(float(r.max_f1), 3),
                "r_at_100p": round(float(r.recall_at_100_precision), 3),
                "r_at_1": round(float(r.recall_at["1"]), 3),
                "seconds": round(time.time() - t0, 1),
            }
        rows.append(row)
        print(json.dumps(row), flush=True)
    scored = [r for r in rows if r["val_max_f1"] is not None]
    agreement = {}
    for seq in args.sequences:
        a = [r["val_max_f1"] for r in scored]
        b = [r[seq]["max_f1"] for r in scored]
        top_val = scored[int(np.argmax(a))]["step"] if scored else None
        top_seq = scored[int(np.argmax(b))]["step"] if scored else None
        rho = float(spearmanr(a, b).statistic) if len(scored) > 2 else None
        agreement[seq] = {"spearman": rho, "best_by_val": top_val, "best_on_seq": top_seq}
        print(
            f"{seq}: Spearman(val, {seq}) {rho}, best by val step {top_val}, best on {seq} "
            f"step {top_seq}"
        )
    out = Path(args.out or workdir / "checkpoints_check.json")
    out.write_text(json.dumps({"rows": rows, "agreement": agreement}, indent=1))
    print(f"wrote {out}")


def _headings(positions: np.ndarray) -> np.ndarray:
    """Direction of travel (radians) at each of `[N, 2]` positions in time order (the cache
    keeps no orientations; a car drives where it points)."""
    step = np.gradient(positions, axis=0)
    return np.arctan2(step[:, 1], step[:, 0])


def mistakes(args) -> None:
    from absl import logging

    from lcpr_jax.data.pipeline import ensure_caches
    from lcpr_jax.embed import embed_sequence
    from lcpr_jax.evaluation.run import _network_forward
    from lcpr_jax.models import build_model
    from lcpr_jax.retrieval import metrics
    from lcpr_jax.retrieval.search import loop_top_k

    logging.set_verbosity(logging.ERROR)  # Orbax notes on every restore
    workdir = Path(args.workdir)
    step = args.checkpoint
    config, variables = _load_checkpoint(workdir, step)
    e = config.eval
    d_pos, min_gap = float(e.d_pos), int(e.min_gap)
    (cache,) = ensure_caches(config.data, [args.sequence])
    model = build_model(config.model)
    desc = embed_sequence(
        None,
        variables,
        cache,
        config.data,
        int(e.batch_size),
        False,
        forward=_network_forward(model, False),
    )["full"]
    pos = np.asarray(cache.positions)[:, :2]
    neighbours = loop_top_k(desc, 1, min_gap)
    result = metrics.loop_closure_pr(desc, pos, d_pos, min_gap)
    revisit = metrics.loop_revisits(pos, d_pos, min_gap)
    # Each revisit's nearest older frame: how far, and how differently headed.
    yaw = _headings(pos)
    gaps, turns = [], []
    for q in np.flatnonzero(revisit):
        dist = np.linalg.norm(pos[: q - min_gap + 1] - pos[q], axis=1)
        j = int(np.argmin(dist))
        gaps.append(float(dist[j]))
        turns.append(float(np.degrees(abs(np.angle(np.exp(1j * (yaw[q] - yaw[j])))))))
    valid = neighbours.db_sizes > 0
    match = neighbours.indices[:, 0]
    apart = np.where(valid, np.linalg.norm(pos[np.maximum(match, 0)] - pos, axis=1), np.inf)
    accepted = valid & (neighbours.distances[:, 0] <= result.threshold_at_max_f1)
    false_pos = accepted & (apart > d_pos)
    out = {
        "sequence": args.sequence,
        "checkpoint": step,
        "max_f1": round(result.max_f1, 3),
        "queries": int(valid.sum()),
        "revisits": int(revisit.sum()),
        "revisit_gap_m_p50_p90": [round(float(v), 2) for v in np.percentile(gaps, [50, 90])],
        "revisits_within_30_deg": int(np.sum(np.array(turns) < 30)),
        "revisits_matched_first": int(np.sum(revisit & valid & (apart <= d_pos))),
        "accepted": int(accepted.sum()),
        "false_positives_m": sorted(round(float(v), 1) for v in apart[false_pos]),
    }
    near = sum(v <= 50 for v in out["false_positives_m"])
    print(json.dumps(out))
    print(
        f"{args.sequence}: max F1 {out['max_f1']}; {out['revisits_matched_first']} of "
        f"{out['revisits']} revisits matched first; {len(out['false_positives_m'])} false "
        f"positives at the max-F1 threshold, {near} of them within 50 m of the query"
    )
    file = Path(args.out or workdir / "mistakes.json")
    file.write_text(json.dumps(out, indent=1))
    print(f"wrote {file}")


def postprocess(args) -> None:
    from absl import logging

    from lcpr_jax.data.pipeline import ensure_caches
    from lcpr_jax.embed import embed_sequence
    from lcpr_jax.evaluation.run import _network_forward
    from lcpr_jax.models import build_model
    from lcpr_jax.retrieval import metrics
    from lcpr_jax.retrieval.whitening import fit_whitening
    from lcpr_jax.runs.average import average_variables
    from lcpr_jax.runs.config_store import read_config

    logging.set_verbosity(logging.ERROR)  # Orbax notes on every restore
    workdir = Path(args.workdir)
    config = read_config(workdir)
    e = config.eval
    model = build_model(config.model)
    forward = _network_forward(model, False)
    names = [args.train_sequence, *args.sequences]
    caches = dict(zip(names, ensure_caches(config.data, names), strict=True))

    def score(d, seq):
        r = metrics.loop_closure_pr(d, caches[seq].positions, float(e.d_pos), int(e.min_gap))
        return {
            "max_f1": round(float(r.max_f1), 3),
            "r_at_100p": round(float(r.recall_at_100_precision), 3),
            "r_at_1": round(float(r.recall_at["1"]), 3),
        }

    def scored_variants(descs):
        """{sequence: {variant: scores}} of {sequence: [N, D]} (the training one included)."""
        whitenings = {
            f"power {power} dims {dims or 'all'}": fit_whitening(
                descs[args.train_sequence], power, dims
            )
            for power in args.powers
            for dims in args.dims
        }
        return {
            seq: {"raw": score(descs[seq], seq)}
            | {name: score(w(descs[seq]), seq) for name, w in whitenings.items()}
            for seq in args.sequences
        }

    def embed(variables):
        return {
            n: embed_sequence(
                None, variables, c, config.data, int(e.batch_size), False, forward=forward
            )["full"]
            for n, c in caches.items()
        }

    def report(name, row):
        rows[name] = row
        brief = {s: {v: r["max_f1"] for v, r in per.items()} for s, per in row.items()}
        print(json.dumps({"checkpoint": name, "max_f1": brief}), flush=True)

    rows, descs_all, loaded = {}, [], []
    for step in args.checkpoint:
        _, variables = _load_checkpoint(workdir, step)
        loaded.append(variables)
        descs_all.append(embed(variables))
        report(step, scored_variants(descs_all[-1]))
    if len(args.checkpoint) > 1:
        joined = "+".join(args.checkpoint)
        concatenated = {n: np.concatenate([d[n] for d in descs_all], 1) for n in names}
        report(f"ensemble {joined}", scored_variants(concatenated))
        # One network instead of several forwards (lcpr_jax/runs/average.py).
        report(f"weight average {joined}", scored_variants(embed(average_variables(loaded))))
    out = Path(args.out or workdir / "postprocess.json")
    meta = {"train_sequence": args.train_sequence, "sequences": args.sequences}
    out.write_text(json.dumps({**meta, "rows": rows}, indent=1))
    print(f"wrote {out}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    a = sub.add_parser("point-branch")
    a.add_argument("--demo", required=True)
    a.add_argument("--out", required=True)
    a.add_argument("--checkpoint", default="best")
    b = sub.add_parser("bn")
    b.add_argument("--workdir", required=True)
    b.add_argument("--sequences", nargs="+", default=["05", "06"])
    b.add_argument(
        "--checkpoint", nargs="*", default=["best"], help="best, latest, step folders (or none)"
    )
    b.add_argument("--modes", nargs="+", default=["eval", "train"], choices=["eval", "train"])
    b.add_argument("--batch", type=int, default=32, help="frames a train-mode batch (8 x 4)")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--out", default="")
    c = sub.add_parser("checkpoints")
    c.add_argument("--workdir", required=True)
    c.add_argument("--sequences", nargs="+", default=["06"])
    c.add_argument("--out", default="")
    m = sub.add_parser("mistakes")
    m.add_argument("--workdir", required=True)
    m.add_argument("--sequence", default="06")
    m.add_argument("--checkpoint", default="latest", help="best, latest or a step folder")
    m.add_argument("--out", default="")
    w = sub.add_parser("postprocess")
    w.add_argument("--workdir", required=True)
    w.add_argument("--checkpoint", nargs="+", default=["latest"], help="best, latest, steps")
    w.add_argument("--train-sequence", default="05-train", help="fits the whitening")
    w.add_argument("--sequences", nargs="+", default=["05-val", "06"], help="scored")
    w.add_argument("--powers", type=float, nargs="+", default=[-0.5, -0.25])
    w.add_argument("--dims", type=int, nargs="+", default=[0, 128], help="0: all")
    w.add_argument("--out", default="")
    args = p.parse_args(argv)
    commands = {
        "point-branch": point_branch,
        "bn": bn,
        "checkpoints": checkpoints,
        "mistakes": mistakes,
        "postprocess": postprocess,
    }
    from lcpr_jax.errors import LcprError

    try:
        commands[args.command](args)
    except LcprError as err:  # a workdir without a run, a sequence not prepared: one line
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
