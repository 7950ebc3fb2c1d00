"""Which artefact a file is, and the errors for a file given to the wrong stage or overwritten.

The pipeline's artefacts (docs/architecture.md, "The artefacts") are told apart cheaply,
without reading their data: a Parquet file by its schema alone (the footer), JSON by its first
bytes and its top-level keys, a folder by the files the toolkit writes into it, a ROS bag by its
name. :func:`what` names the artefact; the stages' readers
(:func:`toolkit.controller.load_controller`, :func:`toolkit.response.read_response`,
:func:`toolkit.plans.read_plan`) raise :func:`wrong_stage`'s error when the file is another
artefact of the pipeline, so a response table given to ``export`` says so and says what to run.
:data:`COMMAND_INPUTS` says what each command reads, and :func:`check_inputs` checks a
command's files against it before anything is read: a campaign's record given to ``export``
says that it is one, and names the campaign's ``certified.json``.

:func:`refuse_overwrite` is the one check, used by every command that writes, that an output is
none of its inputs.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from toolkit.errors import UsageError

if TYPE_CHECKING:
    import pyarrow as pa

__all__ = [
    "COMMAND_INPUTS",
    "KINDS",
    "Reads",
    "WrongArtefactError",
    "check",
    "check_inputs",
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
    "plan_json": ("a plan", "JSON"),
    "campaign_record": ("a campaign's record", "JSON"),
    "campaign": ("a campaign folder", None),
    "verification": ("a verification summary", "JSON"),
    "report": ("a verification report folder", None),
    "export": ("an export folder", None),
    "manifest": ("an output folder's manifest", "JSON"),
    "bag": ("a ROS bag", None),
}
"""Each artefact :func:`what` recognises: its name in messages and its file format.

``controller`` is a designed or a certified table (``toolkit design``, ``toolkit certify``,
``campaign/certified.json``); ``plan_json`` the plan as JSON for runners without pyarrow
(``toolkit plan --out NAME.json``, ``{plan_json}`` of a campaign's runner); ``campaign_record``
the ``campaign.json`` a campaign folder holds; ``verification`` the ``summary.json`` of a
``toolkit verify --report`` folder; ``manifest`` the ``.toolkit-manifest.json`` of an export
or report folder; ``bag`` a ROS 1 bag, a ROS 2 bag folder or one of its storage files.
"""

# The metadata keys the artefacts' writers put in the Parquet schema (toolkit.response.METADATA_KEY
# and toolkit.plans.METADATA_KEY; their modules sit above this one, so they are spelled out here).
_RESPONSE_KEY = b"toolkit.response"
_PLAN_KEY = b"toolkit.plan"
_PARQUET_MAGIC = b"PAR1"
# The names the writers of the other artefacts use (toolkit.campaign.MANIFEST, toolkit.io.MANIFEST,
# toolkit.ingest.bags.BAG_SUFFIXES, toolkit.report's summary.json): above this module, spelled out.
_CAMPAIGN_RECORD = "campaign.json"
_FOLDER_MANIFEST = ".toolkit-manifest.json"
_BAG_SUFFIXES = (".bag", ".db3", ".mcap")
_HEAD = 4096  # bytes read to tell JSON and CSV from the rest
_JSON_LIMIT = 64 << 20  # a larger JSON document is parsed by its reader, not here

_PRODUCER = {
    "experiments": "toolkit simulate (or a rig's logger) writes one",
    "response": "toolkit ingest writes one",
    "controller": "toolkit design writes one",
    "plan": "toolkit plan writes one",
    "export": "toolkit export writes one",
    "csv": "write the nodes as CSV: amplitude [N·m], duration [s], displacement [counts]",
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
    ("bag", "response"): "run toolkit ingest --counts-per-rev N first",
    ("bag", "controller"): "run toolkit ingest --counts-per-rev N, then toolkit design, first",
    ("bag", "experiments"): (
        "toolkit ingest BAG --counts-per-rev N --save-experiments LOG.parquet writes its "
        "experiments as a log"
    ),
    ("verification", "controller"): "give the controller table it verified",
    ("report", "controller"): "give the controller table it verified",
    ("export", "controller"): "give the controller table it was exported from",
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
    """Which artefact of the pipeline a file or folder is, read cheaply.

    A Parquet file is told by its schema (:func:`table_kind`, the footer only); a file that
    begins with ``{`` by its top-level keys (:func:`_document_kind`: a controller table has
    ``nodes`` and ``certificate``); text whose first line has a comma (or a ``.csv`` name) is
    CSV; a ``.bag``, ``.db3`` or ``.mcap`` name is a ROS bag. A folder is a campaign when it holds
    ``campaign.json``, a ROS 2 bag when it holds ``metadata.yaml``, and a verification report or
    an export when it holds the toolkit's manifest (a report has ``summary.json`` and
    ``index.html`` beside it).

    Parameters
    ----------
    path : path-like
        The file or folder.

    Returns
    -------
    str or None
        A key of :data:`KINDS`, or None for any other folder (a dataset of logs, say), a
        missing or unreadable file, or anything else.
    """
    path = Path(path)
    if path.is_dir():
        return _folder_kind(path)
    if path.suffix.lower() in _BAG_SUFFIXES:
        return "bag"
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
    return _document_kind(data)


def _document_kind(data: object) -> str | None:
    """The artefact a parsed JSON document is, from its top-level keys."""
    if not isinstance(data, dict):
        return None
    keys = data.keys()
    if {"nodes", "certificate"} <= keys:
        return "controller"
    if {"settings", "rounds"} <= keys:
        return "campaign_record"
    if {"runtimes", "table", "settings"} <= keys:
        return "verification"
    if {"metadata", "shapes"} <= keys:
        return "plan_json"
    if {"files", "written_by"} <= keys:
        return "manifest"
    return None


def _folder_kind(path: Path) -> str | None:
    """The artefact a folder is, from the files the toolkit writes into it."""
    if (path / _CAMPAIGN_RECORD).is_file():
        return "campaign"
    if (path / "metadata.yaml").is_file():
        return "bag"
    if (path / _FOLDER_MANIFEST).is_file():
        report = (path / "summary.json").is_file() and (path / "index.html").is_file()
        return "report" if report else "export"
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
        if self.file is not None:
            near = _hint_at(Path(self.file), self.found, self.expected, self.stage)
            if near is not None:
                return near
        found = "plan" if self.found == "plan_json" else self.found  # the same plan, as JSON
        for expected in self.expected:
            if (found, expected) in _NEXT:
                return _NEXT[found, expected]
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


def _hint_at(path: Path, found: str, expected: Sequence[str], stage: str | None) -> str | None:
    """The hint that names a file beside the one given (a campaign's table, a plan's Parquet),
    or None for the hint of the kinds alone."""
    if found in ("campaign", "campaign_record"):
        return _campaign_hint(path if found == "campaign" else path.parent, expected, stage)
    if found == "plan_json" and "plan" in expected:
        twin = path.with_suffix(".parquet")
        if twin != path and what(twin) == "plan":
            return f"give {twin}, the same plan as Parquet"
        return "toolkit plan writes a plan as Parquet when --out does not end in .json"
    if found == "export" and "controller" in expected and stage == "verify":
        return f"verify the controller table it was exported from, with --export {path}"
    if found == "manifest":
        folder = path.parent
        kind = _folder_kind(folder)
        if kind in expected:
            return f"give its folder, {folder}"
        if kind is not None:
            return WrongArtefactError(str(folder), kind, expected, stage).hint
    return None


def _campaign_rounds(folder: Path) -> list[dict]:
    """The rounds a campaign's record lists (none when it cannot be read)."""
    try:
        record = json.loads((folder / _CAMPAIGN_RECORD).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    rounds = record.get("rounds") if isinstance(record, dict) else None
    return [r for r in rounds if isinstance(r, dict)] if isinstance(rounds, list) else []


def _campaign_hint(folder: Path, expected: Sequence[str], stage: str | None) -> str | None:
    """What of a campaign folder to give instead of the folder or its record: its certified
    table, its last response, the logs or plans of its rounds; to ``campaign``, ``--out``."""
    if stage == "campaign":
        return f"to resume the campaign, give --out {folder}"
    verb = stage or "give"
    want = expected[0]
    if want == "controller":
        certified = folder / "certified.json"
        if certified.is_file():
            return f"{verb} {certified}"
        return f"it holds no certified table yet: resume it with toolkit campaign --out {folder}"
    if want == "response":
        responses = sorted(folder.glob("round*_response.parquet"))
        if responses:
            return f"{verb} {responses[-1]}, the response of its last round"
        return "run toolkit ingest on the logs of its rounds first"
    rounds = _campaign_rounds(folder)
    if want in ("experiments", "csv"):
        logs = [folder / str(r["log"]) for r in rounds if r.get("log")]
        if logs:
            return f"give the logs of its rounds, e.g. {logs[-1]}"
    if want == "plan":
        plans = [folder / str(r["plan"]) for r in rounds if r.get("plan")]
        if plans:
            return f"give the plan of one of its rounds, e.g. {plans[-1]}"
    return None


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


@dataclass(frozen=True)
class Reads:
    """What one file (or folder) argument of a command may be.

    Parameters
    ----------
    expected : tuple of str
        The artefacts it reads, named in the message when it is given another: keys of
        :data:`KINDS`.
    also : tuple of str
        Artefacts it reads too, not named in the message (the ROS bags ``ingest`` reads).
    option : str, optional
        The option that names it, when the message names it with the command
        (``verify --export``); None for the command's arguments.
    """

    expected: tuple[str, ...]
    also: tuple[str, ...] = ()
    option: str | None = None


COMMAND_INPUTS: dict[str, dict[str, Reads]] = {
    "simulate": {"plan": Reads(("plan",))},
    "ingest": {"experiments": Reads(("experiments", "csv"), also=("bag",))},
    "design": {"response": Reads(("response",)), "nodes": Reads(("csv",), option="--nodes")},
    "plan": {"source": Reads(("response",))},
    "plan --validate": {"source": Reads(("controller",))},
    "certify": {
        "controller": Reads(("controller",)),
        "validation": Reads(("experiments", "response"), also=("bag",)),
    },
    "campaign": {"logs": Reads(("experiments",), also=("csv",))},
    "export": {"controller": Reads(("controller",))},
    "verify": {
        "controller": Reads(("controller",)),
        "export": Reads(("export",), option="--export"),
    },
    "compare": {"controllers": Reads(("controller",))},
}
"""What each command reads: its parameter (as the CLI names it) -> what the file may be.

A stage that a flag changes (``plan --validate``) has an entry of its own."""


def check_inputs(command: str, arguments: Mapping[str, Any]) -> None:
    """Raise :class:`WrongArtefactError` when a file given to a command is another artefact.

    Only what :func:`what` knows is refused; any other file is left to the command's reader,
    which says what is wrong with it (a missing file included).

    Parameters
    ----------
    command : str
        The command's name (``export``, ``plan``).
    arguments : mapping
        Its parameters by name, as the CLI parsed them: a path, a sequence of paths, or None;
        a true ``validate`` selects ``plan --validate``.

    Raises
    ------
    WrongArtefactError
        Naming the file, what it is, and what to give instead (with the stage only for an
        option, e.g. ``verify --export``: the CLI names the command).
    """
    stage = f"{command} --validate" if arguments.get("validate") is True else command
    reads = COMMAND_INPUTS.get(stage, COMMAND_INPUTS.get(command, {}))
    for name, spec in reads.items():
        value = arguments.get(name)
        if value is None:
            continue
        given = [value] if isinstance(value, str | os.PathLike) else list(value)
        for item in given:
            found = what(item)
            if found is None or found in spec.expected or found in spec.also:
                continue
            where = None if spec.option is None else f"{command} {spec.option}"
            raise WrongArtefactError(os.fspath(item), found, spec.expected, where)


def _same(a: Path, b: Path) -> bool:
    if a.exists() and b.exists():
        return os.path.samefile(a, b)
    return _real(a) == _real(b)


def _inside(inner: Path, outer: Path) -> bool:
    return _real(inner).is_relative_to(_real(outer))


def _real(path: Path) -> Path:
    """The path with its links resolved as far as they go: a symbolic link loop is left as it is
    (``Path.resolve`` raises RuntimeError on Python 3.11), for its reader to name."""
    return Path(os.path.realpath(path))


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
