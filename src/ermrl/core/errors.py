"""Errors that the CLI turns into one clear line and a non-zero exit (no traceback)."""

from __future__ import annotations


class ErmrlError(Exception):
    """A user-facing error: the message says what is wrong and how to fix it."""

    exit_code = 2


class ConfigError(ErmrlError):
    """A flag or config value is out of range or inconsistent."""


class EnvError(ErmrlError):
    """The environment cannot be made or is not a continuous-control task."""


class RunDirError(ErmrlError):
    """The run folder is missing, corrupt, or already holds a run."""


class NonFiniteError(ErmrlError):
    """Training produced NaN or inf; the last good checkpoint is kept."""

    exit_code = 3


class WriteError(ErmrlError):
    """A file could not be written (a full disk, a lost mount, no permission); every file written
    before it is intact (atomic writes; CSV rows after the last checkpoint are cut on resume)."""

    exit_code = 4

    @classmethod
    def of(cls, e: OSError, then: str) -> WriteError:
        where = f" '{e.filename}'" if e.filename else ""
        return cls(f"writing{where} failed: {e.strerror or e} (errno {e.errno}); {then}")


class Stopped(ErmrlError):
    """SIGINT or SIGTERM: the run wrote a checkpoint and stopped; `ermrl resume` continues it."""

    def __init__(self, message: str, signum: int) -> None:
        super().__init__(message)
        self.exit_code = 128 + signum
