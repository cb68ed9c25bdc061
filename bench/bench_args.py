"""argparse types for the bench scripts' counts: a negative or zero count is argparse's one
`error:` line and exit 2 at parse time, not a NumPy traceback (or a run that never ends)
minutes into a benchmark."""

from __future__ import annotations

import argparse


def count(text: str) -> int:
    """An integer >= 1 (a size, a batch, a number of rounds)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: expected an integer >= 1")
    return value


def counts(text: str) -> list[int]:
    """A comma-separated list of integers >= 1, e.g. "1,16"."""
    return [count(part) for part in text.split(",")]
