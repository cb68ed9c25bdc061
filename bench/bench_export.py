"""Exported descriptor throughput: onnxruntime (CPU) against JAX jit, and the artefacts' sizes.

  python bench/bench_export.py [--config configs/default.py:paper] [--reps 3] [--threads 0]

Exports a randomly initialised model of the config (random BatchNorm statistics) with
`lcpr_jax.export.run.export_variables`, timing each artefact, then measures frames/s at
batch 1 and 16 of: the model under jax.jit (the repository's ops), the deserialised
descriptor.jaxexport, and descriptor.onnx in onnxruntime; runtimes alternate rep by rep
(the machine may be shared: compare within one run). Prints a table and one JSON line.
"""

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np
from bench_args import count

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lcpr_jax.config_file import load_config  # noqa: E402
from lcpr_jax.export import load  # noqa: E402
from lcpr_jax.export.descriptor import DescriptorSpec  # noqa: E402
from lcpr_jax.export.onnx_artifact import OnnxDescriptor  # noqa: E402
from lcpr_jax.export.run import export_variables  # noqa: E402
from lcpr_jax.models import build_model  # noqa: E402
from tests.export.frames import variables_for  # noqa: E402


def _seconds(fn, inputs):
    """Seconds of one call, its result on the host."""
    start = time.perf_counter()
    np.asarray(fn(*inputs))
    return time.perf_counter() - start


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/default.py:paper")
    parser.add_argument("--reps", type=count, default=3)
    parser.add_argument("--threads", type=int, default=0, help="onnxruntime threads (0: all)")
    args = parser.parse_args(argv)
    config = load_config(args.config, root=ROOT)
    variables = variables_for(config)
    spec = DescriptorSpec.from_config(config)
    model = build_model(config.model)
    jitted = jax.jit(lambda *a: model.apply(variables, *a, train=False))
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        card = export_variables(config, variables, tmp, {"step": 0, "which": "random init"})
        export_s = time.perf_counter() - start
        sizes = {f: os.path.getsize(Path(tmp, f)) for f in sorted(os.listdir(tmp))}
        runtimes = {
            "jax_jit": jitted,
            "jaxexport": load(tmp),
            "onnxruntime": OnnxDescriptor(tmp, threads=args.threads),
        }
        fps = {}
        for batch in (1, 16):
            inputs = spec.example(batch)
            for fn in runtimes.values():
                _seconds(fn, inputs)  # compiles (JAX) or plans (onnxruntime) this batch size
            seconds = {name: [] for name in runtimes}
            for _ in range(args.reps):  # alternate runtimes so load changes hit all alike
                for name, fn in runtimes.items():
                    seconds[name].append(_seconds(fn, inputs))
            for name, s in seconds.items():
                fps[f"{name}_b{batch}"] = batch / min(s)
    ratio = fps["onnxruntime_b1"] / fps["jax_jit_b1"]
    print(f"export of {args.config}: {export_s:.1f} s ({card['seconds']})")
    for name, value in fps.items():
        print(f"  {name:>18}: {value:8.2f} frames/s")
    print(f"  onnxruntime / jax jit at batch 1: {ratio:.2f}x; sizes {sizes}")
    result = {
        "bench": "export",
        "config": args.config,
        "export_seconds": round(export_s, 1),
        "export_seconds_by_artefact": {k: round(v, 1) for k, v in card["seconds"].items()},
        "frames_per_s": {k: round(v, 2) for k, v in fps.items()},
        "onnx_over_jax_b1": round(ratio, 3),
        "bytes": sizes,
        "load_average_1min": round(os.getloadavg()[0], 1),
        "note": "2 shared CPU cores; compare within one run",
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
