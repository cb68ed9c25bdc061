"""Every verified loop closure of a sequence as a pose-graph edge file.

  python -m lcpr_jax.evaluation.loops --workdir DIR --sequence 02 --out loops.g2o
  python -m lcpr_jax.evaluation.loops --workdir DIR --sequence 02 --out loops.csv --format csv

The run's checkpoint describes every cached frame; each frame's top candidates at least
eval.min_gap frames older (sequence means when eval.sequence_length > 1) are registered to it
in the descriptor's order until one reaches eval.verify_stop_fitness, and the best one
passing eval.verify_fitness (lowest verify.loop_distance, eval.verify_translation_weight)
becomes an edge match -> query (what LoopDetector.add returns,
frame by frame, on the same inputs).

Every edge needs the relative pose the registration finds, so this tool always verifies:
a run whose eval.verify_top_k is 0 (off, as in evaluate.py's rows) has its best candidate
registered (verify_top_k 1), with a note saying so.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from lcpr_jax.errors import LcprError, writable_file
from lcpr_jax.evaluation import pose_graph, sequence, verify
from lcpr_jax.evaluation.loop_rows import verify_options
from lcpr_jax.evaluation.pose_graph import Loop
from lcpr_jax.evaluation.verified_search import ScanIndex, verify_neighbours
from lcpr_jax.retrieval.eval_settings import check_eval_settings, check_loop_length
from lcpr_jax.retrieval.search import loop_top_k

NUM_CANDIDATES = 10


def settings(eval_config) -> dict:
    """Verification settings of an eval section, with the defaults for older configs
    (ConfigError naming a value out of its range)."""
    e = eval_config
    check_eval_settings(e)
    return {
        # An edge needs a relative pose: verification cannot be off here (module docstring).
        "top_k": max(int(e.get("verify_top_k", 3)), 1),
        "min_fitness": float(e.get("verify_fitness", verify.DEFAULT_FITNESS)),
        "voxel": float(e.get("verify_voxel", verify.DEFAULT_VOXEL)),
        "sequence_length": int(e.get("sequence_length", 0)),
        "min_gap": int(e.get("min_gap", 50)),
        **verify_options(e),
    }


def loops_from_descriptors(descriptors, scans, options: dict) -> list[Loop]:
    """Accepted loops of one sequence.

    Args:
      descriptors: float `[N, D]` in time order.
      scans: VerifyScans of the sequence (data/verify_cache.py).
      options: as `settings` returns.
    """
    descs = np.asarray(descriptors)
    k = max(NUM_CANDIDATES, options["top_k"])
    if options["sequence_length"] > 1:
        dist = sequence.diagonal_mean(
            sequence.descriptor_matrix(descs, descs), options["sequence_length"]
        )
        nb = sequence.matrix_neighbours(dist, k, options["min_gap"])
    else:
        nb = loop_top_k(descs, k, options["min_gap"])
    index = ScanIndex([scans])
    out = verify_neighbours(
        nb,
        index,
        index,
        options["top_k"],
        options["min_fitness"],
        options["voxel"],
        options["stop_fitness"],
        options["max_sc_distance"],
        options["translation_weight"],
        options["min_constraint"],
    )
    loops = []
    for q in np.flatnonzero(np.isfinite(out.neighbours.distances[:, 0])):
        match = int(out.neighbours.indices[q, 0])
        desc_dist = float(nb.distances[q][nb.indices[q] == match][0])
        loops.append(
            Loop(
                int(q),
                match,
                desc_dist,
                float(out.fitness[q]),
                out.transforms[q],
                out.information[q],
            )
        )
    return loops


def find_loops(workdir, sequence_name: str, checkpoint: str = "best", progress: bool = True):
    """(loops, config) of `sequence_name` with `workdir`'s checkpoint and eval settings."""
    from lcpr_jax.data.pipeline import ensure_caches
    from lcpr_jax.data.verify_cache import open_verify_scans
    from lcpr_jax.embed import embed_sequence
    from lcpr_jax.models import build_model
    from lcpr_jax.runs.checkpoints import load_variables

    config, variables = load_variables(workdir, checkpoint)
    options = settings(config.eval)
    (cache,) = ensure_caches(config.data, [sequence_name], progress)
    # Before the scans are opened and the frames embedded: evaluate.py refuses it too.
    check_loop_length(sequence_name, len(cache), options["min_gap"])
    if int(config.eval.get("verify_top_k", 3)) < options["top_k"]:
        print(
            f"note: {workdir}: eval.verify_top_k={config.eval.verify_top_k} (off) in its "
            "config; registering each frame's best candidate all the same (a pose-graph "
            "edge needs the relative pose)",
            file=sys.stderr,
        )
    scans = open_verify_scans(config.data, {sequence_name: cache}, options["voxel"], progress)
    model = build_model(config.model)
    descs = embed_sequence(model, variables, cache, config.data, config.eval.batch_size, progress)
    return loops_from_descriptors(descs, scans[sequence_name], options), config


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m lcpr_jax.evaluation.loops",
        description="Write every verified loop closure of a sequence as pose-graph edges. "
        "The run's eval settings apply (min_gap, sequence_length, verify_*); verification "
        "is always on, since an edge needs its relative pose: a run whose eval.verify_top_k "
        "is 0 has its best candidate registered.",
    )
    parser.add_argument("--workdir", required=True, help="training workdir (checkpoint, config)")
    parser.add_argument("--sequence", required=True, help="sequence to search, e.g. 02")
    parser.add_argument("--out", required=True, help="output file, e.g. loops.g2o")
    parser.add_argument(
        "--format",
        choices=("g2o", "csv"),
        default="g2o",
        help="g2o: one EDGE_SE3:QUAT line a loop (match -> query); csv: one row a loop "
        "(query, match, distance, fitness, x y z qx qy qz qw) (default: %(default)s)",
    )
    parser.add_argument(
        "--checkpoint",
        default="best",
        help="best | latest | step folder (default: %(default)s)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    args = parser.parse_args(argv)
    try:
        writable_file(args.out, "--out")  # before the loops are searched
        loops, _ = find_loops(args.workdir, args.sequence, args.checkpoint, not args.quiet)
        write = pose_graph.write_csv if args.format == "csv" else pose_graph.write_g2o
        path = write(loops, args.out)
    except LcprError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"{args.sequence}: {len(loops)} loops written to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
