"""Milliseconds a query of geometric verification, the current path beside the old one.

  python bench/bench_verify.py [--data data/synthetic] [--sequence 02] [--queries 60]
                               [--top-k 3] [--repeats 2] [--save-scans FILE.npz]

Reads one KITTI-format sequence (the demo's evaluation town by default: `make demo` makes
it), downsamples every scan with normals as the verification cache does (timed apart: it is
made once by prepare), and verifies `--queries` revisiting frames against their top k
candidates, two kinds of candidate lists:
  scan_context: Scan Context's loop-protocol top k (nearly all true loops: the costly case,
    every pair goes through both ICP rounds);
  shuffled: k frames picked at random among those at least min_gap older (mostly wrong
    places, as a weak descriptor proposes them).
Paths, run alternately `--repeats` times in one process (timings on a shared machine drift):
  old: the registration of commit f7571c5, copied below: per pair, Scan Context of both
    scans, Open3D clouds, the coarse grid, 10 + 10 ICP iterations, every top-k candidate
    registered, the information matrix of each accepted one;
  new: verified_search.verify_neighbours at default settings (each frame prepared once,
    fine round on structure points and a quarter of the ground, 5 iterations, stop at the
    first candidate reaching verify.DEFAULT_STOP_FITNESS, information of the chosen one);
  new, all k: the same registering every top-k candidate (eval.verify_stop_fitness=0).
Prints a table (wall ms a query: registration, reading, preparing; the process CPU ms a
query, all threads, which a busy machine inflates far less than wall time; accepted true /
wrong loops, pose error of accepted true loops against the ground truth) and one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from bench_args import count

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

D_POS = 5.0
MIN_GAP = 50


def old_register(query, candidate, voxel=0.6, min_fitness=0.3):
    """verify.register as of commit f7571c5 (T, fitness), kept here as the baseline."""
    import open3d as o3d

    from lcpr_jax.evaluation import verify

    reg = o3d.pipelines.registration
    query, candidate = np.asarray(query), np.asarray(candidate)
    init = verify.yaw_matrix(verify.initial_yaw(query[:, :3], candidate[:, :3]))
    src = verify._cloud(query, True, voxel)
    tgt = verify._cloud(candidate, True, voxel)
    plane = reg.TransformationEstimationPointToPlane()
    stop = reg.ICPConvergenceCriteria(max_iteration=10)
    coarse_src, coarse_tgt = src.voxel_down_sample(2 * voxel), tgt.voxel_down_sample(2 * voxel)
    T = reg.registration_icp(coarse_src, coarse_tgt, 2.0, init, plane, stop).transformation
    coarse = reg.evaluate_registration(verify._structure(coarse_src), coarse_tgt, 2 * voxel, T)
    if coarse.fitness < min_fitness:
        return np.array(T), float(coarse.fitness)
    T = reg.registration_icp(src, tgt, 0.6, T, plane, stop).transformation
    result = reg.evaluate_registration(verify._structure(src), tgt, 0.3, T)
    if result.fitness >= min_fitness:
        reg.get_information_matrix_from_point_clouds(src, tgt, 0.3, T)
    return np.array(T), float(result.fitness)


def old_verify(cands, scans, min_fitness=0.3):
    """Per query: (match or -1, T, registration s, reading s), best fitness among the top k."""
    out = []
    for q, row in cands:
        t0 = time.perf_counter()
        query = scans.scan(q)
        cand_scans = [scans.scan(c) for c in row]
        t1 = time.perf_counter()
        results = [old_register(query, s, min_fitness=min_fitness) for s in cand_scans]
        t2 = time.perf_counter()
        best = max(range(len(row)), key=lambda i: results[i][1])
        ok = results[best][1] >= min_fitness
        out.append((row[best] if ok else -1, results[best][0], t2 - t1, t1 - t0))
    return out


def new_verify(cands, scans, stop_fitness):
    """verify_neighbours over the same lists: (matches, transforms, verify_ms)."""
    from lcpr_jax.evaluation import verify
    from lcpr_jax.evaluation.verified_search import ScanIndex, verify_neighbours
    from lcpr_jax.retrieval.search import Neighbours

    idx = np.array([row for _, row in cands])
    queries = np.array([q for q, _ in cands])
    # Rows of the queries' index are the queries; candidates index the whole sequence.
    q_index = _Rows(scans, queries)
    nb = Neighbours(idx, np.zeros(idx.shape), np.full(len(idx), len(scans)))
    out = verify_neighbours(
        nb, q_index, ScanIndex([scans]), idx.shape[1], verify.DEFAULT_FITNESS, scans.voxel,
        stop_fitness,
    )  # fmt: skip
    match = np.where(np.isfinite(out.neighbours.distances[:, 0]), out.neighbours.indices[:, 0], -1)
    return match, out.transforms, out.verify_ms


class _Rows:
    """A ScanIndex-like view of some frames of a VerifyScans."""

    def __init__(self, scans, rows):
        self.scans, self.rows = scans, np.asarray(rows)
        self.poses = scans.poses[self.rows]

    def __len__(self):
        return len(self.rows)

    def scan(self, row):
        return self.scans.scan(int(self.rows[row]))


def load_scans(data, sequence, save):
    from lcpr_jax.data.kitti import read_kitti_sequence
    from lcpr_jax.data.verify_cache import VerifyScans, downsample_with_normals

    if save and Path(save).is_file():
        z = np.load(save)
        return VerifyScans(z["points"], z["offsets"], z["poses"], float(z["voxel"])), None
    seq = read_kitti_sequence(data, sequence, read_images=False)
    t0 = time.perf_counter()
    parts = [downsample_with_normals(seq.read_scan(f.scan_path), 0.6) for f in seq.frames]
    build_ms = 1e3 * (time.perf_counter() - t0) / len(parts)
    offsets = np.concatenate([[0], np.cumsum([len(p) for p in parts])]).astype(np.int64)
    scans = VerifyScans(np.concatenate(parts), offsets, seq.extra["lidar_poses"], 0.6)
    if save:
        np.savez(save, points=scans.points, offsets=offsets, poses=scans.poses, voxel=0.6)
    return scans, build_ms


def candidate_lists(scans, num_queries, top_k, seed=0):
    from lcpr_jax.handcrafted import scan_context as sc

    descs = np.stack([sc.describe(scans.scan(i)[:, :3]) for i in range(len(scans))])
    nb = sc.loop_neighbours(descs, MIN_GAP)
    pos = scans.poses[:, :3, 3]
    rng = np.random.default_rng(seed)
    # Queries that revisit: a frame within D_POS at least MIN_GAP frames earlier.
    revisits = [
        i
        for i in range(MIN_GAP, len(scans))
        if (np.linalg.norm(pos[: i - MIN_GAP + 1] - pos[i], axis=1) <= D_POS).any()
    ]
    queries = np.sort(rng.choice(revisits, min(num_queries, len(revisits)), replace=False))
    lists = {
        "scan_context": [(int(q), [int(c) for c in nb.indices[q, :top_k]]) for q in queries],
        "shuffled": [
            (int(q), [int(c) for c in rng.choice(q - MIN_GAP + 1, top_k, replace=False)])
            for q in queries
        ],
    }
    return lists


def score(scans, cands, matches, transforms):
    """Accepted true / wrong loops and the pose error of the true ones."""
    from lcpr_jax.evaluation import verify

    pos, poses = scans.poses[:, :3, 3], scans.poses
    t_err, y_err, true, wrong = [], [], 0, 0
    for (q, _), m, T in zip(cands, matches, transforms, strict=True):
        if m < 0:
            continue
        if np.linalg.norm(pos[m] - pos[q]) > D_POS:
            wrong += 1
            continue
        true += 1
        t, y = verify.pose_error(T, np.linalg.inv(poses[m]) @ poses[q])
        t_err.append(t)
        y_err.append(y)

    def stat(v):
        return [round(float(np.median(v)), 3), round(float(np.percentile(v, 95)), 3)] if v else None

    return {
        "accepted_true": true,
        "accepted_wrong": wrong,
        "t_m": stat(t_err),
        "yaw_deg": stat(y_err),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/synthetic", help="KITTI-format root")
    parser.add_argument("--sequence", default="02")
    parser.add_argument("--queries", type=count, default=60)
    parser.add_argument("--top-k", type=count, default=3)
    parser.add_argument("--repeats", type=count, default=2, help="alternated runs of each path")
    parser.add_argument("--save-scans", default=None, help="npz of the downsampled scans")
    args = parser.parse_args()
    from lcpr_jax.evaluation import verify

    scans, build_ms = load_scans(args.data, args.sequence, args.save_scans)
    lists = candidate_lists(scans, args.queries, args.top_k)
    rows = []
    for kind, cands in lists.items():
        runs = {"old": [], "new": [], "new, all k": []}
        for _ in range(args.repeats):
            cpu = time.process_time()
            old = old_verify(cands, scans)
            cpu = 1e3 * (time.process_time() - cpu) / len(cands)
            reg = np.mean([o[2] for o in old]) * 1e3
            read = np.mean([o[3] for o in old]) * 1e3
            ms = {"registration": reg, "reading": read, "preparing": 0.0, "cpu": cpu}
            runs["old"].append((ms, old))
            for name, stop in (("new", verify.DEFAULT_STOP_FITNESS), ("new, all k", None)):
                cpu = time.process_time()
                match, transforms, ms = new_verify(cands, scans, stop)
                ms["cpu"] = 1e3 * (time.process_time() - cpu) / len(cands)
                runs[name].append((ms, (match, transforms)))
        for name, reps in runs.items():
            ms = {k: float(np.median([r[0][k] for r in reps])) for k in reps[0][0]}
            if name == "old":
                res = reps[-1][1]
                quality = score(scans, cands, [o[0] for o in res], [o[1] for o in res])
            else:
                quality = score(scans, cands, *reps[-1][1])
            rows.append(
                {
                    "candidates": kind,
                    "path": name,
                    **{f"{k}_ms": round(v, 1) for k, v in ms.items()},
                    "total_ms": round(sum(v for k, v in ms.items() if k != "cpu"), 1),
                    "queries": len(cands),
                    **quality,
                }
            )
    old_total = {r["candidates"]: r["total_ms"] for r in rows if r["path"] == "old"}
    old_cpu = {r["candidates"]: r["cpu_ms"] for r in rows if r["path"] == "old"}
    for r in rows:
        r["speedup"] = round(old_total[r["candidates"]] / max(r["total_ms"], 1e-9), 2)
        r["cpu_speedup"] = round(old_cpu[r["candidates"]] / max(r["cpu_ms"], 1e-9), 2)
    load = os.getloadavg()[0]
    print(
        f"verification, {args.sequence} of {args.data}, top {args.top_k}, {len(scans)} frames, "
        f"load average {load:.1f}; downsampling (the cache, once): "
        f"{'-' if build_ms is None else f'{build_ms:.0f}'} ms a frame"
    )
    print(
        "| candidates | path | registration ms | reading ms | preparing ms | total ms | "
        "speedup | CPU ms | CPU speedup | true / wrong accepted | t err m (median, p95) | "
        "yaw err deg |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['candidates']} | {r['path']} | {r['registration_ms']} | {r['reading_ms']} | "
            f"{r['preparing_ms']} | {r['total_ms']} | {r['speedup']} | {r['cpu_ms']} | "
            f"{r['cpu_speedup']} | "
            f"{r['accepted_true']} / {r['accepted_wrong']} | {r['t_m']} | {r['yaw_deg']} |"
        )
    print(
        json.dumps(
            {
                "bench": "verify",
                "sequence": args.sequence,
                "top_k": args.top_k,
                "load_average": round(load, 2),
                "downsample_ms_a_frame": build_ms,
                "rows": rows,
                "target_ms": 100,
            }
        )
    )


if __name__ == "__main__":
    main()
