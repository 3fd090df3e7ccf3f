"""User-facing errors.

Anything a user can cause (a missing file, a malformed calib or pose file, an
unreadable image, a wrong shape, a bad argument) raises :class:`SavoError` with a
message that names the file and what is wrong. The CLI prints it as one line
and exits non-zero, without a traceback. Programming errors stay ordinary
exceptions and keep their tracebacks.
"""

from __future__ import annotations

from pathlib import Path


class SavoError(Exception):
    """An error caused by user input; the message is shown verbatim."""


class DataError(SavoError):
    """A dataset file is missing, unreadable or malformed."""

    def __init__(self, path: str | Path | None, problem: str):
        self.path = None if path is None else Path(path)
        self.problem = problem
        super().__init__(problem if path is None else f"{path}: {problem}")


class ConfigError(SavoError):
    """A config file or override is invalid."""


class ArgumentError(SavoError):
    """A command-line argument or function argument is out of range or inconsistent
    (the message names the argument, the value and what is expected)."""
