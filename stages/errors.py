"""The one exception family of monopose.

Every error that a user can cause (a bad file, a bad option) is a
:class:`MonoposeError`; the CLI prints its message on one line and exits non-zero.
"""


class MonoposeError(Exception):
    """A problem with the user's input, stated in one line naming the file or option."""


class InputError(MonoposeError):
    """An input file (clip, camera, video, truth, model) is missing or malformed."""


class ConfigError(MonoposeError):
    """A configuration key or value is unknown or out of range."""
