"""The supervisor: runs the command again in a child and turns the runtime's fatal report into
one sentence."""

from __future__ import annotations

import os
import re
import select
import signal
import subprocess
import sys
import time

from lcpr_jax.multihost.watchdog import _RESTART, LOST_PEER_EXIT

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
