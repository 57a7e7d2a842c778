"""The exception family the CLI turns into one-line messages (defined in stages)."""
from stages.errors import ConfigError, InputError, MonoposeError

__all__ = ["MonoposeError", "InputError", "ConfigError"]
