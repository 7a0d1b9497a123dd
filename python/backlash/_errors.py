"""The exceptions the engine raises."""

from __future__ import annotations


class BacklashError(Exception):
    """An error of the backlash engine: a file it cannot read or write, a
    results folder another process is writing, or (subclasses) bad input
    and a failed case."""


class InputError(BacklashError, ValueError):
    """Bad input: a gun field, setting, study, fit or optimisation key, or
    argument that does not fit. The message names the key path, the value
    and the fix, as the command line's does; ``field`` is the key path (empty
    when the error names none)."""

    field: str

    def __init__(self, message: str, field: str = "") -> None:
        super().__init__(message)
        self.field = field


class CaseFailed(BacklashError, RuntimeError):
    """A case ran but failed (the tolerance could not be met, J ≤ 0): the
    command line's exit code 3."""
