"""Device check, part 2: short training runs on a small KITTI-layout world, on one device, with
the shard_map driver over all devices, and as one process per GPU (README's command)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import jax

from lcpr_jax.config_file import load_config
from lcpr_jax.train.loop import train_and_evaluate

ROOT = Path(__file__).resolve().parents[1]
# The projection: KITTI 03, 04, 07, 09 and 10 give about 5 000 tuples an epoch.
KITTI_TUPLES_PER_EPOCH = 5000
KITTI_EPOCHS = 100


def world_config(spec: str, data_dir: Path, workdir: Path, steps: int, batch_size: int):
    """`spec` reading sequence 00 of `data_dir` (KITTI layout), validating on it at the end."""
    cfg = load_config(spec, root=ROOT)
    cfg.data.format = "kitti"
    cfg.data.root = str(data_dir)
    cfg.data.cache_dir = str(workdir / "cache")
    cfg.data.train_sequences = ("00",)
    cfg.data.val_sequences = ("00",)
    cfg.data.augment = False
    cfg.eval.min_gap = 10
    cfg.train.update(
        max_steps=steps, batch_size=batch_size, log_every=steps, eval_every=steps,
        checkpoint_every=steps,
    )  # fmt: skip
    return cfg


def _projection(tuples_per_s: float) -> float:
    return KITTI_EPOCHS * KITTI_TUPLES_PER_EPOCH / tuples_per_s / 3600.0


def training_section(spec: str, data_dir: Path, workdir: Path, steps: int, batch_size: int):
    """`steps` training steps with the single-device driver, and with shard_map when several
    devices are visible; tuples a second after the first (compiling) step, and the projected
    hours of 100 KITTI epochs."""
    rows, figures = [], {}
    drivers = ["single"] + (["shard_map"] if jax.device_count() > 1 else [])
    for driver in drivers:
        cfg = world_config(spec, data_dir, workdir, steps, batch_size)
        cfg.train.driver = driver
        start = time.perf_counter()
        result = train_and_evaluate(cfg, workdir / f"run_{driver}")
        wall = time.perf_counter() - start
        rate = float(result["examples_per_s"])
        hours = _projection(rate)
        figures[f"train_{driver}_tuples_per_s"] = round(rate, 3)
        figures[f"train_{driver}_step_ms"] = round(batch_size / rate * 1e3, 2)
        figures[f"train_{driver}_wall_s"] = round(wall, 1)
        figures[f"train_{driver}_val_max_f1"] = round(float(result["val_max_f1"]), 4)
        figures[f"kitti_100_epochs_h_{driver}"] = round(hours, 2)
        devices = 1 if driver == "single" else jax.device_count()
        case = f"{driver} ({devices} device{'s' * (devices > 1)}), batch {batch_size}"
        note = f"{steps} steps in {wall:.0f} s incl. data, compile and validation"
        rows.append(("training", case, rate, "tuples/s", note))
        rows.append(("training", f"100 KITTI epochs, {driver}", hours, "h (projected)", ""))
    figures["train_steps"] = steps
    figures["train_batch_size"] = batch_size
    return rows, figures


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def per_gpu_processes_section(
    spec: str, data_dir: Path, workdir: Path, steps: int, batch_size: int, timeout_s: int
):
    """README's one-process-per-GPU command (`CUDA_VISIBLE_DEVICES=i python train.py
    --multihost ...`), for the GPUs visible here; the cache of training_section is reused."""
    gpus = [d for d in jax.devices() if d.platform == "gpu"]
    if len(gpus) < 2:
        return [], {"per_gpu_processes": f"skipped: {len(gpus)} GPU(s) visible, needs 2 or more"}
    n = len(gpus)
    port, run = _free_port(), workdir / "run_per_gpu"
    overrides = [
        "--config.data.format=kitti",
        f"--config.data.root={data_dir}",
        f"--config.data.cache_dir={workdir / 'cache'}",
        "--config.data.train_sequences=('00',)",
        "--config.data.val_sequences=()",
        "--config.data.augment=False",
        f"--config.train.max_steps={steps}",
        f"--config.train.batch_size={batch_size}",
        f"--config.train.log_every={steps}",
        f"--config.train.checkpoint_every={steps}",
    ]
    procs = []
    start = time.perf_counter()
    for i in range(n):
        env = dict(os.environ, CUDA_VISIBLE_DEVICES=str(gpus[i].id))
        cmd = [
            sys.executable,
            str(ROOT / "train.py"),
            f"--config={ROOT / spec}",
            f"--workdir={run}",
        ]
        cmd += ["--multihost", f"--coordinator=127.0.0.1:{port}", f"--num_processes={n}"]
        cmd += [f"--process_id={i}", *overrides]
        log = open(workdir / f"per_gpu_{i}.log", "w")  # noqa: SIM115 - closed below
        procs.append((subprocess.Popen(cmd, env=env, stdout=log, stderr=log, cwd=ROOT), log))
    codes = []
    for proc, log in procs:
        try:
            codes.append(proc.wait(timeout=max(1.0, timeout_s - (time.perf_counter() - start))))
        except subprocess.TimeoutExpired:
            proc.kill()
            codes.append("timeout")
        log.close()
    wall = time.perf_counter() - start
    figures = {"per_gpu_processes": n, "per_gpu_exit_codes": codes, "per_gpu_wall_s": round(wall)}
    metrics = run / "metrics.jsonl"
    rates = (
        [json.loads(line).get("examples_per_s") for line in metrics.open()]
        if metrics.is_file()
        else []
    )
    rates = [r for r in rates if r]
    rows = []
    if rates:
        figures["per_gpu_tuples_per_s"] = round(rates[-1], 3)
        figures["kitti_100_epochs_h_per_gpu"] = round(_projection(rates[-1]), 2)
        rows.append(("training", f"{n} processes, 1 GPU each", rates[-1], "tuples/s", ""))
    else:
        rows.append(("training", f"{n} processes, 1 GPU each", float("nan"), "tuples/s",
                     f"exit codes {codes}; logs in {workdir}/per_gpu_*.log"))  # fmt: skip
    return rows, figures
