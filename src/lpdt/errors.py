"""The one exception type that the CLI turns into a single clear error line."""

from __future__ import annotations


class LpdtError(Exception):
    """A user-facing error: the message names the problem and the fix.

    The CLI prints ``error: <message>`` and exits with status 2 instead of a
    traceback. Library users can catch it like any exception; subclasses of
    ``ValueError``/``FileNotFoundError`` below keep the usual ``except`` working.
    """


class ConfigError(LpdtError, ValueError):
    """A configuration key or value is wrong."""


class DataError(LpdtError, FileNotFoundError):
    """A dataset or checkpoint is missing, incomplete or corrupt."""


class MissingDependency(LpdtError, ImportError):
    """An optional extra is not installed; the message gives the pip command."""


class RunBusy(LpdtError, RuntimeError):
    """A run folder is being trained (or evaluated by a sweep) by another process right now."""
