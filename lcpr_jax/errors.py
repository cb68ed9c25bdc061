"""Exception types the project raises for problems a user can fix, and the small checks
modules of several layers share: a count (`checked_count`) and an output path the command
line names (`writable_dir`, `writable_file`), checked before the expensive work starts, and
the swap of a finished output over an earlier one (`replace_entries`)."""

import contextlib
import os
import tempfile
from pathlib import Path


class LcprError(Exception):
    """Base class: a one-sentence message naming the file or value at fault."""


class DataError(LcprError, ValueError):
    """Input data (a scan, an image, a pose file, a cache) is missing or malformed."""


class ConfigError(LcprError, ValueError):
    """A configuration value is unknown or inconsistent."""


class CheckpointError(LcprError):
    """A checkpoint directory is corrupt or belongs to an incompatible config."""


class TrainingError(LcprError):
    """Training cannot go on (for example the loss became non-finite)."""


class MissingPackageError(LcprError, ImportError):
    """An optional package (an extra of pyproject.toml) is needed here and not installed."""


class OutputError(LcprError):
    """An output folder or file (--out, --workdir) cannot be written."""


def checked_count(value, name: str) -> int:
    """`value` when it is an integer >= 1 (a count: point draws, turns of the cloud), else
    ConfigError naming `name`. It sits here, the lowest layer, because models and
    evaluation both check such counts."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{name}: {value!r}, expected an integer >= 1")
    return value


def _not_a_folder(folder: Path, named: Path, label: str) -> OutputError | None:
    """OutputError when `folder`, or the nearest of its parents that exists, is not a folder;
    its message names that path unless it is `named`, the one `label` names."""
    existing = next(p for p in (folder, *folder.parents) if os.path.lexists(p))
    if existing.is_dir():
        return None
    kind = "is a file, expected a folder" if existing.is_file() else "is not a folder"
    return OutputError(f"{label}: {kind}" if existing == named else f"{label}: {existing} {kind}")


def _probe(folder: Path, named: Path, label: str, create: bool) -> None:
    """Makes `folder` (and missing parents) and a temporary file in it, which is deleted; a
    mode bit, a read-only mount or an immutable folder all show here (mkdir alone may
    succeed where a file cannot be made). With create False the folders made go again."""
    error = _not_a_folder(folder, named, label)
    if error:
        raise error
    made = [p for p in (folder, *folder.parents) if not os.path.lexists(p)]  # deepest first
    try:
        folder.mkdir(parents=True, exist_ok=True)
        handle, probe = tempfile.mkstemp(prefix=".lcpr-write-check-", dir=folder)
        os.close(handle)
        os.unlink(probe)
    except OSError as err:
        raise OutputError(f"{label}: cannot write there ({err.strerror or err})") from None
    finally:
        if not create:
            for path in made:
                with contextlib.suppress(OSError):  # not made, or no longer empty
                    path.rmdir()


def writable_dir(path: str | os.PathLike, what: str, create: bool = True) -> Path:
    """`path` as a Path once a file can be written in it, else OutputError naming `what`
    (e.g. "--out") and `path`: "--out /x: cannot write there (Permission denied)",
    "--out /x: is a file, expected a folder". create: leave the folder made (with its
    parents) when it was missing; False checks that it could be made and removes it again,
    for callers where another check may still fail before anything is written."""
    path = Path(path)
    _probe(path, path, f"{what} {path}", create)
    return path


def writable_file(path: str | os.PathLike, what: str, create: bool = False) -> Path:
    """`path` as a Path once the file can be written (an existing file: opened for appending,
    which changes nothing; a new one: its folder as `writable_dir`), else OutputError naming
    `what` and `path`. create: leave the file's missing folders made."""
    path = Path(path)
    label = f"{what} {path}"
    if path.is_dir():
        raise OutputError(f"{label}: is a folder, expected a file")
    if not path.exists():
        _probe(path.parent, path, label, create)
        return path
    try:
        with path.open("ab"):
            pass
    except OSError as err:
        raise OutputError(f"{label}: cannot write there ({err.strerror or err})") from None
    return path


def replace_entries(built: Path, out: Path, aside: Path, names, what: str) -> None:
    """Moves the entries `names` of the complete folder `built` into `out` (made when
    missing), those already in `out` first into `aside`: renames, so `built`, `aside` and
    `out` must be on one disk. Out go in the order of `names`, in the reverse order, so the
    first name (say an index of the others) is gone first and back last. A rename that
    fails puts back what had moved and is an OutputError naming `what` and `out`; `out`
    itself (a link, its mode) and its other entries stay as they were."""
    names = list(names)
    out.mkdir(exist_ok=True)
    moved = []  # (from, to), in order
    try:
        for name in names:
            if os.path.lexists(out / name):
                os.rename(out / name, aside / name)
                moved.append((out / name, aside / name))
        for name in reversed(names):
            if os.path.lexists(built / name):
                os.rename(built / name, out / name)
                moved.append((built / name, out / name))
    except OSError as err:
        for source, target in reversed(moved):
            with contextlib.suppress(OSError):
                os.rename(target, source)
        raise OutputError(
            f"{what} {out}: cannot replace its files ({err.strerror or err})"
        ) from None
