"""Paper-size LCPR descriptor throughput: JAX jit vs the PyTorch reference on the same weights.

  python bench/bench_model.py [--config configs/default.py:paper] [--rounds 3] [--torch_compile]

Cases: the eval-mode forward at batch 1 and 16 and one training step (forward, backward and an
Adam update) at batch 16. The frameworks alternate round by round in one process and each row
reports its median. Rows: `jax` runs its own FPS + kNN inside the compiled forward or step;
`jax cached` is the same network compiled with the FPS / kNN indices computed once for the
bench's inputs (`CachedJaxPointOps`: constants in the executable; its loss, gradients and
descriptors are checked against `jax`'s and the differences printed and put in the JSON as
`jax_cached_*_diff_*`); `torch` is the PyTorch reference with its indices cached the same way
(`CachedPointOps`: a PyTorch pipeline would call compiled sampling kernels, not the
reference's Python FPS loop, whose row is kept as `torch_loop_fps`); `jax FPS+kNN` times JAX's
index work alone. Like with like, the headline ratios `jax_over_torch_*` divide `torch` by
`jax cached` (the same sampling work: none); `jax_sampling_over_torch_*` divide `torch` by
`jax` (the stricter ratio: JAX also samples), `jax_over_torch_loop_fps_*` `torch_loop_fps` by
`jax` (both sample), and `jax_over_torch_compile_*` `torch.compile` of the cached-ops network
by `jax cached` where `--torch_compile` is given and it compiles. The fp32 matmul peak
(4096x1024x1024) of each framework is measured in the same run, before and after the cases;
every row gives GFLOP/s
(XLA's FLOP count of the JAX computation, used for both frameworks), its fraction of that
peak, and the peak resident memory (RSS) of the process while the case ran.

Profile of the JAX training step (paper size, batch 16, jax 0.10.2 on the 2-core CPU; a
`jax.profiler` trace aggregated per HLO op, mapped to the ops' `op_name`):
- The point stem's backward was most of the step: value_and_grad of PointEmbed alone took
  5.8 s of the 7.3 s step (its forward 0.9 s). The two largest ops were fusions that copy the
  BatchNorm backward's output transposed (`[262144, 128] -> [128, 262144]` and the stage-1
  `[131072, 256]` one) with strided reads, 2.6 s and 2.7 s: XLA's CPU layout pass chose a
  transposed operand for the weight gradient x^T g of the grouped Dense layers. Computing
  that weight gradient as a batched product over 8192-row chunks (`lcpr_jax.ops.matmul`, a
  custom VJP passed to those Dense layers as `dot_general`) removes the copies: the point
  stem's value_and_grad ran 1.5-1.9x faster in alternated runs and the whole step's 1.6x
  (30.1 -> 18.8 s, median of 3 alternated rounds, machine shared), gradients equal up to
  rounding (7.8e-7 of the largest entry).
- The scatter-add transposes of the grouping gathers are not the problem: 150-190 ms a
  stage at batch 16 (the forward gathers 100-120 ms); sorted or segment-sum variants were
  slower.
- After the fix (whole step, machine shared): dots 46 % of the traced time, transposed
  copies 10 % (the largest left: NeXtVLAD's `bn_logits` backward, ~2 %), the rest
  memory-bound passes over the `[B, S, k, C]` neighbourhoods (BatchNorm statistics and
  their backward reductions, ReLU and the max over k: 134 MB a pass at stage 0) and the
  IRFFN / NeXtVLAD elementwise work; FPS and kNN (while loops, no gradient) ~6 %.
- Branch speed3 (issue 18): the other Dense layers (encoders, interaction blocks, IRFFN,
  NeXtVLADs, the image stem's projection) had the same trouble on `[B, T, D]` inputs:
  value_and_grad of one Dense + GELU at b16 took 313 ms (IRFFN fc1, 256 -> 1024 on 16 x 376
  tokens), 149 (NeXtVLAD cluster logits) and 29 (a point-encoder Dense) of CPU time, and
  107, 83 and 17 ms with `rows_matmul` (bit-identical gradients: one chunk). Every Dense
  now uses it (`lcpr_jax/models/dense.py`): the whole step's CPU time fell 8-10 % side by
  side (`bench/compare_forward.py /work/main TREE --train --batch 16`, shared, load 2.3-3.1).
  The step's trace after it (shared): products 54 %, element-wise passes 29 % (mostly the
  grouping stages' `[B, S, k, C]` arrays), copies 6 %, reductions 6 %, gathers and
  scatters 5 %. Taking the max over k before the stages' last BatchNorm + ReLU in train
  mode (exact) changed the step's CPU time by < 1 %: not kept.
- Branch speed5 (issue 18): each grouping stage's last BatchNorm + ReLU + max over k in
  train mode is one custom-VJP function (`lcpr_jax.models.batch_norm.batch_norm_relu_max`):
  the forward is bit-identical, the backward's BatchNorm sums run over `[B, S, C]` and the
  neighbourhood work is two passes (the ties' count, dx). value_and_grad of the tail alone
  261 -> 135 ms CPU (stage 0) and 250 -> 127 (stage 1); the whole step's min CPU time
  4335 -> 4134 and 4664 -> 4325 ms (-5 to -7 %) side by side at load 2.7-3.5, gradients
  within 9.8e-7. The `jax
  cached` row (no FPS / kNN work, like the `torch` row) was within noise of `jax` in the
  training step (3.37 / 3.35 s, shared) and 10 % faster at forward b1. XLA's oneDNN products
  (`--xla_cpu_use_onednn --xla_cpu_experimental_onednn_fusion_type=dot`) reach PyTorch's
  matmul peak (302-309 GFLOP/s against YNNPACK's 266) but abort on products with a fused
  element-wise producer, and `individual_dot` did not speed the step up: no flag is set.
- Measured here with the machine shared (load 14-16), one run: training step b16 JAX 0.59
  frames/s, PyTorch with cached indices 0.37 (1.60x), 0.36 of JAX's matmul peak in the run;
  forward b16 2.33x, b1 10x (PyTorch's two threads lose most under load: take idle figures
  before trusting these ratios).

Profile of the eval forward at batch 1 (the online loop detector's case; paper size, the same
kind of trace, machine shared at load 6-7, so durations are inflated and only shares count):
- The two point stages were half the traced op time (stage 1 ~30 ms, stage 0 ~21 of ~95 ms
  summed over ops). Each stage's grouped product was one YNNPACK fusion: the element-wise
  work on the gathered `[B, S, k, C]` neighbourhood (subtract, BatchNorm, ReLU), the product,
  BatchNorm + ReLU and the max over k; that kernel ran at 50-80 GFLOP/s of CPU time where
  the same product alone ran at ~105. FPS + kNN of both stages: 5.7 ms CPU (FPS 8192 -> 512
  2.1 ms); the two encoders and the interaction stage ~25 % of the op time, the three
  NeXtVLADs ~8 %, IRFFN ~5 %, the image branch's convolutions ~1 %.
- Eval mode now folds each point-stage BatchNorm into its Dense, adds the last offset and
  applies ReLU after the max over k (exact: both are monotone) and takes that max as
  element-wise maxima of halves, which leaves the product a YNNPACK kernel of its own:
  the stages' traced time went 51 -> 26 ms, the whole forward's minimum CPU time 85-93 ->
  77-81 ms at batch 1 and 1777 -> 1554 ms at batch 16 (`bench/compare_forward.py`,
  alternated in one process, load 7-8); descriptors differ by < 1e-7.
- Tried without gain: XLA options per compile (`xla_cpu_experimental_ynn_fusion_type` empty
  runs the stage products 25 % faster but FPS 5x slower; INDIVIDUAL_DOT, a 512-bit vector
  width, the concurrency scheduler: within noise), NeXtVLAD's bn_logits folded with its
  softmax maximum by halves, a stage split in halves for the two cores.

What makes the JAX training step vary (3.7-8.5 s between idle runs; issue 18, branch speed2): XLA's
CPU runtime allocates each step's temporary buffer anew, 3.2 GiB at paper size and batch 16
(`compiled.memory_analysis().temp_size_in_bytes`). glibc's malloc serves a block that large
with a fresh mmap and unmaps it on free, so every step faults its pages in again: ~850 000
minor page faults and 1.2-1.8 s of system time a step (getrusage around one step, 7-9 s wall
at load 3-5), more when the kernel has to reclaim or compact memory first (single steps
with 27 s and 43 s of system time were seen with tcmalloc and with glibc's
`glibc.malloc.hugetlb=1`, which asks for transparent huge pages). glibc's tunables cannot
keep such a block (`mmap_max=0` + a huge `trim_threshold` still faulted 850 000 pages a
step). jemalloc with decay off (`MALLOC_CONF=dirty_decay_ms:-1,muzzy_decay_ms:-1`) keeps the
pages: after the first step 4 000-30 000 faults and 0.00-0.04 s of system time a step.
At load ~2, four processes one after the other: system malloc 4.19-4.29 s and 3.17-3.25 s
a step, jemalloc 3.01-3.15 s and 2.65-3.22 s. `scripts/with_jemalloc.sh` runs a command so
(`make bench` does). PyTorch's step gains as much from it (load ~1.8, one run each: JAX 3.54
-> 2.62 s, PyTorch 3.42 -> 2.40 s), so the ratio stays (0.97x -> 0.92x). Whether the page
faults explain all of the idle spread needs idle reruns. The JSON line's `malloc` says which
allocator ran. At batch 1 the eval forward faults ~500 pages a call with glibc
(1.9 ms of system time) and ~1 with jemalloc (1.0 ms).
"""

import argparse
import json
import statistics
import sys
import threading
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import torch
from bench_args import count, counts

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.malloc_check import malloc_in_use  # noqa: E402
from lcpr_jax.config_file import load_config  # noqa: E402
from lcpr_jax.export.substitute import swapped  # noqa: E402
from lcpr_jax.models import build_model, point_embed  # noqa: E402
from lcpr_jax.models.summary import flops_of  # noqa: E402
from lcpr_jax.ops import farthest_point_sample, gather_points, knn_indices  # noqa: E402
from tests.models.helpers import random_inputs, random_variables  # noqa: E402
from tests.models.torch_helpers import t, torch_net  # noqa: E402
from tests.reference import lcpr_torch  # noqa: E402

LEARNING_RATE = 1e-4


def loss_jax(desc):
    # Tuples of 4 frames: (query, positive, negative, negative), margin 0.5.
    d = desc.reshape(-1, 4, desc.shape[-1])
    d_pos = jnp.linalg.norm(d[:, 0] - d[:, 1], axis=-1)
    d_neg = jnp.linalg.norm(d[:, 2:] - d[:, :1], axis=-1)
    return jnp.mean(jax.nn.relu(0.5 + d_pos[:, None] - d_neg))


def loss_torch(desc):
    d = desc.reshape(-1, 4, desc.shape[-1])
    d_pos = torch.linalg.norm(d[:, 0] - d[:, 1], dim=-1)
    d_neg = torch.linalg.norm(d[:, 2:] - d[:, :1], dim=-1)
    return torch.relu(0.5 + d_pos[:, None] - d_neg).mean()


class CachedPointOps:
    """Swaps the reference's Python-loop FPS and kNN for lookups of indices computed once.

    The eager FPS loop (S tiny ops per cloud) dominates the reference's time, while a real
    PyTorch pipeline would call a compiled kernel; these rows show the network alone.
    """

    def __init__(self):
        self.cache, self.swap = {}, None

    def _key(self, name, x, n):
        return (name, tuple(x.shape), n, float(x.detach().double().sum()))

    def __enter__(self):
        fps, knn = lcpr_torch.farthest_point_sample, lcpr_torch.knn

        def cached_fps(xyz, num, start=0):
            key = self._key("fps", xyz, num)
            if key not in self.cache:
                self.cache[key] = fps(xyz, num, start)
            return self.cache[key]

        def cached_knn(queries, xyz, k):
            key = self._key("knn", queries, k)
            if key not in self.cache:
                self.cache[key] = knn(queries, xyz, k)
            return self.cache[key]

        self.swap = swapped(
            (
                (lcpr_torch, "farthest_point_sample", torch.compiler.disable(cached_fps)),
                (lcpr_torch, "knn", torch.compiler.disable(cached_knn)),
            )
        )
        self.swap.__enter__()
        return self

    def __exit__(self, *exc):
        return self.swap.__exit__(*exc)


class CachedJaxPointOps:
    """The JAX model's FPS and kNN swapped, while tracing, for indices computed once.

    The same sampling work as `CachedPointOps` gives the PyTorch rows: before the `jax
    cached` rows are compiled, the FPS / kNN names that `lcpr_jax.models.point_embed` calls
    are replaced (with `lcpr_jax.export.substitute.swapped`) by lookups of the indices that the
    real `lcpr_jax.ops` functions gave for the bench's inputs, so in the compiled step or
    forward they are constants. Looked up by the call's shapes; a call the cache does not
    hold raises, so a cached row never runs other inputs' indices.
    """

    def __init__(self, points, m):
        self.cache = {}
        xyz = points
        for num in m.num_centres:
            centre_idx = farthest_point_sample(xyz, num, m.fps_start_index)
            centres = gather_points(xyz, centre_idx)
            nbr_idx = knn_indices(centres, xyz, m.num_neighbours)
            self.cache[("fps", xyz.shape, num, m.fps_start_index)] = np.asarray(centre_idx)
            self.cache[("knn", centres.shape, xyz.shape, m.num_neighbours)] = np.asarray(nbr_idx)
            xyz = centres
        self.swap = None

    def _lookup(self, key):
        if key not in self.cache:
            raise KeyError(f"CachedJaxPointOps holds no indices for the call {key}")
        return jnp.asarray(self.cache[key])

    def __enter__(self):
        self.swap = swapped(
            (
                (
                    point_embed,
                    "farthest_point_sample",
                    lambda xyz, num, start=0: self._lookup(("fps", xyz.shape, num, start)),
                ),
                (
                    point_embed,
                    "knn_indices",
                    lambda queries, xyz, k: self._lookup(("knn", queries.shape, xyz.shape, k)),
                ),
            )
        )
        self.swap.__enter__()
        return self

    def __exit__(self, *exc):
        return self.swap.__exit__(*exc)


class PeakRss:
    """Peak resident memory (MiB) of this process while the `with` block runs (sampled)."""

    def __init__(self, every_s: float = 0.005):
        self.every_s, self.peak_mib = every_s, 0.0

    @staticmethod
    def now_mib() -> float:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * 4096 / 2**20

    def _watch(self):
        while not self._stop.is_set():
            self.peak_mib = max(self.peak_mib, self.now_mib())
            self._stop.wait(self.every_s)

    def __enter__(self):
        self.peak_mib = self.now_mib()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak_mib = max(self.peak_mib, self.now_mib())


def matmul_peaks(reps: int = 3) -> dict:
    """GFLOP/s of an fp32 4096x1024x1024 matmul in each framework (best of `reps`)."""
    rng = np.random.default_rng(0)
    a = rng.standard_normal((4096, 1024)).astype(np.float32)
    b = rng.standard_normal((1024, 1024)).astype(np.float32)
    flop = 2 * 4096 * 1024 * 1024
    mm = jax.jit(jnp.matmul)
    ja, jb = jnp.asarray(a), jnp.asarray(b)
    ta, tb = torch.from_numpy(a), torch.from_numpy(b)
    mm(ja, jb).block_until_ready()
    times = {"jax": [], "torch": []}
    for _ in range(reps):
        times["jax"].append(timed(lambda: mm(ja, jb).block_until_ready()))
        times["torch"].append(timed(lambda: ta @ tb))
    return {name: flop / min(ts) / 1e9 for name, ts in times.items()}


def point_ops(points, m):
    """The FPS + kNN index work of both point stages alone (lcpr_jax.ops), for the table."""
    xyz, out = points, []
    for num in m.num_centres:
        centre_idx = farthest_point_sample(xyz, num, m.fps_start_index)
        centres = gather_points(xyz, centre_idx)
        out.append(knn_indices(centres, xyz, m.num_neighbours))
        xyz = centres
    return out


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def run_case(fns: dict, rounds: int) -> dict:
    """name -> (median seconds, peak RSS MiB); the callables alternate round by round."""
    times = {name: [] for name in fns}
    rss = dict.fromkeys(fns, 0.0)
    for _ in range(rounds):
        for name, fn in fns.items():
            with PeakRss() as mem:
                times[name].append(timed(fn))
            rss[name] = max(rss[name], mem.peak_mib)
    return {name: (statistics.median(ts), rss[name]) for name, ts in times.items()}


def in_cache(cached: CachedPointOps, fn):
    """`fn` run with the cached FPS / kNN indices swapped in."""

    def run():
        with cached:
            fn()

    return run


def try_compile(name, net, warm):
    """torch.compile(net) warmed by `warm(compiled)`, or None with one printed sentence."""
    try:
        compiled = torch.compile(net)
        warm(compiled)
        return compiled
    except Exception as exc:  # noqa: BLE001 - report and go on with eager only
        print(f"torch.compile failed for {name}: {type(exc).__name__}: {exc}"[:300])
        return None


def forward_case(model, variables, ref, images, points, b, args, cfg):
    """Rows of the eval-mode forward at batch b: (framework, seconds, RSS MiB), GFLOP a call."""
    img, pts = images[:b], points[:b]
    compiled = jax.jit(model.apply).lower(variables, img, pts).compile()
    gflop = flops_of(compiled) / 1e9
    with CachedJaxPointOps(pts, cfg.model):
        compiled_cached = jax.jit(model.apply).lower(variables, img, pts).compile()
    t_img, t_pts = t(img), t(pts)

    def torch_fwd(net):
        with torch.no_grad():
            net(t_img, t_pts)

    ops = jax.jit(lambda p: point_ops(p, cfg.model))
    fns = {
        "jax": lambda: compiled(variables, img, pts).block_until_ready(),
        "jax cached": lambda: compiled_cached(variables, img, pts).block_until_ready(),
        "jax FPS+kNN": lambda: jax.block_until_ready(ops(pts)),
        "torch_loop_fps": lambda: torch_fwd(ref),
    }
    cached = CachedPointOps()
    with cached:
        torch_fwd(ref)  # fills the index cache
    fns["torch"] = in_cache(cached, lambda: torch_fwd(ref))
    if args.torch_compile:
        with cached:
            comp = try_compile(f"forward b{b}", ref, lambda c: (torch_fwd(c), torch_fwd(c)))
        if comp is not None:
            fns["torch_compile"] = in_cache(cached, lambda: torch_fwd(comp))
    for fn in fns.values():
        fn()
    diff = np.abs(np.asarray(compiled(variables, img, pts)) - compiled_cached(variables, img, pts))
    return run_case(fns, args.rounds), gflop, {"desc_diff": float(diff.max())}


def train_case(model, variables, cfg, images, points, b, args):
    """Rows of one training step (forward, backward, Adam update) at batch b, GFLOP a step."""
    img, pts = images[:b], points[:b]
    tx = optax.adam(LEARNING_RATE)

    def step(params, opt_state, batch_stats):
        def loss_fn(p):
            desc, new = model.apply(
                {"params": p, "batch_stats": batch_stats},
                img,
                pts,
                train=True,
                mutable=["batch_stats"],
            )
            return loss_jax(desc), new["batch_stats"]

        (loss, stats), grads = jax.value_and_grad(loss_fn, has_aux=True)(params)
        updates, opt_state = tx.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, stats, loss

    params, stats = variables["params"], variables["batch_stats"]
    opt_state = tx.init(params)
    compiled = jax.jit(step).lower(params, opt_state, stats).compile()
    gflop = flops_of(compiled) / 1e9
    with CachedJaxPointOps(pts, cfg.model):
        compiled_cached = jax.jit(step).lower(params, opt_state, stats).compile()
    state = (params, opt_state, stats)
    parity = step_parity(compiled(*state), compiled_cached(*state))
    # The same state every call: each step times the same work.
    jax_step = lambda: jax.block_until_ready(compiled(params, opt_state, stats))  # noqa: E731
    jax_cached_step = lambda: jax.block_until_ready(  # noqa: E731
        compiled_cached(params, opt_state, stats)
    )

    t_img, t_pts = t(img), t(pts)

    def torch_stepper(net):
        opt = torch.optim.Adam(net.parameters(), lr=LEARNING_RATE)

        def run():
            opt.zero_grad(set_to_none=True)
            loss_torch(net(t_img, t_pts)).backward()
            opt.step()

        return run

    ref_loop = torch_net(cfg.model, variables).train()
    ref = torch_net(cfg.model, variables).train()
    cached = CachedPointOps()
    torch_run = torch_stepper(ref)
    with cached:
        torch_run()  # fills the index cache

    fns = {
        "jax": jax_step,
        "jax cached": jax_cached_step,
        "torch": in_cache(cached, torch_run),
        "torch_loop_fps": torch_stepper(ref_loop),
    }
    if args.torch_compile:
        ref_c = torch_net(cfg.model, variables).train()
        with cached:
            comp = try_compile(f"train b{b}", ref_c, lambda c: None)
        if comp is not None:
            comp_run = torch_stepper(comp)
            try:
                with cached:
                    comp_run()
                    comp_run()
                fns["torch_compile"] = in_cache(cached, comp_run)
            except Exception as exc:  # noqa: BLE001
                print(f"torch.compile failed for train b{b}: {type(exc).__name__}: {exc}"[:300])
    for fn in fns.values():
        fn()
    return run_case(fns, args.rounds), gflop, parity


def step_parity(out, out_cached) -> dict:
    """How far the `jax cached` step's loss and gradient are from the `jax` step's.

    The gradient is Adam's first moment after the step (0.1 g, `mu`), flattened; its largest
    difference is relative to its largest entry (as in `bench/compare_forward.py --train`).
    """

    def grad(out):
        return np.concatenate([np.ravel(g) for g in jax.tree.leaves(out[1][0].mu)])

    g, g_cached = grad(out), grad(out_cached)
    return {
        "loss_diff": float(abs(out[3] - out_cached[3])),
        "grad_rel_diff": float(np.abs(g - g_cached).max() / np.abs(g).max()),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/default.py:paper")
    parser.add_argument("--rounds", type=count, default=3)
    parser.add_argument("--batches", type=counts, default=[1, 16])
    parser.add_argument(
        "--train_batch",
        type=int,
        default=16,
        help="frames of the training-step case; 0: no such case",
    )
    parser.add_argument(
        "--torch_compile",
        action="store_true",
        help="add torch.compile rows (the cached-ops network; its compile takes minutes here)",
    )
    args = parser.parse_args()
    torch.set_num_threads(max(1, torch.get_num_threads()))
    cfg = load_config(args.config, root=ROOT)
    model = build_model(cfg.model)
    batches = list(args.batches)
    images, points = random_inputs(cfg, batch=max(batches + [args.train_batch]), seed=0)
    variables = random_variables(model, images[:1], points[:1], seed=0)
    ref = torch_net(cfg.model, variables).eval()
    peaks_before = matmul_peaks()

    cases = []  # (case, {framework: (seconds, rss)}, frames, GFLOP a call, parity)
    for b in batches:
        rows, gflop, parity = forward_case(model, variables, ref, images, points, b, args, cfg)
        cases.append((f"forward b{b}", rows, b, gflop, parity))
    b = args.train_batch
    if b > 0:
        rows, gflop, parity = train_case(model, variables, cfg, images, points, b, args)
        cases.append((f"train b{b}", rows, b, gflop, parity))
    peaks_after = matmul_peaks()
    peak = {name: statistics.mean([peaks_before[name], peaks_after[name]]) for name in peaks_before}

    result = {
        "config": args.config,
        "threads_torch": torch.get_num_threads(),
        "malloc": malloc_in_use(),
        "peak_gflops": {name: round(v, 1) for name, v in peak.items()},
        "peak_gflops_before_after": {
            name: [round(peaks_before[name], 1), round(peaks_after[name], 1)] for name in peak
        },
    }
    print(
        f"\n{args.config}: {jax.devices()[0].device_kind}, "
        f"torch threads {torch.get_num_threads()}, malloc {malloc_in_use()}"
    )
    print(
        f"fp32 4096x1024x1024 matmul peak in this run: JAX {peak['jax']:.1f}, "
        f"PyTorch {peak['torch']:.1f} GFLOP/s (mean of before and after the cases)"
    )
    head = f"{'case':<14}{'framework':<16}{'seconds':>9}{'frames/s':>10}{'GFLOP/s':>9}"
    print(head + f"{'of peak':>9}{'RSS MiB':>9}")
    for case, rows, frames, gflop, parity in cases:
        key = case.replace(" ", "_")
        for name, (sec, rss) in rows.items():
            own_peak = peak["torch" if name.startswith("torch") else "jax"]
            gfs = float("nan") if "FPS" in name else gflop / sec
            print(
                f"{case:<14}{name:<16}{sec:>9.3f}{frames / sec:>10.2f}{gfs:>9.1f}"
                f"{gfs / own_peak:>9.2f}{rss:>9.0f}"
            )
            tag = name.replace(" ", "_").replace("+", "_")
            result[f"{tag}_fps_{key}"] = round(frames / sec, 2)
            if gfs == gfs:  # not NaN (the FPS + kNN row has no FLOP count of its own)
                result[f"{tag}_peak_fraction_{key}"] = round(gfs / own_peak, 3)
            result[f"{tag}_rss_mib_{key}"] = round(rss)
        result[f"gflop_per_frame_{key}"] = round(gflop / frames, 3)
        # Like with like: `torch` and `torch_compile` run cached indices, as `jax cached`
        # does; `torch_loop_fps` samples itself, as `jax` does. `jax_sampling_over_*` is the
        # stricter ratio: JAX with its own FPS + kNN against PyTorch without any.
        for other, mine in (("torch", "jax cached"), ("torch_compile", "jax cached")):
            if other in rows:
                suffix = other.removeprefix("torch")
                result[f"jax_over_torch{suffix}_{key}"] = round(rows[other][0] / rows[mine][0], 2)
                result[f"jax_sampling_over_torch{suffix}_{key}"] = round(
                    rows[other][0] / rows["jax"][0], 2
                )
        if "torch_loop_fps" in rows:
            ratio = rows["torch_loop_fps"][0] / rows["jax"][0]
            result[f"jax_over_torch_loop_fps_{key}"] = round(ratio, 2)
        for what, value in parity.items():
            result[f"jax_cached_{what}_{key}"] = float(f"{value:.2e}")
        diffs = ", ".join(f"{k} {v:.2e}" for k, v in parity.items())
        print(f"{case:<14}jax cached vs jax: {diffs}")
    print(
        "GFLOP/s: XLA's FLOP count of the JAX computation for both frameworks; 'of peak' "
        "divides by that framework's matmul peak; 'torch' and 'jax cached' rows use cached FPS "
        "/ kNN indices, 'jax' runs its own ('torch_loop_fps': the reference's Python FPS "
        "loop); jax_over_torch_*: torch / jax cached, jax_sampling_over_torch_*: torch / jax; "
        "RSS: the process's peak while the case ran (it includes everything loaded before)."
    )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
