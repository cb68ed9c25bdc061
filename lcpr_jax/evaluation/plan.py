"""What an evaluation covers: the config resolved from the workdir and the command line, and
the sets of sequences that make the tables' columns."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lcpr_jax.config_file import dotted_value, override_key
from lcpr_jax.errors import ConfigError


@dataclass(frozen=True)
class EvalSet:
    """One column of the tables: a loop sequence, or query sequence(s) against a database."""

    name: str
    queries: tuple[str, ...]
    database: tuple[str, ...] = ()


def eval_sets(config, protocol: str, sequences=None) -> list[EvalSet]:
    """The table columns. `sequences` overrides the config: loop: each sequence on its own;
    split: the first is the database, each further one a query sequence."""
    e = config.eval
    if protocol == "loop":
        seqs = tuple(sequences) if sequences else tuple(e.sequences)
        if not seqs:
            raise ConfigError("eval.sequences is empty: expected at least one sequence to evaluate")
        return [EvalSet(str(s), (str(s),)) for s in seqs]
    if protocol == "split":
        if sequences:
            if len(sequences) < 2:
                raise ConfigError(
                    f"--sequences {' '.join(sequences)}: the split protocol needs a database "
                    "sequence then at least one query sequence"
                )
            db, queries = (str(sequences[0]),), [str(s) for s in sequences[1:]]
        else:
            db, queries = tuple(str(s) for s in e.database_sequences), list(e.query_sequences)
        if not db or not queries:
            raise ConfigError(
                "eval.database_sequences / eval.query_sequences: the split protocol needs both"
            )
        return [EvalSet(f"{q}", (str(q),), db) for q in queries]
    raise ConfigError(f"eval.protocol={protocol!r}: expected 'loop' or 'split'")


def needed_sequences(sets: list[EvalSet]) -> list[str]:
    """Every sequence the sets read, database and queries, in first-use order."""
    out = []
    for s in sets:
        for name in (*s.database, *s.queries):
            if name not in out:
                out.append(name)
    return out


def same_inputs(a, b) -> bool:
    """Whether data configs `a` and `b` give a network the same inputs (one cache serves both)."""
    keys = ("format", "root", "image_size", "num_points", "max_range", "ground_normalise")
    from lcpr_jax.data.range_cache import range_image_params

    return (
        all(a.get(k) == b.get(k) for k in keys)
        and a.point_scale == b.point_scale
        and range_image_params(a) == range_image_params(b)  # range images attached or not
    )


# Data keys that shape the network's inputs: always those the run was trained with.
TRAINED_INPUT_KEYS = ("image_size", "num_points", "point_scale", "max_range", "ground_normalise")


# Model keys no parameter depends on: `--config.model.K=V` on evaluate's command line
# applies them to a trained run (every other model key is the run's).
EVALUATION_MODEL_KEYS = ("branch_weighting",)


def resolve_config(
    cli_config, workdir: Path, file_given: bool = False, overrides=(), model_keys=()
):
    """The config an evaluation of the run in `workdir` uses: its saved config.json, with
    what the command line chose; the command line's config alone when none is saved.

    `file_given` (a config file named on the command line, e.g. configs/usvinland.py): its
    eval section replaces the saved one, and its data section (format, root, sequences,
    cache) too, except the network's input keys (TRAINED_INPUT_KEYS), which stay as
    trained. `overrides`: the dotted keys of the `--config.K=V` given ("eval.point_draws",
    "data.root"); without a file each replaces the saved value and nothing else does (the
    rest of the eval section stays the run's own, not the default variant's); a trained
    input key stays as trained. Model and checkpoint come from the workdir, but for
    `model_keys` (of EVALUATION_MODEL_KEYS), taken from the command line's config."""
    from lcpr_jax.runs.config_store import CONFIG_FILE, read_config

    if not (Path(workdir) / CONFIG_FILE).is_file():
        return cli_config
    import ml_collections

    saved = read_config(workdir)
    if file_given:
        saved.eval = ml_collections.ConfigDict(cli_config.eval.to_dict())
        data = cli_config.data.to_dict()
        for key in TRAINED_INPUT_KEYS:
            if key in saved.data:
                data[key] = saved.data[key]
        saved.data = ml_collections.ConfigDict(data)
    else:
        for dotted in overrides:
            section, _, key = dotted.partition(".")
            if section in ("eval", "data") and key and key not in TRAINED_INPUT_KEYS:
                _set_dotted(saved, dotted, dotted_value(cli_config, dotted))
    for key in model_keys:
        if key not in EVALUATION_MODEL_KEYS:
            raise ValueError(f"model.{key} is the trained run's: {EVALUATION_MODEL_KEYS=}")
        saved.model[key] = cli_config.model[key]
    return saved


def _set_dotted(config, dotted: str, value) -> None:
    """config[a][b] = value for "a.b", where the saved value's type may differ or the saved
    run lack it and its section (a key or section a release added, an old run's None)."""
    import ml_collections

    *parents, last = dotted.split(".")
    for key in parents:
        if key not in config:
            config[key] = ml_collections.ConfigDict()
        config = config[key]
    if last in config:
        del config[last]
    config[last] = value


def overrides_given(args) -> list[str]:
    """The dotted keys of the `--config.K=V` arguments among `args`."""
    return [override_key(a) for a in args if a.startswith("--config.")]


def model_keys_given(args) -> tuple[list[str], list[str]]:
    """Command-line args -> (EVALUATION_MODEL_KEYS set with --config.model.K=V, the dotted
    keys set that way that evaluation ignores: the other model keys and the network's
    input keys of data)."""
    given = overrides_given(args)
    model = [k.removeprefix("model.") for k in given if k.startswith("model.")]
    used = [k for k in model if k in EVALUATION_MODEL_KEYS]
    inputs = [k for k in given if k.startswith("data.") and k[5:] in TRAINED_INPUT_KEYS]
    return used, [f"model.{k}" for k in model if k not in EVALUATION_MODEL_KEYS] + inputs
