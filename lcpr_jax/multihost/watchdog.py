"""Stopping at once, with one sentence, when a peer process is lost: the watchdog and the exits."""

from __future__ import annotations

import atexit
import os
import sys
import threading
import time
import traceback

import jax

from lcpr_jax.multihost.runtime import _client

# Seconds a process waits (heartbeats) for a silent peer, once running, before the
# distributed runtime declares it dead and stops this process.
DEFAULT_HEARTBEAT_TIMEOUT = 100

# Exit status of a process that stopped because another one died.
LOST_PEER_EXIT = 3
_WATCH_KEY = "lcpr_jax/watchdog"
_FINISHED = "finished"  # the counter of a process that exits normally
_HEARTBEAT_TIMEOUT = [DEFAULT_HEARTBEAT_TIMEOUT]  # as given to initialize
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
