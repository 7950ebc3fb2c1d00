"""Exception classes of the toolkit, one per kind of failure.

Each subclasses the builtin a caller would expect (bad data is a ``ValueError``, a missing file a
``FileNotFoundError``), so library users can catch either. The CLI turns them into one line and an
exit code: 2 for usage and data errors, 1 for a well-posed problem without a solution.

What the operating system refuses (a symbolic link loop, a full disk, a read-only file system, a
permission, a folder where a file was expected) is a :class:`FileSystemError`, also an
``OSError`` with its ``errno``: :func:`file_system_error` says it in plain words, naming the path
(``cannot write out.parquet: no space left on device``).
"""

from __future__ import annotations

import errno
import os
import signal

__all__ = [
    "FILE_SYSTEM_ERRORS",
    "DataError",
    "EvidenceError",
    "FewRepeats",
    "FileSystemError",
    "FitError",
    "InfeasibleDesign",
    "Interrupted",
    "MissingFileError",
    "RunnerError",
    "ToolkitError",
    "UsageError",
    "file_system_error",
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


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped a campaign while its runner measured; the runner was ended first.

    A ``KeyboardInterrupt``, so that what handles Ctrl-C handles SIGTERM alike. The CLI prints the
    message and exits with 128 + the signal's number (130 for SIGINT, 143 for SIGTERM).

    Parameters
    ----------
    signum : int
        The signal that stopped it.
    message : str, optional
        What was stopped, and how to go on (default: the signal's name).
    """

    def __init__(self, signum: int, message: str = "") -> None:
        self.signum = int(signum)
        super().__init__(message or f"stopped by {signal.Signals(self.signum).name}")

    @property
    def exit_code(self) -> int:
        """The exit status of a process stopped by the signal: 128 + its number."""
        return 128 + self.signum


FILE_SYSTEM_ERRORS: dict[int, str] = {
    errno.ENOSPC: "no space left on device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.ELOOP: "a symbolic link loop (too many levels of symbolic links)",
    errno.EISDIR: "is a directory, not a file",
    errno.ENOTDIR: "a part of the path is not a directory",
    errno.ENAMETOOLONG: "file name too long",
    errno.ENOENT: "no such file or directory",
}
"""What happened, in plain words, for the errors of the file system a user can meet and fix
(errno -> words); any other errno is said in the system's words (``os.strerror``)."""


class FileSystemError(ToolkitError, OSError):
    """A file or folder the operating system refused (``cannot write FILE: no space left on
    device``); exit code 2.

    Parameters
    ----------
    path : path-like
        The file or folder the toolkit was reading or writing (the destination, not a temporary
        name beside it).
    code : int
        The ``errno`` (:data:`FILE_SYSTEM_ERRORS` words it).
    action : str, optional
        What the toolkit was doing with it, ``read`` or ``write``; the message starts ``cannot
        read`` / ``cannot write`` when given, with the path alone when not.
    words : str, optional
        What happened, where the errno's words (:data:`FILE_SYSTEM_ERRORS`) say less (a file
        given where a folder is expected: ``is a file, not a directory``).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        code: int,
        action: str | None = None,
        *,
        words: str | None = None,
    ) -> None:
        words = words or FILE_SYSTEM_ERRORS.get(code) or os.strerror(code).lower()
        super().__init__(code, words, os.fspath(path))
        self.action = action

    def __str__(self) -> str:
        head = self.filename if self.action is None else f"cannot {self.action} {self.filename}"
        return f"{head}: {self.strerror}"


def file_system_error(
    err: OSError, path: str | os.PathLike[str] | None = None, action: str | None = None
) -> OSError:
    """An ``OSError`` as the toolkit says it: one line naming the path and what happened.

    Parameters
    ----------
    err : OSError
        The error the operating system (or a library on it: pyarrow, matplotlib) raised.
    path : path-like, optional
        The file or folder it concerns, when the caller knows better than the error (the
        destination of an atomic write, not its temporary file); by default the error's own
        file name (the destination of a rename, ``filename2``, where it has one).
    action : str, optional
        ``read`` or ``write``: what the toolkit was doing (see :class:`FileSystemError`).

    Returns
    -------
    OSError
        ``err`` itself when it is a toolkit error already, or has no ``errno`` (the toolkit's own
        ``FileExistsError("out: exists and is not empty ...")`` says itself); otherwise a
        :class:`FileSystemError` of its ``errno`` (the path unknown: ``?``).
    """
    if isinstance(err, ToolkitError) or err.errno is None:
        return err
    if path is None:
        path = err.filename2 if err.filename2 is not None else err.filename
    return FileSystemError("?" if path is None else path, err.errno, action)
