"""Exception types the project raises for problems a user can fix."""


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
