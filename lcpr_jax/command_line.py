"""Flag parsing for train.py and evaluate.py: a bad --config becomes one sentence, not a
traceback (a syntax error in the file, an unknown key, an override of the wrong type)."""

from __future__ import annotations

import ast
import re
import sys

from absl import flags

from lcpr_jax.config_file import dotted_value, load_config, override_key
from lcpr_jax.errors import ConfigError, LcprError


def _config_span(argv) -> slice | None:
    """Where `argv` names the config file: `--config=F` (one argument) or `--config F`
    (two); None when it does not."""
    for i, arg in enumerate(argv):
        if arg.startswith("--config="):
            return slice(i, i + 1)
        if arg == "--config" and i + 1 < len(argv):
            return slice(i, i + 2)
    return None


def _config_file(argv) -> str:
    span = _config_span(argv)
    if span is None:
        return "configs/default.py"
    return argv[span.stop - 1].removeprefix("--config=")


def _override_naming(argv, key: str) -> str | None:
    """The `--config.a.b=v` argument whose path holds `key`, e.g. for an unknown key."""
    for arg in argv:
        if arg.startswith("--config.") and key in override_key(arg).split("."):
            return arg
    return None


def _kind(value) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int | float):
        return "number" if isinstance(value, float) else "int"
    if isinstance(value, tuple | list):
        return "sequence"
    return type(value).__name__


def _fits(old, new) -> bool:
    """Whether an override `new` has the kind of the config file's value `old`."""
    if old is None or new is None:
        return True
    if _kind(old) == "number":
        return _kind(new) in ("number", "int")
    if _kind(old) != _kind(new):
        return False
    if _kind(old) == "sequence" and len(old) and len(new):
        return all(_fits(old[0], item) for item in new)
    return True


def check_override_types(config, argv) -> None:
    """ConfigError naming the `--config.a.b=v` whose value is not of the kind the config
    file has there (config_flags checks numbers and strings, not a tuple's items)."""
    overrides = [a for a in argv if a.startswith("--config.") and "=" in a]
    if not overrides:
        return
    try:
        fresh = load_config(_config_file(argv))
    except Exception:  # e.g. a spec config_flags resolves otherwise: nothing to compare
        return
    for arg in overrides:
        dotted = override_key(arg)
        try:
            old, new = dotted_value(fresh, dotted), dotted_value(config, dotted)
        except (KeyError, AttributeError, TypeError):
            continue
        if not _fits(old, new):
            raise ConfigError(f"{arg}: {new!r} is not of the config's kind, expected e.g. {old!r}")


def describe(err: Exception, argv) -> str:
    """One sentence for an error raised while the flags (and the config file) were read."""
    if isinstance(err, SyntaxError):
        return (
            f"config file {err.filename or _config_file(argv)}: syntax error at line "
            f"{err.lineno} ({err.msg}), expected a Python file with get_config()"
        )
    if isinstance(err, LcprError | flags.Error):
        lines = [line for line in str(err).splitlines() if line.strip()]
        if any(line.startswith("Traceback") for line in lines):
            # config_flags wraps the config file's own error, traceback and all: keep the
            # flag and the last line (the error itself).
            flag = lines[0].split(": Error whilst", 1)[0]
            return f"{flag}: {lines[-1].strip()}"
        return lines[0] if lines else type(err).__name__
    if isinstance(err, OSError):
        return f"config file {_config_file(argv)}: not found or unreadable"
    if isinstance(err, AttributeError) and "'get_config'" in str(err):
        return (
            f"config file {_config_file(argv)}: has no get_config(variant) function, expected "
            "a Python file like configs/default.py"
        )
    if isinstance(err, AttributeError | KeyError):
        # The key is the message's first name: ml_collections may quote it twice and add
        # "Did you mean ...".
        found = re.search(r"[A-Za-z_]\w*", str(err.args[0]) if err.args else str(err))
        key = found.group(0) if found else ""
        arg = _override_naming(argv, key)
        if arg:
            return f"{arg}: the config has no key {key!r}{_key_hint(argv, arg, key)}"
    message = str(err).splitlines()[0] if str(err) else ""
    return f"--config {_config_file(argv)}: reading it raised {type(err).__name__} {message}"


def _key_hint(argv, arg: str, key: str) -> str:
    """ ", did you mean 'K'?" from the keys beside `key` in the config file, else the keys
    there when they are few, else " (a typo?)"."""
    import difflib

    parts = override_key(arg).split(".")
    parent = ".".join(parts[: parts.index(key)] if key in parts else parts[:-1])
    try:
        section = load_config(_config_file(argv))
        for part in parent.split(".") if parent else ():
            section = section[part]
        keys = [str(k) for k in section.keys()]
    except Exception:  # the file or the section cannot be read: no hint, still the sentence
        return " (a typo?)"
    where = f"{parent}." if parent else ""
    close = difflib.get_close_matches(key, keys, n=1)
    if close:
        return f", did you mean --config.{where}{close[0]}?"
    if len(keys) <= 12:
        return f"; {parent or 'the config'} has {', '.join(sorted(keys))}"
    return " (a typo?)"


# Fields of names that are not sequences: `--config.model.branches=image,points` as typed.
_NAME_FIELDS = ("model.branches", "eval.branches")


def _is_sequence_field(dotted: str) -> bool:
    """Fields that hold names: sequences (data.train_sequences, eval.sequences, ...; not
    data.synthetic_sequences, whose items are (name, preset, seed, frames) tuples) and
    _NAME_FIELDS."""
    last = dotted.split(".")[-1]
    sequences = last.endswith("sequences") and last != "synthetic_sequences"
    return sequences or dotted in _NAME_FIELDS


def sequence_names(text: str) -> tuple[str, ...]:
    """A sequence field's override as names, exactly as written: `00`, `00,02`, `(00, 02)`,
    `"('00',)"` and `05 06` all give strings (ml_collections would read `00` as the
    number 0, and `00,02` not at all). An empty text or `()` gives no name."""
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        value = None
    if isinstance(value, str):
        return (value,)
    if isinstance(value, tuple | list) and all(isinstance(v, str) for v in value):
        return tuple(value)
    stripped = text.strip().strip("()[]")
    parts = stripped.replace(",", " ").split()
    return tuple(p.strip("'\"") for p in parts if p.strip("'\""))


def quote_sequence_names(argv: list[str]) -> list[str]:
    """`argv` with every `--config.<...>sequences=V` rewritten as a tuple literal of names
    (see `sequence_names`), so a name stays a name whatever it looks like."""
    out, i = [], 0
    while i < len(argv):
        arg = argv[i]
        if arg.startswith("--config.") and _is_sequence_field(override_key(arg)):
            if "=" in arg:
                key, text = arg.split("=", 1)
            elif i + 1 < len(argv):  # `--config.eval.sequences 06`
                key, text = arg, argv[i + 1]
                i += 1
            else:
                out.append(arg)
                break
            arg = f"{key}={sequence_names(text)!r}"
        out.append(arg)
        i += 1
    return out


def config_file_first(argv: list[str]) -> list[str]:
    """`argv` with `--config=F` (or `--config F`) moved before every other argument:
    config_flags refuses a `--config.K=V` override that comes before the file it
    overrides, where a user writes flags in any order."""
    span = _config_span(argv)
    if span is None:
        return argv
    return [*argv[span], *argv[: span.start], *argv[span.stop :]]


def refuse_arguments(argv) -> None:
    """Exit 2 with one line when a command that takes only flags got positional arguments
    (absl's UsageError printed the whole usage text and exited 1)."""
    if len(argv) > 1:
        print(f"error: unexpected arguments {argv[1:]}: every option is a --flag", file=sys.stderr)
        sys.exit(2)


def define_config_file(default: str, help_text: str, **kwargs):
    """config_flags.DEFINE_config_file("config", ...), or exit 2 with one line.

    Without --config on the command line config_flags loads the default file and applies
    the --config.K=V overrides already here, at definition, so an unknown key there raised
    a traceback before `parse_flags` could describe it.

    sys.argv is put in `config_file_first` order here, before anything reads it:
    config_flags reads the overrides' names from sys.argv itself, not from the argv
    app.run hands the parser."""
    from ml_collections import config_flags

    sys.argv[1:] = config_file_first(sys.argv[1:])
    try:
        return config_flags.DEFINE_config_file("config", default, help_text, **kwargs)
    except Exception as err:  # the config file runs here: any error is the user's
        argv = sys.argv[1:]
        if not any(a == "--config" or a.startswith("--config=") for a in argv):
            argv = [*argv, f"--config={default}"]  # the file a hint should read keys from
        print(f"error: {describe(err, argv)}", file=sys.stderr)
        sys.exit(2)


def parse_flags(argv):
    """absl `flags_parser` for `app.run`: the remaining arguments, or exit 2 with one line.

    Overrides of sequence fields are read as names first (`quote_sequence_names`)."""
    try:
        argv = [argv[0], *quote_sequence_names(list(argv[1:]))] if argv else argv
        rest = flags.FLAGS(argv)
        named = any(a == "--config" or a.startswith("--config") for a in argv[1:])
        if named and "config" in flags.FLAGS:
            # config_flags defers a file it could not load to the first use of the config
            # (evaluate.py without --config never uses it: the run's config.json serves).
            config = flags.FLAGS["config"].value
            config.get("model")
            check_override_types(config, argv[1:])
        return rest
    except Exception as err:  # the user's config file runs here: any error is theirs
        print(f"error: {describe(err, argv[1:])}", file=sys.stderr)
        sys.exit(2)
