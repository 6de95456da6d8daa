"""Errors that the CLI turns into one clear line and a non-zero exit (no traceback)."""


class ErmrlError(Exception):
    """A user-facing error: the message says what is wrong and how to fix it."""

    exit_code = 2


class ConfigError(ErmrlError):
    """A flag or config value is out of range or inconsistent."""


class EnvError(ErmrlError):
    """The environment cannot be made or is not a continuous-control task."""


class RunDirError(ErmrlError):
    """The run folder is missing, corrupt, or already holds a run."""
