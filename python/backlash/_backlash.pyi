"""The compiled core of backlash (``backlash._backlash``)."""

from collections.abc import Callable
from typing import Any, final

__all__ = ["command", "read_table", "version", "study_info", "file_name", "simulate_dict", "Table"]

def command(argv: list[str], progress: Callable[[int], Any] | None = None, allow_case_failure: bool = False) -> str:
    """Runs a command of the command line in-process; returns what it printed."""

def read_table(path: str) -> Table:
    """Reads a Parquet table the engine wrote."""

def simulate_dict(
    gun_file: str | None, sets: list[tuple[str, str]], rtol: float, atol: float, t_end: float
) -> dict[str, Any]:
    """One case's reductions as ``backlash simulate --json`` prints them."""

def version() -> str:
    """The engine's version."""

def study_info(path: str) -> tuple[str, int, float]:
    """A study file's name, number of cases and the bytes its run needs while it runs."""

def file_name(command: str, path: str) -> str:
    """The name of a fit or optimisation file."""

@final
class Table:
    """A table exported through the Arrow PyCapsule interface."""

    @property
    def height(self) -> int: ...
    def buffer_address(self, name: str) -> int: ...
    def __arrow_c_stream__(self, requested_schema: object | None = None) -> object: ...
