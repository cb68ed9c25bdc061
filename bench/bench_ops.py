"""Times this project's FPS and kNN against Open3D, SciPy and PyTorch on the same clouds.

    .venv/bin/python bench/bench_ops.py [--rounds 5] [--points 8192 --samples 512 --k 32]

Clouds are the KITTI sample scans of ../shared/data when they are there (random subsets,
divided by 50 as the network sees them), else Gaussian blobs. Prints a table (ms per cloud:
median and minimum over rounds in which the methods alternate; on a busy machine the minimum
is the better estimate of the unloaded cost; the minimum CPU time of this process, all its
threads, is the steadiest one there) and one JSON line. Open3D and PyTorch rows are
left out where those packages are not installed, and the jaxkd row (a kd-tree in pure JAX,
`pip install jaxkd`) where it is not. The second grouping stage's shape is
`--points 512 --samples 256`. (jaxknn, the other JAX kd-tree on the package index, needs
Python >= 3.12 and does not install here.)
"""

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from bench_args import count
from scipy.spatial import cKDTree

from lcpr_jax.ops import farthest_point_sample, knn_indices

KITTI = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "kitti" / "00" / "velodyne"


def load_clouds(num_clouds: int, num_points: int, seed: int = 0) -> tuple[np.ndarray, str]:
    """float32 `[num_clouds, num_points, 3]` and where they came from."""
    rng = np.random.default_rng(seed)
    scans = [np.fromfile(f, np.float32).reshape(-1, 4)[:, :3] for f in sorted(KITTI.glob("*.bin"))]
    if not scans:
        blobs = rng.normal(size=(num_clouds, num_points, 3)) * rng.uniform(0.2, 1.0, (1, 1, 3))
        return blobs.astype(np.float32), "gaussian"
    clouds = []
    for i in range(num_clouds):
        scan = scans[i % len(scans)]
        clouds.append(scan[np.sort(rng.choice(len(scan), num_points, replace=False))] / 50.0)
    return np.stack(clouds).astype(np.float32), "kitti/00 scans / 50"


def torch_fps(points, num_samples: int):
    """A plain PyTorch FPS loop (the usual PointNet++ reference): `[B, N, 3]` -> `[B, S]`."""
    import torch

    # One thread: on a busy 2-core machine torch's OpenMP workers spin and run ~8x slower.
    torch.set_num_threads(1)
    batch, n, _ = points.shape
    idx = torch.zeros(batch, num_samples, dtype=torch.long)
    min_dist = torch.full((batch, n), float("inf"))
    last = torch.zeros(batch, dtype=torch.long)
    rows = torch.arange(batch)
    for i in range(1, num_samples):
        d = ((points - points[rows, last][:, None]) ** 2).sum(-1)
        min_dist = torch.minimum(min_dist, d)
        last = torch.argmax(min_dist, dim=1)
        idx[:, i] = last
    return idx


def make_methods(clouds: np.ndarray, centres: np.ndarray, num_samples: int, k: int):
    """name -> (kind, zero-argument callable doing the whole batch)."""
    import open3d as o3d
    import torch

    pts_j, cen_j = jnp.asarray(clouds), jnp.asarray(centres)
    pts_t = torch.from_numpy(clouds)
    legacy = [
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(c.astype(np.float64))) for c in clouds
    ]
    dev = o3d.core.Device("CPU:0")
    pts_o3d = [o3d.core.Tensor(c, device=dev) for c in clouds]
    cen_o3d = [o3d.core.Tensor(c, device=dev) for c in centres]

    def o3d_knn():
        for p, q in zip(pts_o3d, cen_o3d, strict=True):
            nns = o3d.core.nns.NearestNeighborSearch(p)
            nns.knn_index()
            nns.knn_search(q, k)

    methods = {
        "lcpr_jax FPS (jit)": (
            "fps",
            lambda: farthest_point_sample(pts_j, num_samples).block_until_ready(),
        ),
        "Open3D farthest_point_down_sample": (
            "fps",
            lambda: [c.farthest_point_down_sample(num_samples) for c in legacy],
        ),
        "PyTorch FPS loop (1 thread)": ("fps", lambda: torch_fps(pts_t, num_samples)),
        "lcpr_jax kNN (jit)": ("knn", lambda: knn_indices(cen_j, pts_j, k).block_until_ready()),
        "SciPy cKDTree build+query": (
            "knn",
            lambda: [cKDTree(p).query(q, k=k) for p, q in zip(clouds, centres, strict=True)],
        ),
        "Open3D core.nns knn (build+search)": ("knn", o3d_knn),
    }
    try:  # the kd-tree of the package index (pure JAX), an anchor only
        import jaxkd

        kd = jax.jit(jax.vmap(lambda p, q: jaxkd.build_and_query(p, q, k=k)[0]))
        methods["jaxkd build_and_query (jit, vmap)"] = (
            "knn",
            lambda: kd(pts_j, cen_j).block_until_ready(),
        )
    except ImportError:
        pass
    return methods


def time_batch(clouds, centres, num_samples, k, rounds):
    """(kind, median, min, min CPU) ms per cloud of each method, alternating methods in a round.

    The CPU time is this process's (all its threads), the steadier figure on a shared
    machine: other jobs stretch the wall clock, not the work done.
    """
    methods = make_methods(clouds, centres, num_samples, k)
    for _, fn in methods.values():
        fn()  # compile / warm up
    samples = {name: [] for name in methods}
    cpu = {name: [] for name in methods}
    for _ in range(rounds):
        for name, (_, fn) in methods.items():
            start, start_cpu = time.perf_counter(), time.process_time()
            fn()
            cpu[name].append((time.process_time() - start_cpu) * 1e3 / len(clouds))
            samples[name].append((time.perf_counter() - start) * 1e3 / len(clouds))
    return {
        name: (methods[name][0], statistics.median(v), min(v), min(cpu[name]))
        for name, v in samples.items()
    }


def numpy_fps(points: np.ndarray, num_samples: int) -> np.ndarray:
    """The documented FPS rule as a plain NumPy loop: `[N, 3]` -> `[S]`."""
    x, y, z = (np.ascontiguousarray(points[:, i]) for i in range(3))
    min_dist = np.full(len(points), np.inf, np.float32)
    picked = [0]
    for _ in range(1, num_samples):
        last = picked[-1]
        dx, dy, dz = x - x[last], y - y[last], z - z[last]
        min_dist = np.minimum(min_dist, dx * dx + dy * dy + dz * dz)
        picked.append(int(np.argmax(min_dist)))
    return np.array(picked)


def check_exact(clouds, centres, num_samples, k) -> dict:
    """kNN distances equal cKDTree's (float64) to float32 rounding; FPS equals the NumPy loop."""
    got = np.asarray(knn_indices(jnp.asarray(centres), jnp.asarray(clouds), k))
    ok = True
    for p, q, g in zip(clouds, centres, got, strict=True):
        want, _ = cKDTree(p.astype(np.float64)).query(q.astype(np.float64), k=k)
        mine = np.linalg.norm(p[g].astype(np.float64) - q[:, None].astype(np.float64), axis=-1)
        ok &= bool(np.allclose(mine, want, rtol=1e-6, atol=1e-7))
    fps = np.asarray(farthest_point_sample(jnp.asarray(clouds[:2]), num_samples))
    same = all(
        np.array_equal(f, numpy_fps(c, num_samples)) for f, c in zip(fps, clouds, strict=False)
    )
    return {"knn_matches_ckdtree": ok, "fps_matches_numpy": same}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=count, default=8192)
    parser.add_argument("--samples", type=count, default=512)
    parser.add_argument("--k", type=count, default=32)
    parser.add_argument("--batches", type=count, nargs="+", default=[1, 16])
    parser.add_argument("--rounds", type=count, default=5)
    args = parser.parse_args()

    all_clouds, source = load_clouds(max(args.batches), args.points)
    # kNN queries are the FPS centres, as in the network's first grouping stage.
    centre_idx = np.asarray(farthest_point_sample(jnp.asarray(all_clouds), args.samples))
    all_centres = np.take_along_axis(all_clouds, centre_idx[..., None], axis=1)
    print(
        f"{args.points} points -> {args.samples} centres, k={args.k}; clouds: {source}; "
        f"jax {jax.__version__} on {jax.devices()[0].platform}, {os.cpu_count()} CPUs, "
        f"load {os.getloadavg()[0]:.1f}; ms per cloud over {args.rounds} alternated rounds"
    )
    result = {"points": args.points, "samples": args.samples, "k": args.k, "source": source}
    result["cpus"], result["load"] = os.cpu_count(), round(os.getloadavg()[0], 1)
    result.update(check_exact(all_clouds, all_centres, args.samples, args.k))
    for batch in args.batches:
        times = time_batch(
            all_clouds[:batch], all_centres[:batch], args.samples, args.k, args.rounds
        )
        # Ratios against Open3D's FPS (the lcpr_jax FPS row where Open3D is absent) and cKDTree.
        fps_base = times.get("Open3D farthest_point_down_sample", times["lcpr_jax FPS (jit)"])
        base = {"fps": fps_base, "knn": times["SciPy cKDTree build+query"]}
        print(f"\nbatch {batch}")
        print(
            f"{'method':36s} {'median':>8s} {'min':>8s} {'min CPU':>8s} "
            f"{'speed-up vs Open3D FPS / cKDTree (median, min, CPU)':>44s}"
        )
        for name, (kind, med, low, cpu) in times.items():
            b = base[kind]
            ratio = f"{b[1] / med:.2f}x ({b[2] / low:.2f}x, CPU {b[3] / cpu:.2f}x)"
            print(f"{name:36s} {med:8.2f} {low:8.2f} {cpu:8.2f} {ratio:>44s}")
        result[f"batch{batch}"] = {
            name: {"median_ms": round(med, 3), "min_ms": round(low, 3), "min_cpu_ms": round(cpu, 3)}
            for name, (_, med, low, cpu) in times.items()
        }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
