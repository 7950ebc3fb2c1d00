"""Exception classes of the toolkit, one per kind of failure.

Each subclasses the builtin a caller would expect (bad data is a ``ValueError``, a missing file a
``FileNotFoundError``), so library users can catch either. The CLI turns them into one line and an
exit code: 2 for usage and data errors, 1 for a well-posed problem without a solution.
"""

from __future__ import annotations

import os

__all__ = [
    "DataError",
    "EvidenceError",
    "FewRepeats",
    "FitError",
    "InfeasibleDesign",
    "MissingFileError",
    "RunnerError",
    "ToolkitError",
    "UsageError",
]


class ToolkitError(Exception):
    """Base class of every error the toolkit raises on purpose."""

    exit_code: int = 2


class DataError(ToolkitError, ValueError):
    """Input data that breaks its contract; says the file, the column and, if any, the row.

    Parameters
    ----------
    message : str
        What is wrong, in words a rig operator understands.
    file : str, optional
        The file the bad data came from.
    column : str, optional
        The offending column.
    row : int, optional
        Zero-based row index within the file.
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        column: str | None = None,
        row: int | None = None,
    ) -> None:
        self.message = message
        self.file = file
        self.column = column
        self.row = row
        super().__init__(str(self))

    def __str__(self) -> str:
        where = []
        if self.file is not None:
            where.append(str(self.file))
        if self.column is not None:
            where.append(f"column '{self.column}'")
        if self.row is not None:
            where.append(f"row {self.row}")
        return f"{': '.join([', '.join(where), self.message]) if where else self.message}"


class UsageError(ToolkitError, ValueError):
    """An option or argument out of its domain (alpha outside (0, 1), an unknown name, ...)."""


class MissingFileError(ToolkitError, FileNotFoundError):
    """An input file (or folder) that does not exist: ``FILE: no such file``.

    Parameters
    ----------
    path : path-like
        The file that was asked for.
    what : str
        What it should have been (``file``, ``file or directory``, ``export folder``).
    """

    def __init__(self, path: str | os.PathLike[str], what: str = "file") -> None:
        self.what = what
        super().__init__(f"{os.fspath(path)}: no such {what}")
        self.filename = os.fspath(path)

    def __str__(self) -> str:
        return str(self.args[0])


class EvidenceError(DataError):
    """A controller table that states more than the evidence it carries supports: a deadzone or
    range where its certificate's bounds break condition (10), nodes other than the measured ones,
    a node stronger or longer than any pulse measured (``toolkit export``, ``toolkit verify``)."""


class InfeasibleDesign(ToolkitError, ValueError):
    """No node set satisfies condition (10) at the requested alpha and deadzone."""

    exit_code = 1


class FewRepeats(ToolkitError, ValueError):
    """A design whose bounds rest on fewer repeats than their coverage and confidence need."""

    exit_code = 1


class FitError(ToolkitError, RuntimeError):
    """A fit of the response curves that the solver could not solve."""

    exit_code = 1


class RunnerError(ToolkitError, RuntimeError):
    """A rig's runner failed, wrote nothing, or wrote experiments that are not the plan's.

    The message names the runner, the round and the file (``toolkit campaign``); exit code 2.
    """
