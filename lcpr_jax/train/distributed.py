"""Several JAX processes (multi-host): `initialize`, `is_main`, and local copies of global arrays.

One process per host (or per GPU); `jax.distributed.initialize` joins them into one
global device list, over which the shard_map driver builds its mesh.
"""

from __future__ import annotations

import atexit
import os
import re
import select
import signal
import subprocess
import sys
import threading
import time
import traceback

import jax
import numpy as np

from lcpr_jax.errors import ConfigError

# Seconds a process waits for missing peers: at start-up, and (heartbeats) once running,
# before the distributed runtime declares a peer dead and stops this process.
DEFAULT_INIT_TIMEOUT = 300
DEFAULT_HEARTBEAT_TIMEOUT = 100


def initialize(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    init_timeout: int = DEFAULT_INIT_TIMEOUT,
    heartbeat_timeout: int = DEFAULT_HEARTBEAT_TIMEOUT,
) -> None:
    """Joins this process to the others (`jax.distributed.initialize`).

    With no arguments JAX detects the cluster (SLURM, Open MPI, Cloud TPU, ...). On CPU,
    cross-process collectives need gloo, which must be chosen before initialising.

    Raises:
      ConfigError when only some of coordinator/num_processes/process_id are given or
      they are out of range.
    """
    given = [coordinator is not None, num_processes is not None, process_id is not None]
    if any(given) and not all(given):
        raise ConfigError(
            f"--coordinator={coordinator} --num_processes={num_processes} "
            f"--process_id={process_id}: give all three, or none to let JAX detect the cluster"
        )
    if all(given) and not 0 <= process_id < num_processes:
        raise ConfigError(
            f"--process_id={process_id}: expected 0 <= process_id < --num_processes={num_processes}"
        )
    # Only the CPU backend reads this; on GPU hosts it is harmless (NCCL does the GPUs).
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    _HEARTBEAT_TIMEOUT[0] = int(heartbeat_timeout)
    jax.distributed.initialize(
        coordinator_address=coordinator,
        num_processes=num_processes,
        process_id=process_id,
        initialization_timeout=int(init_timeout),
        heartbeat_timeout_seconds=int(heartbeat_timeout),
    )
    if os.environ.get(_SUPERVISOR_ENV):
        state = _runtime().global_state  # the ids, without starting a backend yet
        print(f"{_JOINED}{state.process_id} of {state.num_processes}", file=sys.stderr, flush=True)


def is_main() -> bool:
    """True in process 0, the one that writes logs, metrics and results."""
    return jax.process_index() == 0


def local_copy(tree):
    """Host NumPy copies of a pytree of (replicated, possibly global) arrays.

    A replicated global array spans devices of other processes; each process holds the
    whole value in its own shard, which is what inference on local devices needs.
    """

    def one(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return np.asarray(x.addressable_data(0))
        return np.asarray(x)

    return jax.tree.map(one, tree)


def process_rows(n: int) -> tuple[int, int]:
    """This process's contiguous share `[start, stop)` of `n` rows (the last may be short)."""
    count, index = jax.process_count(), jax.process_index()
    per = -(-n // count)
    return min(index * per, n), min((index + 1) * per, n)


# Exit status of a process that stopped because another one died.
LOST_PEER_EXIT = 3
_WATCH_KEY = "lcpr_jax/watchdog"
_FINISHED = "finished"  # the counter of a process that exits normally
_HEARTBEAT_TIMEOUT = [DEFAULT_HEARTBEAT_TIMEOUT]  # as given to initialize
_BARRIERS = [0]
_LOST_PEER_SIGNS = ("gloo", "connection closed", "connection reset", "heartbeat", "coordination")


_STOPPING = threading.Lock()
_RESTART = (
    "stopping (start all processes again with the same command to resume from the last checkpoint)"
)


def _stop(message: str) -> None:
    """Prints `error: ...` and exits at once: a normal exit would wait in JAX's shutdown
    barrier for the dead process and then abort with a core dump."""
    if not _STOPPING.acquire(blocking=False):
        # A lost peer may be seen twice at once (a failed collective in the main thread,
        # the watchdog in its own): one sentence, one exit.
        threading.Event().wait()
    sys.stdout.flush()
    print(f"error: {message}", file=sys.stderr, flush=True)
    os._exit(LOST_PEER_EXIT)


def _runtime():
    """JAX's private `jax._src.distributed` module, the one door to private API here.

    jax 0.10.2 has no public handle on what this module needs, the coordinator's
    key-value store and named barriers (the watchdog, `main_first`): `jax.distributed`
    offers initialize/is_initialized/shutdown only, `multihost_utils.sync_global_devices`
    is a collective (it hangs on a dead peer under NCCL), and `multihost_utils.live_devices`
    is marked unstable and uses this same private client. Checked against jax 0.10.2;
    revisit when JAX exposes the client.
    """
    from jax._src import distributed as runtime

    return runtime


def _client():
    """The distributed runtime client of this process (`_runtime`)."""
    return _runtime().global_state.client


_SUPERVISOR_ENV = "LCPR_JAX_SUPERVISOR_PID"  # set in the child: its supervisor's pid
_JOINED = "lcpr_jax: joined as process "  # child -> supervisor, not relayed
# A log record of XLA's C++ runtime (glog format): severity W/E/F, MMDD, time.
_RUNTIME_RECORD = re.compile(r"[WEF]\d{4} \d\d:\d\d:\d\d")
_HOLD_S = 2.0
_RUNTIME_FATAL = "Terminating process because the JAX distributed service detected fatal errors"
_LOST_COORDINATOR = "Failed to send RPC to coordination service"


def supervise() -> None:
    """Runs this same command again in a child process, relays its stderr and exits with
    its status; in the child (and on Windows, where `select` cannot wait on a pipe),
    returns at once.

    For multi-process runs, before `initialize`. Why: when the coordinator (process 0)
    dies, jax 0.10.2's runtime ends every other process with a fatal report from C++ (a
    few long lines, LOG(QFATAL) in XLA's distributed client) that no Python code in that
    process can intercept, and the client's error callback cannot be set from Python
    (its binding fails to convert the status: std::bad_cast). The supervisor, which never
    joins, drops that report and prints one sentence instead, with exit status
    `LOST_PEER_EXIT`; every other byte of stderr passes through as it comes. SIGTERM,
    SIGHUP, SIGUSR1/2 (schedulers, preemption) are forwarded; Ctrl-C reaches the child
    directly (same process group); the child dies with its supervisor (Linux).
    """
    if os.environ.get(_SUPERVISOR_ENV) or sys.platform == "win32":
        _die_with_supervisor()
        return
    argv = [sys.executable, *sys.orig_argv[1:]]
    env = {**os.environ, _SUPERVISOR_ENV: str(os.getpid())}
    child = subprocess.Popen(argv, env=env, stderr=subprocess.PIPE)
    for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGUSR1, signal.SIGUSR2):
        signal.signal(sig, lambda signum, _frame: child.send_signal(signum))
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    report = _relay(child.stderr.fileno(), sys.stderr.buffer)
    code = child.wait()
    if report["fatal"] is not None and not report["said"]:
        who = f"process {report['joined']}" if report["joined"] else "this process"
        if _LOST_COORDINATOR in report["fatal"]:
            why = "lost the coordinator (process 0 died, was killed or cannot be reached)"
        else:
            why = "the coordinator stopped it: another process died or missed its heartbeats"
        print(f"error: {who}: {why}; {_RESTART}", file=sys.stderr, flush=True)
    if report["fatal"] is not None:
        code = LOST_PEER_EXIT
    sys.exit(code if code >= 0 else 128 - code)


def _die_with_supervisor() -> None:
    """Asks Linux to kill this child when its supervisor dies (a killed launcher must not
    leave a half job behind), and exits if that already happened."""
    parent = os.environ.get(_SUPERVISOR_ENV)
    if not parent or not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGKILL))
    if os.getppid() != int(parent):
        os._exit(LOST_PEER_EXIT)


def _relay(fd: int, out) -> dict:
    """Copies the child's stderr `fd` to the binary stream `out` until EOF, without the
    runtime's fatal report and the `_JOINED` line.

    The report is the fatal line and what follows it, plus the warnings the runtime logs
    just before (its preemption and error pollers fail first): a runtime log record
    (`W`/`E`/`F` + date) starts a hold of `_HOLD_S` seconds, dropped if the fatal line
    arrives, sent otherwise. Returns {"fatal": the fatal line or None, "joined": "I of N"
    or "", "said": whether the child printed an `error: ` sentence itself}.
    """
    report = {"fatal": None, "joined": "", "said": False}
    pending, passing, held, hold_until = b"", False, b"", None
    while True:
        wait = None if hold_until is None else max(hold_until - time.monotonic(), 0.0)
        if not select.select([fd], [], [], wait)[0]:  # no fatal report came: send them
            out.write(held)
            out.flush()
            held, hold_until = b"", None
            continue
        chunk = os.read(fd, 65536)
        if not chunk:
            break
        data, pending = pending + chunk, b""
        while data and report["fatal"] is None:
            end = data.find(b"\n") + 1
            line, data = (data[:end], data[end:]) if end else (data, b"")
            if passing:  # the rest of a line whose start went out already
                out.write(line)
                passing = not end
                continue
            if not end:
                # Keep a start that may be a runtime record or the marker; send the rest.
                marker = _JOINED.encode().startswith(line[: len(_JOINED)])
                if hold_until or marker or line[:1] in b"WEF":
                    pending = line
                else:
                    out.write(line)
                    passing = True
                continue
            text = line.decode(errors="replace")
            if text.startswith(_JOINED):
                report["joined"] = text[len(_JOINED) :].strip()
            elif _RUNTIME_FATAL in text:
                report["fatal"] = text.strip()
            elif text.startswith("error: "):  # the child's own sentence supersedes the rest
                out.write(line)
                report["said"], held, hold_until = True, b"", None
            elif hold_until or _RUNTIME_RECORD.match(text):
                held += line
                hold_until = hold_until or time.monotonic() + _HOLD_S
            else:
                out.write(line)
        out.flush()
    if report["fatal"] is None:
        out.write(held + pending)
        out.flush()
    return report


def start_watchdog(poll_seconds: float = 2.0, silence_seconds: float | None = None):
    """A daemon thread that stops this process, with one sentence, once another process
    has gone silent for `silence_seconds` (default half the heartbeat timeout).

    Needed because a collective waiting on a dead peer can block forever (NCCL does; gloo
    raises), and JAX's own reaction, once the heartbeat timeout has passed, is a fatal
    abort with a stack dump. Each process bumps a counter in the coordinator's key-value
    store every `poll_seconds` and watches the others' counters; without the coordinator
    (process 0 died) the runtime ends the process, and `supervise` says so. At a normal
    exit the thread stops first and leaves `_FINISHED` as its counter, so the others
    neither wait for its beats nor take the coordinator's shutdown for a loss.
    """
    if jax.process_count() == 1:
        return None
    client = _client()
    count, me = jax.process_count(), jax.process_index()
    silence = float(silence_seconds or _HEARTBEAT_TIMEOUT[0] / 2)
    peers = [p for p in range(count) if p != me]
    finishing = threading.Event()

    def watch():
        seen, changed, beat = {}, dict.fromkeys(peers, time.monotonic()), 0
        while not finishing.is_set():
            beat += 1
            try:
                client.key_value_set(f"{_WATCH_KEY}/{me}", str(beat), allow_overwrite=True)
                values = {k.rsplit("/", 1)[-1]: v for k, v in client.key_value_dir_get(_WATCH_KEY)}
            except Exception as err:  # the coordinator is gone
                if finishing.is_set():
                    return
                _stop(
                    f"process {me} of {count}: lost the coordinator "
                    f"({type(err).__name__}); {_RESTART}"
                )
            now = time.monotonic()
            for p in peers:
                if values.get(str(p)) != seen.get(p) or values.get(str(p)) == _FINISHED:
                    seen[p], changed[p] = values.get(str(p)), now
            dead = [p for p in peers if now - changed[p] > silence]
            if dead:
                _stop(
                    f"process {me} of {count}: process(es) {dead} silent for {silence:.0f} s "
                    f"(died, were killed or hang); {_RESTART}"
                )
            finishing.wait(poll_seconds)

    def finish():
        # Registered after JAX's own exit handler, so run before it shuts the client down.
        finishing.set()
        thread.join(timeout=5)
        try:
            client.key_value_set(f"{_WATCH_KEY}/{me}", _FINISHED, allow_overwrite=True)
        except Exception:
            pass  # the coordinator is gone already: nobody is left to tell

    thread = threading.Thread(target=watch, name="lcpr-peer-watchdog", daemon=True)
    thread.start()
    atexit.register(finish)
    return thread


def stop_if_peer_lost(err: BaseException) -> None:
    """In a multi-process run, turns an error from a collective whose peer died into a
    one-sentence exit (returns for any other error)."""
    if jax.process_count() == 1:
        return
    text = str(err).lower()
    if any(sign in text for sign in _LOST_PEER_SIGNS):
        first = str(err).strip().splitlines()[0][:160] if str(err).strip() else ""
        _stop(
            f"process {jax.process_index()} of {jax.process_count()}: a collective failed "
            f"because another process is gone ({type(err).__name__}: {first}); {_RESTART}"
        )


def main_first(name: str, fn, timeout_s: int = 6 * 3600):
    """`fn()` in process 0, then in the others once it is done (a barrier named `name`).

    For work that writes shared files, such as generating and caching the data: on a
    shared filesystem the others then find it done; on separate disks each does its own.
    """
    if jax.process_count() == 1:
        return fn()
    client = _client()
    _BARRIERS[0] += 1  # every process calls in the same order: ids match, never reused
    result = fn() if is_main() else None
    client.wait_at_barrier(f"lcpr_jax/{name}/{_BARRIERS[0]}", int(timeout_s * 1000))
    return result if is_main() else fn()


def define_flags():
    """Defines --multihost, --coordinator, --num_processes, --process_id, --heartbeat_timeout
    and --init_timeout (absl) for train.py and evaluate.py; returns `init_from_flags()`,
    which joins the processes when --multihost is given (and starts the watchdog)."""
    from absl import flags

    multihost = flags.DEFINE_bool(
        "multihost", False, "Join the other processes first (jax.distributed.initialize)."
    )
    coordinator = flags.DEFINE_string(
        "coordinator", None, "--multihost: HOST:PORT of process 0 (default: detected, e.g. SLURM)."
    )
    num_processes = flags.DEFINE_integer("num_processes", None, "--multihost: process count.")
    process_id = flags.DEFINE_integer("process_id", None, "--multihost: this process, 0..N-1.")
    heartbeat = flags.DEFINE_integer(
        "heartbeat_timeout",
        DEFAULT_HEARTBEAT_TIMEOUT,
        "--multihost: seconds before a silent process counts as dead (all then stop).",
    )
    init_timeout = flags.DEFINE_integer(
        "init_timeout", DEFAULT_INIT_TIMEOUT, "--multihost: seconds to wait for all to join."
    )

    def init_from_flags() -> None:
        if not multihost.value:
            if any(f.present for f in (coordinator, num_processes, process_id)):
                raise ConfigError(
                    "--coordinator/--num_processes/--process_id: they need --multihost"
                )
            return
        supervise()
        initialize(
            coordinator.value,
            num_processes.value,
            process_id.value,
            init_timeout=init_timeout.value,
            heartbeat_timeout=heartbeat.value,
        )
        start_watchdog()

    return init_from_flags


def exit_if_crashed(err: BaseException) -> None:
    """In a multi-process run, prints `err` with its traceback and exits at once with
    status 1 (returns otherwise).

    A normal exit would wait in JAX's shutdown barrier, which the other processes, blocked
    in their next collective with this one, never reach (until its 300 s timeout); gone at
    once, this process's sockets close and the others stop with one sentence.
    """
    if jax.process_count() == 1:
        return
    traceback.print_exception(err)
    exit_on_error(err, 1)


def exit_on_error(err: BaseException, code: int = 2) -> None:
    """Exits after a one-sentence error; in a multi-process run at once, since a normal
    exit would wait in JAX's shutdown barrier for processes that may never arrive."""
    if jax.process_count() > 1:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)
