"""Opening a `.npy` file whose header or data may be damaged: one DataError, any damage."""

from __future__ import annotations

import os
import tokenize
from pathlib import Path

import numpy as np

from lcpr_jax.errors import DataError

# What numpy raises for a damaged file: a short or missing header or data (ValueError,
# EOFError), a header that is not a Python literal (SyntaxError, tokenize.TokenError),
# a shape too large to address (OverflowError), an unreadable file (OSError).
DAMAGED = (OSError, ValueError, EOFError, SyntaxError, tokenize.TokenError, OverflowError)


def open_npy(path: str | os.PathLike, what: str, mmap_mode: str = "r") -> np.ndarray:
    """The array of `path`, memory-mapped (a header claiming more data than the file holds
    is then an error, not an attempt to allocate it); DataError "`what` `path`: ..." when
    the file is not one readable .npy array."""
    path = Path(path)
    try:
        arr = np.load(path, mmap_mode=mmap_mode, allow_pickle=False)
    except DAMAGED as err:
        reason = str(err).splitlines()[0][:120] if str(err) else type(err).__name__
        raise DataError(f"{what} {path}: not a readable .npy array ({reason})") from None
    if not isinstance(arr, np.ndarray):
        raise DataError(f"{what} {path}: an .npz archive, expected one .npy array")
    return arr
