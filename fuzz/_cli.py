"""The ``toolkit`` command line run in-process, and the error contract every run must keep.

The contract (README, "Errors and exit codes"; ``toolkit/cli.py``), as :func:`run_checked`
asserts it on every fuzz input:

* the command ends by exiting with 0, 1 (a design or certificate that fails) or 2 (a usage or data
  error); any other exception escaping the command is a bug (a traceback for the user);
* exit 0: nothing on stderr (the summaries and their warnings go to stdout), and the outputs the
  command always writes on success exist;
* exit 2 (usage and data errors): stderr is exactly one line, ``error: ...`` ending in a newline;
* exit 1 (no design, a certificate that fails): stderr begins with that line, and a design's
  diagnosis may follow it (``no segment serves d = 128 ...``, ``what would help:``, as
  ``toolkit.design.diagnosis`` writes it), lines of text, none empty, no traceback; ``verify``'s
  verdict (the runtimes did not reach ``--min-success``) is instead its report on stdout, ending
  in a line ``FAILED: ...``, with nothing on stderr;
* no Python warning is emitted (a fresh process would print it on stderr, beside or instead of the
  one ``error:`` line);
* a failed command leaves nothing behind: none of its outputs, no temporary file beside them.

stdout and stderr are the Python streams (``sys.stdout``/``sys.stderr``); a native library writing
to file descriptor 2 directly is not seen. Warnings are recorded under Python's default filters
(deprecations ignored), as a ``toolkit`` process run from a shell would print them.
"""

from __future__ import annotations

import contextlib
import io
import re
import shutil
import sys
import tempfile
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ContractViolation", "Outcome", "run_checked", "run_cli", "workdir"]


_TRACEBACK = re.compile(r"^(Traceback |\s*File \"|\w+(Error|Exception): )")
"""Lines of a Python traceback, which no diagnosis holds."""


class ContractViolation(AssertionError):
    """A run of the command line that breaks its error contract (a fuzzing finding)."""


@dataclass(frozen=True)
class Outcome:
    """How one command ended.

    Attributes
    ----------
    args : tuple of str
        The arguments after ``toolkit``.
    code : int
        The exit status.
    stdout, stderr : str
        What the command printed on each stream.
    warnings : tuple of str
        The Python warnings emitted during the run (category and message).
    """

    args: tuple[str, ...]
    code: int
    stdout: str
    stderr: str
    warnings: tuple[str, ...]

    def describe(self) -> str:
        """The run in a few lines, for a finding's message."""
        return (
            f"toolkit {' '.join(self.args)}\n  exit {self.code}\n  stderr {self.stderr!r}\n"
            f"  warnings {list(self.warnings)!r}\n  stdout {self.stdout[-400:]!r}"
        )


def _exit_code(code: object) -> int:
    """The status ``sys.exit(code)`` gives the shell (None is 0, a message 1)."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    return 1


class _Capture(io.StringIO):
    """A captured stream that still has the real stream's file descriptor: code that writes to
    the descriptor (atheris's timeout report, a subprocess inheriting it) reaches the terminal,
    as it would from a ``toolkit`` process, instead of failing on ``fileno()``."""

    def __init__(self, real: object) -> None:
        super().__init__()
        self._real = real

    def fileno(self) -> int:
        return int(self._real.fileno())  # type: ignore[attr-defined]


def run_cli(args: Sequence[str]) -> Outcome:
    """Run ``toolkit ARGS`` in this process, as its console script would.

    Exceptions other than the exit pass through: a command that raises is a bug, and the fuzzer
    reports it with its traceback.

    Parameters
    ----------
    args : sequence of str
        The arguments after ``toolkit``.

    Returns
    -------
    Outcome
    """
    from toolkit.cli import app

    out, err = _Capture(sys.__stdout__), _Capture(sys.__stderr__)
    with (
        contextlib.redirect_stdout(out),
        contextlib.redirect_stderr(err),
        warnings.catch_warnings(record=True) as caught,
    ):
        warnings.resetwarnings()  # Python's default filters, as in a fresh process
        for category in (DeprecationWarning, PendingDeprecationWarning, ImportWarning):
            warnings.simplefilter("ignore", category)
        warnings.simplefilter("ignore", ResourceWarning)
        try:
            app(list(args), prog_name="toolkit", standalone_mode=True)
            code = 0  # pragma: no cover (click's standalone mode always exits)
        except SystemExit as end:
            code = _exit_code(end.code)
    found = tuple(f"{w.category.__name__}: {w.message} ({w.filename}:{w.lineno})" for w in caught)
    return Outcome(tuple(args), code, out.getvalue(), err.getvalue(), found)


@contextlib.contextmanager
def workdir() -> Iterator[Path]:
    """A fresh empty folder for one input and the outputs of its commands, removed afterwards."""
    path = Path(tempfile.mkdtemp(prefix="toolkit-fuzz-"))
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


def _entries(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


def run_checked(
    args: Sequence[str],
    *,
    work: Path,
    outputs: Sequence[str] = (),
    written_on_success: bool = True,
    verdict: str | None = None,
) -> Outcome:
    """Run a command and assert the error contract (see the module's docstring).

    Parameters
    ----------
    args : sequence of str
        The arguments after ``toolkit``; its outputs are in ``work``.
    work : path
        The folder holding the command's inputs and, after it, its outputs.
    outputs : sequence of str
        Names in ``work`` the command writes (files or folders).
    written_on_success : bool
        Every output exists after an exit 0 (False for a command that may have nothing to write).
    verdict : str, optional
        Exit 1 may be a verdict instead of an error: nothing on stderr and a last line of stdout
        that starts with this (``FAILED`` for ``verify``).

    Returns
    -------
    Outcome

    Raises
    ------
    ContractViolation
        The run breaks the contract; the message holds the command, its streams and what broke.
    """
    before = _entries(work)
    clash = before & set(outputs)
    if clash:
        raise ValueError(f"outputs {sorted(clash)} exist before the run")  # a harness mistake
    outcome = run_cli(args)
    after = _entries(work)
    problems = []
    if outcome.code not in (0, 1, 2):
        problems.append(f"exit status {outcome.code} (expected 0, 1 or 2)")
    if outcome.warnings:
        problems.append("a Python warning was emitted (a fresh process prints it on stderr)")
    if outcome.code == 0:
        if outcome.stderr:
            problems.append("stderr is not empty after exit 0")
        missing = [name for name in outputs if name not in after] if written_on_success else []
        if missing:
            problems.append(f"exit 0 without writing {missing}")
        stray = sorted(after - before - set(outputs))
    else:
        lines = outcome.stderr.split("\n")
        last = (outcome.stdout.rstrip("\n").rsplit("\n", 1) or [""])[-1]
        verdict_given = (
            verdict is not None
            and outcome.code == 1
            and not outcome.stderr
            and last.startswith(verdict)
        )
        one_error = len(lines) == 2 and lines[1] == "" and lines[0].startswith("error: ")
        diagnosed = (
            outcome.code == 1
            and lines[0].startswith("error: ")
            and lines[-1] == ""
            and all(line.strip() for line in lines[:-1])
            and not any(_TRACEBACK.match(line) for line in lines)
        )
        if not (verdict_given or one_error or diagnosed):
            problems.append(
                "stderr is not exactly one line 'error: ...'"
                if outcome.code != 1
                else "stderr is not an 'error: ...' line and its diagnosis"
            )
        stray = sorted(after - before)
    if stray:
        problems.append(f"left behind {stray}")
    if problems:
        raise ContractViolation("; ".join(problems) + "\n" + outcome.describe())
    return outcome
