"""Two JAX processes joined on 127.0.0.1 (jax.distributed, gloo): data-parallel training
equals one process on the same global batches, and a killed process stops the other."""

import json
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from lcpr_jax.runs.checkpoints import load_variables
from lcpr_jax.train.metrics_log import read_metrics
from tests.train.tiny_data import REPO, write_tiny_cache

WORKER = Path(__file__).resolve().parent / "multihost_worker.py"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(**extra) -> dict:
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONUNBUFFERED": "1", **extra}
    env.pop("XLA_FLAGS", None)  # one CPU device per process
    return env


class _Procs:
    """Worker processes with stdout/stderr in files; `kill_all` in a finally."""

    def __init__(self, folder: Path, env=None):
        self.folder, self.procs, self.env = folder, {}, env or _env()

    def start(self, name: str, *args, env=None, script=WORKER) -> subprocess.Popen:
        out = (self.folder / f"{name}.out").open("w")
        err = (self.folder / f"{name}.err").open("w")
        cmd = [sys.executable, str(script), *map(str, args)]
        env = {**self.env, **(env or {})}
        self.procs[name] = subprocess.Popen(
            cmd, stdout=out, stderr=err, env=env, cwd=REPO, stdin=subprocess.DEVNULL
        )
        return self.procs[name]

    def text(self, name: str, stream: str = "err") -> str:
        return (self.folder / f"{name}.{stream}").read_text()

    def wait(self, name: str, timeout: float) -> int:
        try:
            return self.procs[name].wait(timeout=max(timeout, 0.1))
        except subprocess.TimeoutExpired:
            pytest.fail(f"{name} still running after {timeout:.0f} s:\n{self.text(name)[-2000:]}")

    def kill_all(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def _max_diff(a: dict, b: dict) -> float:
    return max(float(np.abs(a[k] - b[k]).max()) for k in a)


def _worst(a: dict, b: dict) -> str:
    key = max(a, key=lambda k: float(np.abs(a[k] - b[k]).max()))
    return f"{key}: |diff| {np.abs(a[key] - b[key]).max():.3g}, |value| {np.abs(b[key]).max():.3g}"


def test_two_processes_train_like_one_on_the_global_batch(tmp_path):
    """The image branch: two processes of one device each equal one device on the global
    batch (3 SGD steps, within 1e-5)."""
    _train_two_processes_and_compare(tmp_path, "image", mesh=False)


@pytest.mark.slow
def test_two_processes_train_like_one_full_network(tmp_path):
    """The whole tiny network: two processes equal one process with the same 2-device mesh.

    Not one device: with the point branch this training is chaotic in float32. Measured
    (tests/train data, 3 SGD steps, |value| of the worst kernel 1.27): one process, one
    device vs a 2-device mesh differs by 1.2e-7 after step 1, 4.4e-5 after step 2, 6.6e-4
    after step 3; one device against itself with the initial params scaled by
    1 + 1e-7 N(0, 1) differs by 1.9e-3. The same comparison in float64 (also in the
    attention softmax, which jax.nn.dot_product_attention keeps in float32) differs by
    1.1e-15, and replacing the point branch's ReLUs by softplus(20x)/20 brings float32 to
    4.3e-7: ReLU inputs within rounding of 0 (and near-ties of the max over neighbours)
    switch their gradient at summation-order-level differences, so no other summation order
    (such as a batch split over devices) can match one device's to 1e-5 here. On the same
    2-device mesh in one process every device sums the same rows in the same order
    (measured: bit-identical results), which isolates what multi-process adds:
    make_array_from_process_local_data, gloo collectives, cross-process BatchNorm,
    checkpoints written by both processes. (tests/train/test_devices.py compares the mesh
    with one device on better-conditioned data.)
    """
    _train_two_processes_and_compare(tmp_path, "image,points,fusion", mesh=True)


def _train_two_processes_and_compare(tmp_path, branches: str, mesh: bool):
    from tests.train.multihost_worker import multihost_config

    config = multihost_config(branches)
    cache = tmp_path / "cache"
    write_tiny_cache(cache, "00", config, seed=0)
    write_tiny_cache(cache, "01", config, seed=1)
    workdir, ref_dir = tmp_path / "run", tmp_path / "ref"
    ref_dir.mkdir()
    procs, port = _Procs(tmp_path, _env(LCPR_MULTIHOST_BRANCHES=branches)), _free_port()
    try:
        # The single-process reference runs beside the pair (3 compilations, 2 cores).
        if mesh:
            flags = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
            procs.start("ref", "reference", ref_dir, cache, 2, "mesh", env=flags)
        else:
            procs.start("ref", "reference", ref_dir, cache, 2)
        for pid in (0, 1):
            procs.start(f"p{pid}", "train", port, 2, pid, workdir, cache)
        # The full network takes about 4 min on 2 busy cores.
        deadline = time.monotonic() + (600 if mesh else 300)
        for name in ("p0", "p1", "ref"):
            rc = procs.wait(name, deadline - time.monotonic())
            assert rc == 0, f"{name} exit {rc}:\n{procs.text(name)[-3000:]}"
    finally:
        procs.kill_all()

    ref = np.load(ref_dir / "reference.npz")
    _, variables = load_variables(workdir, "latest")
    leaves = jax.tree_util.tree_leaves_with_path(variables)
    saved = {jax.tree_util.keystr(p): np.asarray(x) for p, x in leaves}
    assert set(saved) == {k for k in ref.files if k.startswith("['")}
    assert any("batch_stats" in k for k in saved)
    params = {k: v for k, v in saved.items() if k.startswith("['params']")}
    initial = {k: ref["initial" + k] for k in params}
    assert _max_diff({k: ref[k] for k in params}, initial) > 1e-3  # the check bites
    # Each process read half of every global batch; cross-process BatchNorm and mean
    # gradients make the step that of the reference on the whole batch.
    expected = {k: ref[k] for k in saved}
    assert _max_diff(saved, expected) < 1e-5, _worst(saved, expected)
    # evaluate.py's path: each process embeds a share of the frames, all-gathered.
    desc = np.load(workdir / "descriptors_01.npy")
    assert desc.shape == ref["descriptors_01"].shape
    assert float(np.abs(desc - ref["descriptors_01"]).max()) < 1e-5

    # Process 0 alone writes: one record per step (two writers would double them).
    records = read_metrics(workdir)
    assert [r["step"] for r in records if "loss" in r] == [1, 2, 3]
    assert [r["step"] for r in records if "val_max_f1" in r] == [3]
    assert "step 3: val_max_f1" in procs.text("p0", "out") + procs.text("p0")
    assert "train:" in procs.text("p0") and "train:" not in procs.text("p1")
    assert "val_max_f1" not in procs.text("p1", "out")
    assert (workdir / "config.json").is_file()
    # evaluate() over both processes scores the final step as the validation did.
    results = json.loads((workdir / "eval" / "results.json").read_text())
    scored = results["methods"][results["primary"]]["01"]["max_f1"]
    assert scored == pytest.approx(records[-1]["val_max_f1"], abs=1e-9)


@pytest.mark.slow
def test_train_resume_and_evaluate_commands_over_two_processes(tmp_path):
    """train.py --multihost twice (the second run resumes from the first's checkpoint),
    then evaluate.py --multihost, each as two processes on 127.0.0.1, on the synthetic
    world generated under tmp_path (process 0 first, the other after it). The image
    branch only, to keep three rounds of compilation in a few minutes."""
    workdir, data = tmp_path / "run", tmp_path / "data"
    common = [
        "--config=configs/default.py:tiny",
        f"--config.data.root={data}",
        "--config.model.branches=('image',)",
        "--config.eval.scan_context=False",
    ]
    train = [
        *common,
        f"--workdir={workdir}",
        "--config.train.checkpoint_every=2",
        "--config.train.eval_every=2",
    ]

    def run_pair(tag: str, script: str, *args, timeout: float = 400) -> list[str]:
        procs, port = _Procs(tmp_path), _free_port()
        flags = ["--multihost", f"--coordinator=127.0.0.1:{port}", "--num_processes=2"]
        try:
            for pid in (0, 1):
                procs.start(
                    f"{tag}{pid}", *args, *flags, f"--process_id={pid}", script=REPO / script
                )
            deadline = time.monotonic() + timeout
            for pid in (0, 1):
                rc = procs.wait(f"{tag}{pid}", deadline - time.monotonic())
                assert rc == 0, f"{tag}{pid} exit {rc}:\n{procs.text(f'{tag}{pid}')[-3000:]}"
        finally:
            procs.kill_all()
        return [procs.text(f"{tag}{pid}", "out") for pid in (0, 1)]

    out = run_pair("train", "train.py", *train, "--config.train.max_steps=2")
    assert "done: step 2" in out[0] and "done:" not in out[1]
    out = run_pair("resume", "train.py", *train, "--config.train.max_steps=4")
    assert "done: step 4" in out[0] and "done:" not in out[1]
    records = read_metrics(workdir)
    # Resumed at step 2: step 1 logged once (logging is every 10 steps, plus first and last).
    assert [r["step"] for r in records if "loss" in r] == [1, 2, 4]
    assert [r["step"] for r in records if "val_max_f1" in r] == [2, 4]
    assert sorted(int(d.name) for d in (workdir / "checkpoints").iterdir()) == [2, 4]

    out = run_pair("eval", "evaluate.py", f"--workdir={workdir}", "--checkpoint=latest", *common)
    assert "wrote " in out[0] and "wrote " not in out[1]
    results = json.loads((workdir / "eval" / "results.json").read_text())
    scored = results["methods"][results["primary"]]["01"]["max_f1"]
    assert scored == pytest.approx(records[-1]["val_max_f1"], abs=1e-9)


@pytest.mark.parametrize("killed, stuck", [(1, False), (1, True), (0, False)])
def test_killed_process_stops_the_other_with_a_clear_message(tmp_path, killed, stuck):
    """(1, False): a collective fails at once (gloo); (1, True): the survivor is blocked (as
    in an NCCL collective) and the heartbeat watchdog stops it; (0, False): the coordinator
    dies, JAX's runtime ends the other with its fatal report, and that process's
    supervisor (multihost.supervise) turns it into one sentence."""
    procs, port = _Procs(tmp_path), _free_port()
    survivor = f"p{1 - killed}"
    try:
        for pid in (0, 1):
            procs.start(f"p{pid}", "collectives", port, 2, pid, *(["stuck"] if stuck else []))
        deadline = time.monotonic() + 60
        while not all("step 0" in procs.text(f"p{i}", "out") for i in (0, 1)):
            for i in (0, 1):
                rc = procs.procs[f"p{i}"].poll()
                assert rc is None, f"p{i} exit {rc} before the kill:\n{procs.text(f'p{i}')[-2000:]}"
            assert time.monotonic() < deadline, "the processes did not join within 60 s"
            time.sleep(0.2)
        procs.procs[f"p{killed}"].kill()
        start = time.monotonic()
        rc = procs.wait(survivor, 30)
        elapsed = time.monotonic() - start
    finally:
        procs.kill_all()
    err = procs.text(survivor)
    assert rc != 0 and elapsed < 30, (rc, elapsed, err[-2000:])
    lines = [line for line in err.splitlines() if line.startswith("error: ")]
    assert rc == 3 and len(lines) == 1, (rc, err[-2000:])
    assert lines[0].startswith(f"error: process {1 - killed} of 2: "), lines
    assert lines[0].endswith("to resume from the last checkpoint)"), lines
    if stuck:  # only the missed heartbeats can tell
        assert "process(es) [1] silent for 2 s" in lines[0], lines
    if killed == 0:
        # Which notices first is a race: the runtime's coordinator check, or (on a loaded
        # machine, seen once in the full suite) the survivor's next gloo all-reduce, whose
        # peer reset says the same thing (watchdog: "a collective failed ...").
        said = ("lost the coordinator", "a collective failed because another process is gone")
        assert any(s in lines[0] for s in said), lines
    # Neither a traceback nor the runtime's fatal report ("Terminating process because ...").
    for sign in ("Traceback", "Check failure", "Terminating process", "GRPC"):
        assert sign not in err, err[-2000:]


def test_a_process_that_raises_stops_the_others_at_once(tmp_path):
    """An exception in one process (handled as train.py does) ends it with its traceback
    at once, not after JAX's shutdown barrier timeout, so the other stops with one sentence."""
    procs, port = _Procs(tmp_path), _free_port()
    try:
        for pid in (0, 1):
            procs.start(f"p{pid}", "collectives", port, 2, pid, "raise")
        rc = {name: procs.wait(name, 60) for name in ("p1", "p0")}
    finally:
        procs.kill_all()
    assert rc["p1"] == 1 and "RuntimeError: process 1 raises" in procs.text("p1"), rc
    err = procs.text("p0")
    lines = [line for line in err.splitlines() if line.startswith("error: ")]
    assert rc["p0"] == 3 and len(lines) == 1, (rc, err[-2000:])
    assert lines[0].startswith("error: process 0 of 2: "), lines
    assert "Traceback" not in err, err[-2000:]


@pytest.mark.parametrize(
    "args, message",
    [
        (("127.0.0.1:1234", None, 0), "give all three"),
        (("127.0.0.1:1234", 2, 2), "expected 0 <= process_id < --num_processes=2"),
    ],
)
def test_incomplete_or_wrong_process_flags_are_named(args, message):
    from lcpr_jax.errors import ConfigError
    from lcpr_jax.multihost import init

    with pytest.raises(ConfigError, match=re.escape(message)):  # before any joining
        init.initialize(*args)


def _relayed(chunks, monkeypatch, pause=0.0):
    """What `multihost.supervisor._relay` passes on (and reports) of `chunks` written to a pipe."""
    import io
    import threading

    from lcpr_jax.multihost import supervisor

    monkeypatch.setattr(supervisor, "_HOLD_S", 0.2)
    read, write = os.pipe()

    def feed():
        for chunk in chunks:
            os.write(write, chunk)
            time.sleep(pause)
        os.close(write)

    thread = threading.Thread(target=feed)
    thread.start()
    out = io.BytesIO()
    try:
        report = supervisor._relay(read, out)
    finally:
        thread.join()
        os.close(read)
    return out.getvalue(), report


RUNTIME_WARNING = (
    b"W1214 23:06:00.021532    6865 preemption_sync_manager.cc:147] Failed to retrieve "
    b"preemption notice from coordination service: UNAVAILABLE: Socket closed\n"
    b"Additional GRPC error information from remote target coordination_service:\n"
)
RUNTIME_FATAL = (
    b"F1214 22:54:14.879200    3660 client.h:80] Terminating process because the JAX "
    b"distributed service detected fatal errors. absl::Status: UNAVAILABLE: Failed to send "
    b"RPC to coordination service.\n:UNKNOWN:Error received from peer\n"
)


def test_supervisor_drops_the_runtime_fatal_report_and_keeps_the_rest(monkeypatch):
    chunks = [
        b"lcpr_jax: joined as process 1 of 2\n",
        b"\rtrain:  33%|###   | 1/3",  # a progress bar: sent before its line ends
        b"\rtrain:  67%|###### | 2/3\n",
        b"E",  # a line start that may be a runtime record: held until its line ends
        b"poch 1 done\n",
        RUNTIME_WARNING,
        RUNTIME_FATAL,
        b"anything after the fatal line\n",
    ]
    out, report = _relayed(chunks, monkeypatch, pause=0.02)
    assert out == b"\rtrain:  33%|###   | 1/3\rtrain:  67%|###### | 2/3\nEpoch 1 done\n"
    assert report["joined"] == "1 of 2" and not report["said"]
    assert "Failed to send RPC to coordination service" in report["fatal"]


def test_supervisor_passes_runtime_warnings_on_when_no_fatal_report_follows(monkeypatch):
    out, report = _relayed([RUNTIME_WARNING, b"step 1\n"], monkeypatch, pause=0.5)
    assert out == RUNTIME_WARNING + b"step 1\n"  # held for 0.2 s, then passed on
    assert report["fatal"] is None
    out, report = _relayed([RUNTIME_WARNING, b"error: process 0 of 2: gone\n"], monkeypatch)
    assert out == b"error: process 0 of 2: gone\n" and report["said"]  # the child's sentence
