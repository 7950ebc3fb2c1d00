"""Which artefact a file is, and the errors for a file given to the wrong stage or overwritten.

The pipeline's artefacts (docs/architecture.md, "The artefacts") are told apart cheaply,
without reading their data: a Parquet file by its schema alone (the footer), JSON by its first
bytes and its top-level keys. :func:`what` names the artefact; the stages' readers
(:func:`toolkit.controller.load_controller`, :func:`toolkit.response.read_response`,
:func:`toolkit.plans.read_plan`) raise :func:`wrong_stage`'s error when the file is another
artefact of the pipeline, so a response table given to ``export`` says so and says what to run.

:func:`refuse_overwrite` is the one check, used by every command that writes, that an output is
none of its inputs.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from toolkit.errors import UsageError

if TYPE_CHECKING:
    import pyarrow as pa

__all__ = [
    "KINDS",
    "WrongArtefactError",
    "check",
    "refuse_overwrite",
    "table_kind",
    "what",
    "wrong_stage",
]

KINDS: dict[str, tuple[str, str | None]] = {
    "experiments": ("an experiments log", "Parquet"),
    "response": ("a response table", "Parquet"),
    "plan": ("a plan", "Parquet"),
    "controller": ("a controller table", "JSON"),
    "csv": ("a CSV file", None),
}
"""Each artefact :func:`what` recognises: its name in messages and its file format."""

# The metadata keys the artefacts' writers put in the Parquet schema (toolkit.response.METADATA_KEY
# and toolkit.plans.METADATA_KEY; their modules sit above this one, so they are spelled out here).
_RESPONSE_KEY = b"toolkit.response"
_PLAN_KEY = b"toolkit.plan"
_PARQUET_MAGIC = b"PAR1"
_HEAD = 4096  # bytes read to tell JSON and CSV from the rest
_JSON_LIMIT = 64 << 20  # a larger JSON document is parsed by its reader, not here

_PRODUCER = {
    "experiments": "toolkit simulate (or a rig's logger) writes one",
    "response": "toolkit ingest writes one",
    "controller": "toolkit design writes one",
    "plan": "toolkit plan writes one",
}
"""The hint when no stage leads from the file given to the artefact expected."""

_NEXT = {
    ("experiments", "response"): "run toolkit ingest first",
    ("csv", "response"): "run toolkit ingest first",
    ("response", "controller"): "run toolkit design first",
    ("experiments", "controller"): "run toolkit ingest, then toolkit design, first",
    ("csv", "controller"): "run toolkit ingest, then toolkit design, first",
    ("response", "plan"): "run toolkit plan first",
    ("controller", "plan"): "run toolkit plan --validate first",
    ("plan", "experiments"): "measure it first (toolkit simulate --plan, or the rig)",
    ("plan", "response"): (
        "measure it (toolkit simulate --plan, or the rig), then run toolkit ingest"
    ),
    ("response", "experiments"): "it is ingested already: give it to toolkit design",
}
"""The hint when a stage (or two) leads from the file given to the artefact expected."""


def table_kind(schema: pa.Schema) -> str | None:
    """The artefact an Arrow schema is, from its column names and metadata keys alone.

    Parameters
    ----------
    schema : pyarrow.Schema
        The schema of a table (of a Parquet file's footer, or of a table in memory).

    Returns
    -------
    str or None
        ``"response"`` (the ``toolkit.response`` metadata, or columns ``shape_id`` and
        ``centre``), ``"plan"`` (the ``toolkit.plan`` metadata, or ``repeats`` with ``torque``
        or ``amplitude`` and ``duration``, and no ``experiment_id``), ``"experiments"``
        (``experiment_id``), or None for any other table.
    """
    keys = set((schema.metadata or {}).keys())
    names = set(schema.names)
    if _RESPONSE_KEY in keys:
        return "response"
    if _PLAN_KEY in keys:
        return "plan"
    if "experiment_id" in names:
        return "experiments"
    if {"shape_id", "centre"} <= names:
        return "response"
    if "repeats" in names and ("torque" in names or {"amplitude", "duration"} <= names):
        return "plan"
    return None


def what(path: str | os.PathLike[str]) -> str | None:
    """Which artefact of the pipeline a file is, read cheaply.

    A Parquet file is told by its schema (:func:`table_kind`, the footer only); a file that
    begins with ``{`` is a controller table when it is a JSON object with ``nodes`` and
    ``certificate``; text whose first line has a comma (or a ``.csv`` name) is CSV.

    Parameters
    ----------
    path : path-like
        The file.

    Returns
    -------
    str or None
        A key of :data:`KINDS` (``"experiments"``, ``"response"``, ``"plan"``,
        ``"controller"``, ``"csv"``), or None for a folder, a missing or unreadable file, or
        anything else.
    """
    path = Path(path)
    try:
        with path.open("rb") as f:
            head = f.read(_HEAD)
    except OSError:
        return None
    if head.startswith(_PARQUET_MAGIC):
        return _parquet_kind(path)
    text = head.removeprefix(b"\xef\xbb\xbf").lstrip()
    if text.startswith(b"{"):
        return _json_kind(path)
    if not head or b"\0" in head:
        return None
    try:
        line = text.partition(b"\n")[0].decode("utf-8")
    except UnicodeDecodeError:
        return None
    return "csv" if "," in line or path.suffix.lower() == ".csv" else None


def _parquet_kind(path: Path) -> str | None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        schema = pq.read_schema(path)
        return table_kind(schema)
    except (pa.ArrowException, OSError, UnicodeDecodeError):  # a column name that is not UTF-8
        return None


def _json_kind(path: Path) -> str | None:
    try:
        if path.stat().st_size > _JSON_LIMIT:
            return None
        data = json.loads(path.read_bytes())
    except (OSError, ValueError):
        return None
    if isinstance(data, dict) and {"nodes", "certificate"} <= data.keys():
        return "controller"
    return None


def _label(kind: str, with_format: bool) -> str:
    name, fmt = KINDS[kind]
    return f"{name} ({fmt})" if with_format and fmt else name


class WrongArtefactError(UsageError):
    """A file that is another artefact of the pipeline than the stage reads (exit 2).

    Parameters
    ----------
    file : str or None
        The file given; None for a table given in memory.
    found : str
        The artefact it is (a key of :data:`KINDS`).
    expected : str or sequence of str
        The artefact (or artefacts) the stage reads.
    stage : str, optional
        The command that read it (``export``, ``plan --validate``); None names no stage, and
        the CLI names its command (:meth:`at`).

    Attributes
    ----------
    hint : str or None
        What to run to get the artefact expected.
    """

    def __init__(
        self,
        file: str | None,
        found: str,
        expected: str | Sequence[str],
        stage: str | None = None,
    ) -> None:
        self.file = file
        self.found = found
        self.expected = (expected,) if isinstance(expected, str) else tuple(expected)
        self.stage = stage
        super().__init__(str(self))

    @property
    def hint(self) -> str | None:
        """What to run to get the artefact expected (or who writes one)."""
        if self.stage == "plan" and self.found == "controller":
            return "give --validate to plan the validation of a controller table"
        for expected in self.expected:
            if (self.found, expected) in _NEXT:
                return _NEXT[self.found, expected]
        return _PRODUCER.get(self.expected[0])

    def at(self, stage: str) -> WrongArtefactError:
        """The same error, naming the stage that read the file.

        Parameters
        ----------
        stage : str
            The command, as a user types it (``certify``, ``plan --validate``).

        Returns
        -------
        WrongArtefactError
        """
        return WrongArtefactError(self.file, self.found, self.expected, stage)

    def __str__(self) -> str:
        on_disk = self.file is not None
        subject = self.file if on_disk else "the table given"
        found = _label(self.found, on_disk)
        expected = " or ".join(_label(k, on_disk) for k in self.expected)
        if self.stage is None:
            text = f"{subject} is {found}, not {expected}"
        else:
            text = f"{subject} is {found}; {self.stage} expects {expected}"
        hint = self.hint
        return f"{text}: {hint}" if hint else text


def wrong_stage(
    path: str | os.PathLike[str] | None,
    stage: str | None,
    expected: str | Sequence[str],
    *,
    found: str | None = None,
) -> WrongArtefactError | None:
    """The error for a file given to a stage that reads another artefact, or None.

    Parameters
    ----------
    path : path-like or None
        The file given (None for a table in memory, with ``found``).
    stage : str or None
        The command reading it (``ingest``, ``design``, ``plan --validate``), or None.
    expected : str or sequence of str
        The artefact(s) the stage reads: keys of :data:`KINDS`.
    found : str, optional
        The artefact the file is, when known; by default :func:`what` tells.

    Returns
    -------
    WrongArtefactError or None
        None when the file is an artefact expected or none :func:`what` knows (its reader
        then says what is wrong with it).
    """
    expected = (expected,) if isinstance(expected, str) else tuple(expected)
    for kind in expected:
        if kind not in KINDS:
            raise UsageError(f"unknown artefact {kind!r} ({', '.join(KINDS)})")
    if found is None:
        found = what(path) if path is not None else None
    if found is None or found in expected:
        return None
    return WrongArtefactError(None if path is None else os.fspath(path), found, expected, stage)


def check(
    path: str | os.PathLike[str], expected: str | Sequence[str], stage: str | None = None
) -> None:
    """Raise :class:`WrongArtefactError` when a file is another artefact than ``expected``.

    Parameters
    ----------
    path : path-like
        The file given.
    expected : str or sequence of str
        The artefact(s) the stage reads: keys of :data:`KINDS`.
    stage : str, optional
        The command reading it, for the message.

    Raises
    ------
    WrongArtefactError
        The file is an artefact :func:`what` knows, and not one expected.
    """
    err = wrong_stage(path, stage, expected)
    if err is not None:
        raise err


def _same(a: Path, b: Path) -> bool:
    if a.exists() and b.exists():
        return os.path.samefile(a, b)
    return a.resolve() == b.resolve()


def _inside(inner: Path, outer: Path) -> bool:
    return inner.resolve().is_relative_to(outer.resolve())


def refuse_overwrite(
    option: str,
    output: str | os.PathLike[str] | None,
    inputs: Iterable[str | os.PathLike[str] | None],
    *,
    folder: bool = False,
) -> None:
    """Refuse an output that is one of the inputs, before anything is read or written.

    Paths are compared resolved (the same file by :func:`os.path.samefile` when both exist).
    An output inside an input folder (a dataset) is refused too, as is, when the output is a
    folder the command replaces (``folder``), one that holds an input.

    Parameters
    ----------
    option : str
        The option naming the output, for the message (``--out``, ``--plot``, ``--report``).
    output : path-like or None
        The file or folder to write; None checks nothing.
    inputs : iterable of path-like or None
        The files and folders read; None entries are skipped.
    folder : bool
        The output is a folder that the command writes whole (and may replace).

    Raises
    ------
    UsageError
        ``--out FILE is also an input; write the output elsewhere`` (or ``contains the input``,
        ``is inside the input folder``).
    """
    if output is None:
        return
    out = Path(output)
    for item in inputs:
        if item is None:
            continue
        given = Path(item)
        if _same(out, given):
            raise UsageError(f"{option} {out} is also an input; write the output elsewhere")
        if folder and _inside(given, out):
            raise UsageError(
                f"{option} {out} contains the input {given}; write the output elsewhere"
            )
        if given.is_dir() and _inside(out, given):
            raise UsageError(
                f"{option} {out} is inside the input folder {given}; write the output elsewhere"
            )
