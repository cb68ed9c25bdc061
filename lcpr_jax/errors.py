"""Exception types the project raises for problems a user can fix, and the one value check
modules of several layers share (`checked_count`)."""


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


def checked_count(value, name: str) -> int:
    """`value` when it is an integer >= 1 (a count: point draws, turns of the cloud), else
    ConfigError naming `name`. It sits here, the lowest layer, because models and
    evaluation both check such counts."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{name}: {value!r}, expected an integer >= 1")
    return value
