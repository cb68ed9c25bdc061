"""Damaged inputs for the fuzz tests: strategies that break a valid file the ways disks,
copies and scripts do, and the check that a reader either reads or names the file."""

from __future__ import annotations

import contextlib
import resource
import warnings
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lcpr_jax.errors import DataError

# A fixed seed (derandomize) and no deadline: the same damages on every machine and run,
# however loaded. `make test` runs FAST_EXAMPLES per reader, `make test-slow` SLOW_EXAMPLES.
settings.register_profile(
    "fuzz",
    derandomize=True,
    deadline=None,
    database=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
FAST_EXAMPLES = 100
SLOW_EXAMPLES = 1000
BUDGETS = [
    pytest.param(FAST_EXAMPLES, id=f"{FAST_EXAMPLES}"),
    pytest.param(SLOW_EXAMPLES, id=f"{SLOW_EXAMPLES}", marks=pytest.mark.slow),
]

# Numbers a damaged text file may hold in place of a good one.
BAD_NUMBERS = [
    "nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e400", "-1e309", "1e300", "-1e12",
    "1e-400", "0", "-0", "", "x", "1,5", "0x1p3", "1_0", "--1", "1e", ".", "\u0661", "12 13",
    "\t", "\u00e9", "\x00", "1e9999999",
]  # fmt: skip


# What a reader may allocate beyond the process's size while the examples run.
READER_MEMORY_BYTES = 4 << 30


@contextlib.contextmanager
def memory_cap(extra_bytes: int = READER_MEMORY_BYTES):
    """The address space capped at its size now plus `extra_bytes`: a reader that asks
    for gigabytes (Open3D did, for a damaged .pcd header) fails the test with
    MemoryError and the example, where the OOM killer ended the pytest worker."""
    try:
        with open("/proc/self/statm") as f:
            used = int(f.read().split()[0]) * resource.getpagesize()
    except OSError:  # not Linux: no cap, the examples still run
        yield
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = used + extra_bytes
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def run(budget: int, strategy, check) -> None:
    """`check(example)` for `budget` examples of `strategy`, under the fuzz profile and
    `memory_cap`."""
    profile = settings(settings.get_profile("fuzz"), max_examples=budget)
    with memory_cap():
        profile(given(strategy)(check))()


def read_or_named_error(read, path: Path, *also_named: str):
    """`read()`'s result, or None after a DataError whose one-line message names `path`
    (or one of `also_named`); any other exception fails the test with its traceback."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # conversions and dropped points warn; not checked here
        try:
            return read()
        except DataError as err:
            message = str(err)
            names = (Path(path).name, *also_named)
            assert any(n in message for n in names), f"{names} not in {message!r}"
            assert "Traceback" not in message
            assert message.count("\n") == 0 or Path(path).name in message.splitlines()[0]
            return None


@st.composite
def damaged_bytes(draw, original: bytes):
    """Byte-level damage: truncation anywhere, random bytes, an overwritten, inserted or
    deleted stretch, a flipped byte, an empty file, the file twice."""
    n = len(original)
    kind = draw(
        st.sampled_from(
            [
                "truncate",
                "random",
                "overwrite",
                "insert",
                "delete",
                "flip",
                "empty",
                "twice",
                "same",
            ]
        )  # fmt: skip
    )
    at = draw(st.integers(0, n))
    junk = draw(st.binary(min_size=1, max_size=64))
    if kind == "truncate":
        return original[:at]
    if kind == "random":
        return draw(st.binary(max_size=2 * n + 16))
    if kind == "overwrite":
        return original[:at] + junk + original[at + len(junk) :]
    if kind == "insert":
        return original[:at] + junk + original[at:]
    if kind == "delete":
        return original[:at] + original[at + len(junk) :]
    if kind == "flip" and n:
        i = min(at, n - 1)
        return original[:i] + bytes([original[i] ^ draw(st.integers(1, 255))]) + original[i + 1 :]
    if kind == "empty":
        return b""
    if kind == "twice":
        return original + original
    return original


def _tokens(line: str, sep: str | None) -> list[str]:
    return line.split(sep) if sep else line.split()


@st.composite
def damaged_lines(draw, original: str, sep: str | None = None, keep_first: bool = False):
    """Line- and number-level damage of a text table: a number replaced by NaN, inf, an
    absurd magnitude or garbage; rows duplicated, dropped, swapped, reversed, shuffled;
    a field added or removed; blank lines; another encoding. Returns bytes."""
    lines = original.splitlines()
    first = 1 if keep_first else 0
    body = list(range(first, len(lines)))
    kind = draw(
        st.sampled_from(
            [
                "number",
                "number",
                "number",
                "duplicate",
                "drop",
                "swap",
                "reverse",
                "shuffle",
                "add_field",
                "drop_field",
                "blank",
                "encoding",
                "crlf",
                "float",
            ]
        )  # fmt: skip
    )
    out = list(lines)
    row = draw(st.sampled_from(body)) if body else 0
    if kind in ("number", "float", "add_field", "drop_field") and body:
        tokens = _tokens(out[row], sep)
        j = draw(st.integers(0, max(len(tokens) - 1, 0)))
        if kind == "number":
            tokens[j] = draw(st.sampled_from(BAD_NUMBERS) | st.text(max_size=6))
        elif kind == "float":
            tokens[j] = repr(draw(st.floats(allow_nan=True, allow_infinity=True)))
        elif kind == "add_field":
            tokens.insert(j, draw(st.sampled_from(["0", "1.5", "nan", "x"])))
        else:
            tokens.pop(j)
        out[row] = (sep or " ").join(tokens)
    elif kind == "duplicate" and body:
        out.insert(row, out[row])
    elif kind == "drop" and body:
        out.pop(row)
    elif kind == "swap" and len(body) > 1:
        other = draw(st.sampled_from(body))
        out[row], out[other] = out[other], out[row]
    elif kind == "reverse":
        out[first:] = out[first:][::-1]
    elif kind == "shuffle":
        out[first:] = draw(st.permutations(out[first:]))
    elif kind == "blank":
        out.insert(draw(st.integers(0, len(out))), draw(st.sampled_from(["", "  ", "\t"])))
    text = "\n".join(out) + "\n"
    if kind == "encoding":
        accented = text.replace("0", "\u00e9", 1) if draw(st.booleans()) else text
        return accented.encode(draw(st.sampled_from(["utf-16", "utf-32", "latin-1", "cp1252"])))
    if kind == "crlf":
        return text.replace("\n", "\r\n").encode()
    return text.encode()


def damaged_text(original: str, sep: str | None = None, keep_first: bool = False):
    """Either kind of damage to a text file (bytes)."""
    return damaged_lines(original, sep, keep_first) | damaged_bytes(original.encode())
