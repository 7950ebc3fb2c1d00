"""The controller table (load, save, validate) and the reference pulse function (paper, eq. 13).

``controller.json`` holds the interpolation nodes of the fuzzy-logic pulse controller, its deadzone,
periods and guarantees (schema ``schemas/controller.schema.json``). :func:`pulse` is the reference
that every runtime (C, standalone Python, ROS) must match bit for bit on every integer error.

Runtime semantics, defined in IEEE-754 binary32 (C99 ``float``, round to nearest, no fused
multiply-add, no extended precision):

1. ``error_counts`` is an int32 (the reference saturates larger Python ints to the int32 range;
   every error beyond the outermost nodes gives the same pulse, so saturation changes nothing).
2. If ``-deadzone <= e <= deadzone`` (no absolute value is taken, so ``INT32_MIN`` is safe): no
   pulse (zero samples).
3. If ``e < d_1`` (first node): node 1's samples alone; if ``e >= d_J`` (last node): node J's
   samples alone (the paper's μ_1 and μ_J equal 1 outside the nodes).
4. Otherwise the bracket ``j`` with ``d_j <= e < d_{j+1}`` (integer comparisons), and in float32::

       w = (float)(e - d_j) / (float)(d_{j+1} - d_j)
       torque[i] = Q_j[i] + w * (Q_{j+1}[i] - Q_j[i])   (subtract, multiply, add: 3 roundings)

   where ``e - d_j`` and ``d_{j+1} - d_j`` are exact integers below 2**24 (node displacements are
   bounded by 2**23 in the schema), hence exact in float32. Torque samples are bounded by 2**126
   N·m in the schema, so no blend overflows: ``|Q_{j+1}[i] - Q_j[i]| <= 2**127`` and the result
   stays within a rounding of its two nodes, far below the float32 maximum (about 2**128); the
   pulse is finite wherever its nodes are. The shorter node pulse is padded with
   zeros; the pulse has ``max(len(Q_j), len(Q_{j+1}))`` samples. At ``e = d_j`` the weight is 0
   and the pulse is node j's samples exactly (padded with zeros to the bracket's length).

The triangular memberships of the paper (two neighbouring nodes, weights summing to one) give
exactly this weighted sum (Sugeno defuzzification, eq. 13, with a unit denominator).
"""

from __future__ import annotations

import copy
import functools
import hashlib
import itertools
import json
import math
import os
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit.artefacts import check
from toolkit.condition import max_pulses
from toolkit.errors import DataError, MissingFileError, UsageError, file_system_error
from toolkit.io import json_text, write_json

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "EXHAUSTIVE_BEYOND",
    "INT32_MAX",
    "INT32_MIN",
    "MAX_DISPLACEMENT",
    "MAX_TORQUE",
    "SCHEMA_FILE",
    "SCHEMA_VERSION",
    "VERSION_PATTERN",
    "ControllerTable",
    "TableDocument",
    "agreement_errors",
    "agreement_window",
    "as_controller",
    "canonical_json",
    "float32_list",
    "is_float32",
    "load_controller",
    "pulse",
    "pulses",
    "saturate_int32",
    "strip_trailing_zeros",
    "table_sha256",
    "validate_controller",
]

SCHEMA_VERSION = 1
SCHEMA_FILE = Path(__file__).resolve().parent / "schema_files" / "controller.schema.json"
INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1
MAX_DISPLACEMENT = 2**23
"""Largest node displacement [counts]: spans of two nodes stay below 2**24, exact in float32."""
MAX_TORQUE = 2.0**126
"""Largest torque sample magnitude [N·m]: differences of two samples stay below the float32
maximum, so no blend overflows (a NaN at a node, 0 * inf, would otherwise depend on the CPU's
default NaN)."""

_f32 = np.float32


def float32_list(values: np.ndarray | list[float]) -> list[float]:
    """Float32 values as Python floats (exact binary64 images of the float32 values).

    Python's ``json`` writes these with ``repr``, which round-trips to the same binary64 value and
    hence to the same float32.

    Parameters
    ----------
    values : array_like
        Torque samples [N·m].

    Returns
    -------
    list of float
        The samples rounded to float32 [N·m].
    """
    return [float(v) for v in np.asarray(values, dtype=np.float32)]


def _schema() -> dict[str, Any]:
    return json.loads(SCHEMA_FILE.read_text(encoding="utf-8"))


@functools.cache
def _fast_validator() -> Callable[[Any], Any]:
    """The schema compiled to Python by fastjsonschema: 20 times faster than jsonschema on a
    certified table (0.7 ms against 15 ms), so it decides whether a document is valid; jsonschema
    words the first violation of one that is not, as before."""
    import fastjsonschema

    # it compiles drafts 4 to 7; what the schema uses of 2020-12 is draft 7's
    schema = {**_schema(), "$schema": "http://json-schema.org/draft-07/schema#"}
    return fastjsonschema.compile(schema)


_MAX_DEPTH = 64
"""Deepest nesting of a controller document, the top object at 0 (the toolkit writes 4) [-]."""


VERSION_PATTERN = re.compile(
    r"[0-9]+(\.[0-9]+)*((a|b|rc)[0-9]+)?(\.post[0-9]+)?(\.dev[0-9]+)?(\+[a-z0-9]+(\.[a-z0-9]+)*)?"
)
"""A PEP 440 version, as ``provenance.toolkit_version`` must be (matched whole): it is written
into the comments of generated files, so nothing else may reach them."""

_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u200e\u200f\u2028-\u202e\u2066-\u2069]")
"""Control characters, line separators and bidirectional controls (which can make text in a
comment display as code), refused in every string of a controller document."""


def _check_text(value: str, where: str, file: str | None) -> None:
    """A string of the document: valid Unicode (no lone surrogate) without control characters."""
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        raise DataError("a string that is not valid Unicode", file=file, column=where) from None
    bad = _CONTROL.search(value)
    if bad:
        raise DataError(
            f"control character {bad.group()!r} in a string (at {bad.start()})",
            file=file,
            column=where,
        )


def _check_numbers(data: Mapping[str, Any], file: str | None) -> None:
    """Refuse a number that is no finite float64 (NaN, Infinity and 1e400, which Python's json
    reads and the schema's bounds let pass; an integer beyond the float64 range), a string or a
    key with a control character or a lone surrogate, and nesting deeper than
    :data:`_MAX_DEPTH` (copying the document would exhaust the recursion limit)."""
    stack: list[tuple[Any, str, int]] = [(data, "", 0)]
    while stack:
        value, where, depth = stack.pop()
        if depth > _MAX_DEPTH:
            raise DataError(
                f"nested more than {_MAX_DEPTH} levels deep", file=file, column=where.lstrip("/")
            )
        if isinstance(value, str):
            _check_text(value, where.lstrip("/") or "(document)", file)
        elif isinstance(value, Mapping):
            for k in value:
                _check_text(str(k), f"{where}/{k!r}".lstrip("/"), file)
            stack.extend((v, f"{where}/{k}", depth + 1) for k, v in reversed(list(value.items())))
        elif isinstance(value, list):
            stack.extend(
                (v, f"{where}/{i}", depth + 1) for i, v in reversed(list(enumerate(value)))
            )
        elif isinstance(value, float) and not math.isfinite(value):
            raise DataError(f"{value} is not a finite number", file=file, column=where.lstrip("/"))
        elif isinstance(value, int) and not isinstance(value, bool) and not _is_float64(value):
            raise DataError(
                "an integer beyond the float64 range", file=file, column=where.lstrip("/")
            )


def _is_float64(value: int) -> bool:
    """Whether an integer rounds to a finite float64 (up to 2**1024 - 2**970, not 2**1023)."""
    try:
        float(value)
    except OverflowError:
        return False
    return True


def validate_controller(data: Mapping[str, Any], *, file: str | None = None) -> None:
    """Check a controller document against its JSON Schema and its semantic rules.

    Parameters
    ----------
    data : mapping
        The parsed ``controller.json``.
    file : str, optional
        Where the document came from, for error messages.

    Raises
    ------
    DataError
        Naming the file and the JSON path of the offending value.
    """
    import fastjsonschema
    import jsonschema

    _check_numbers(data, file)
    try:
        _fast_validator()(data)
    except fastjsonschema.JsonSchemaValueException as fast:
        validator = jsonschema.Draft202012Validator(_schema())
        errors = sorted(validator.iter_errors(data), key=lambda e: list(map(str, e.absolute_path)))
        if errors:
            err = errors[0]
            where = "/".join(str(p) for p in err.absolute_path) or "(document)"
            raise DataError(f"schema violation: {err.message}", file=file, column=where) from None
        where = "/".join(str(p) for p in (fast.path or [])[1:]) or "(document)"
        raise DataError(f"schema violation: {fast.message}", file=file, column=where) from None

    version = data["provenance"]["toolkit_version"]
    if not VERSION_PATTERN.fullmatch(version):
        raise DataError(
            f"{version!r} is not a PEP 440 version", file=file, column="provenance/toolkit_version"
        )
    nodes = data["nodes"]
    disp = [n["displacement"] for n in nodes]
    for i in range(1, len(disp)):
        if disp[i] <= disp[i - 1]:
            raise DataError(
                f"node displacements must increase strictly ({disp[i - 1]} then {disp[i]})",
                file=file,
                column=f"nodes/{i}/displacement",
            )
    period = float(data["sample_period"])
    for i, node in enumerate(nodes):
        torque = np.asarray(node["torque"], dtype=np.float64)  # finite, within MAX_TORQUE
        amp, dur = node.get("amplitude"), node.get("duration")
        if amp is not None and dur is not None:
            samples = round(dur / period)
            if abs(samples * period - dur) > 1e-6 * period:
                raise DataError(
                    f"duration {dur} s is not a multiple of the sample period {period} s",
                    file=file,
                    column=f"nodes/{i}/duration",
                )
            if amp == 0.0:
                consistent = not np.any(torque)
            else:
                expect = np.full(samples, _f32(amp), dtype=np.float32)
                consistent = np.array_equal(torque.astype(np.float32), expect)
            if not consistent:
                raise DataError(
                    "torque samples do not describe the rectangular pulse amplitude x duration",
                    file=file,
                    column=f"nodes/{i}/torque",
                )
    rng, dz = int(data["range"]), int(data["deadzone"])
    if dz >= rng:
        raise DataError(
            f"deadzone {dz} must be below the range {rng}", file=file, column="deadzone"
        )
    for key in ("certificate", "out_of_sample"):
        cert = data.get(key)
        if cert is None:
            continue
        want = list(range(-rng, rng + 1))
        if cert["displacement"] != want:
            raise DataError(
                f"certificate must list every integer displacement in [-{rng}, {rng}]",
                file=file,
                column=f"{key}/displacement",
            )
        for arr in ("lhs", "lower", "upper"):
            if len(cert[arr]) != len(want):
                raise DataError(
                    f"length {len(cert[arr])} differs from the {len(want)} displacements",
                    file=file,
                    column=f"{key}/{arr}",
                )
    expect_np = max_pulses(float(data["alpha"]), dz, rng)
    if int(data["max_pulses"]) != expect_np:
        raise DataError(
            f"max_pulses {data['max_pulses']} disagrees with Corollary 2.1 ({expect_np}) for "
            f"alpha {data['alpha']}, deadzone {dz}, range {rng}",
            file=file,
            column="max_pulses",
        )


class ControllerTable:
    """A validated controller table: the interpolation nodes and the controller's guarantees.

    Parameters
    ----------
    data : mapping
        The document of ``controller.json`` (validated on construction).
    file : str, optional
        Where it came from, for error messages.

    Attributes
    ----------
    displacements : ndarray of int64
        Node displacements Δθ_j, strictly increasing [counts].
    torques : list of ndarray of float32
        Node pulses Q_j, one torque sample per sample period [N·m].
    """

    def __init__(self, data: Mapping[str, Any], *, file: str | None = None) -> None:
        validate_controller(data, file=file)
        self._data: dict[str, Any] = copy.deepcopy(dict(data))
        self.file = file
        self.displacements = np.array(
            [n["displacement"] for n in self._data["nodes"]], dtype=np.int64
        )
        self.torques = [np.asarray(n["torque"], dtype=np.float32) for n in self._data["nodes"]]
        for t in self.torques:
            t.flags.writeable = False
        self.capacity = max((len(t) for t in self.torques), default=0)

    # --- scalar properties -------------------------------------------------------------------
    @property
    def deadzone(self) -> int:
        """Error deadzone Δo: no pulse for ``|error| <= deadzone`` [counts]."""
        return int(self._data["deadzone"])

    @property
    def alpha(self) -> float:
        """Convergence rate α of condition (10)."""
        return float(self._data["alpha"])

    @property
    def range(self) -> int:
        """Largest error Θ* the guarantee covers [counts]."""
        return int(self._data["range"])

    @property
    def max_pulses(self) -> int:
        """n_o of Corollary 2.1: pulses to bring an error within the range into the deadzone."""
        return int(self._data["max_pulses"])

    @property
    def sample_period(self) -> float:
        """Control sample period of the torque samples [s]."""
        return float(self._data["sample_period"])

    @property
    def pulse_period(self) -> float:
        """Sampling period T of the pulse controller: time between pulses [s]."""
        return float(self._data["pulse_period"])

    @property
    def statistics(self) -> str:
        """Which displacement statistics the design used (``inflated``, ``raw`` or ``fitted``)."""
        return str(self._data["statistics"])

    @property
    def certificate(self) -> dict[str, Any]:
        """The design-time certificate: left-hand side of (10) for every integer d in range."""
        return copy.deepcopy(self._data["certificate"])

    @property
    def out_of_sample(self) -> dict[str, Any] | None:
        """The out-of-sample certificate written by ``toolkit certify``, or None."""
        oos = self._data.get("out_of_sample")
        return copy.deepcopy(oos) if oos is not None else None

    @property
    def provenance(self) -> dict[str, Any]:
        """Hash of the input, toolkit version and options."""
        return copy.deepcopy(self._data["provenance"])

    def to_dict(self) -> dict[str, Any]:
        """A deep copy of the document."""
        return copy.deepcopy(self._data)

    def nodes_frame(self) -> pd.DataFrame:
        """The nodes as a frame: node, displacement [counts], amplitude [N·m], duration [s],
        samples."""
        import pandas as pd

        rows = [
            {
                "node": i + 1,
                "displacement": int(n["displacement"]),
                "amplitude": n.get("amplitude"),
                "duration": n.get("duration"),
                "samples": len(n["torque"]),
            }
            for i, n in enumerate(self._data["nodes"])
        ]
        return pd.DataFrame(rows)

    def pulse(self, error_counts: int) -> np.ndarray:
        """The reference pulse for an error; see :func:`pulse`.

        Parameters
        ----------
        error_counts : int
            Desired minus measured position [counts].

        Returns
        -------
        ndarray of float32
            Torque samples, one per sample period [N·m].
        """
        return pulse(self, error_counts)

    def write(self, path: str | os.PathLike[str]) -> None:
        """Write ``controller.json`` atomically (sorted keys, no timestamps).

        Parameters
        ----------
        path : path-like
            The file to write.
        """
        write_json(self._data, path)

    def __repr__(self) -> str:
        return (
            f"ControllerTable({len(self.torques)} nodes, deadzone={self.deadzone}, "
            f"alpha={self.alpha}, range={self.range}, max_pulses={self.max_pulses})"
        )


class TableDocument:
    """The controller document of a result that holds a :class:`ControllerTable` as ``table``."""

    table: ControllerTable

    def to_dict(self) -> dict[str, Any]:
        """The controller document (``controller.json``)."""
        return self.table.to_dict()

    def to_json(self) -> str:
        """The document as text (sorted keys, no timestamps)."""
        return json_text(self.to_dict())

    def write(self, path: str | os.PathLike[str]) -> None:
        """Write the document atomically.

        Parameters
        ----------
        path : path-like
            The file to write.
        """
        self.table.write(path)


def load_controller(path: str | os.PathLike[str]) -> ControllerTable:
    """Read and validate ``controller.json``.

    Parameters
    ----------
    path : path-like
        The controller file.

    Returns
    -------
    ControllerTable

    Raises
    ------
    MissingFileError
        The file does not exist.
    WrongArtefactError
        The file is another artefact of the pipeline (a response table, an experiments log, a
        plan, CSV): the message says which, and what to run (:mod:`toolkit.artefacts`).
    DataError
        The file is not JSON or breaks the controller schema.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise MissingFileError(path) from None
    except IsADirectoryError:
        raise DataError("a folder, not a controller table (JSON)", file=str(path)) from None
    except OSError as err:  # a symbolic link loop, permission denied: one line naming it
        raise file_system_error(err, path, "read") from None
    try:
        data = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        check(path, "controller")
        raise DataError("not JSON (not UTF-8 text)", file=str(path)) from None
    except json.JSONDecodeError as err:
        check(path, "controller")
        raise DataError(f"not JSON ({err.msg} at line {err.lineno})", file=str(path)) from None
    except RecursionError:
        raise DataError(
            "not a controller document (JSON nested too deeply)", file=str(path)
        ) from None
    if not isinstance(data, dict):
        raise DataError("not a controller document (expected a JSON object)", file=str(path))
    return ControllerTable(data, file=str(path))


def as_controller(
    controller: ControllerTable | Mapping[str, Any] | str | os.PathLike[str],
) -> ControllerTable:
    """Accept a table, a parsed document or a path; return a :class:`ControllerTable`.

    Parameters
    ----------
    controller : ControllerTable, mapping or path-like
        The table, its parsed ``controller.json``, or the file.

    Returns
    -------
    ControllerTable

    Raises
    ------
    MissingFileError, WrongArtefactError, DataError
        For a path, as :func:`load_controller`; DataError for a document that breaks the schema.
    UsageError
        Anything else (not a table, a mapping or a path).
    """
    if isinstance(controller, ControllerTable):
        return controller
    if isinstance(controller, Mapping):
        return ControllerTable(controller)
    if not isinstance(controller, str | os.PathLike):
        raise UsageError(
            f"a controller table is a ControllerTable, its document or a JSON path, "
            f"not {type(controller).__name__}"
        )
    return load_controller(controller)


def saturate_int32(error_counts: int) -> int:
    """Clamp an integer to the int32 range (the runtimes take an ``int32_t``).

    Parameters
    ----------
    error_counts : int
        An error [counts].

    Returns
    -------
    int
        The error clamped to [-2**31, 2**31 - 1] [counts].
    """
    if isinstance(error_counts, bool) or not isinstance(error_counts, int | np.integer):
        raise UsageError(f"error_counts must be an integer, not {type(error_counts).__name__}")
    return int(min(max(int(error_counts), INT32_MIN), INT32_MAX))


def pulse(table: ControllerTable, error_counts: int) -> np.ndarray:
    """Reference pulse of the controller for an error (Sugeno defuzzification, eq. 13).

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    error_counts : int
        Error, desired minus measured position [counts]; saturated to int32.

    Returns
    -------
    ndarray of float32
        Torque samples, one per sample period [N·m]; empty inside the deadzone. The arithmetic is
        the float32 definition in this module's docstring, which every runtime reproduces.
    """
    e = saturate_int32(error_counts)
    dz = table.deadzone
    if -dz <= e <= dz:
        return np.zeros(0, dtype=np.float32)
    d = table.displacements
    q = table.torques
    if e < d[0]:
        return q[0].copy()
    if e >= d[-1]:
        return q[-1].copy()
    j = int(np.searchsorted(d, e, side="right")) - 1  # d[j] <= e < d[j + 1]
    num = _f32(e - int(d[j]))
    den = _f32(int(d[j + 1]) - int(d[j]))
    w = _f32(num / den)
    n = max(len(q[j]), len(q[j + 1]))
    left = np.zeros(n, dtype=np.float32)
    right = np.zeros(n, dtype=np.float32)
    left[: len(q[j])] = q[j]
    right[: len(q[j + 1])] = q[j + 1]
    diff = (right - left).astype(np.float32)  # |diff| <= 2 * MAX_TORQUE: no overflow
    prod = (w * diff).astype(np.float32)
    return (left + prod).astype(np.float32)


EXHAUSTIVE_BEYOND = 4096
"""How far beyond the range (plus margin) :func:`agreement_errors` takes every integer error
[counts]; a table with nodes further out has the errors beyond that sampled."""


def agreement_window(table: ControllerTable, margin: int) -> tuple[int, int]:
    """The spans of :func:`agreement_errors`: (every integer within, the outermost error) [counts].

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    margin : int
        Counts added beyond the range and beyond the outermost node [counts].

    Returns
    -------
    every : int
        Every integer error in [-every, every] is checked [counts].
    span : int
        The outermost errors checked (but for the int32 extremes), max(range, outermost node) +
        margin; equal to ``every`` unless the nodes lie more than :data:`EXHAUSTIVE_BEYOND`
        beyond the range [counts].
    """
    outer = int(np.max(np.abs(table.displacements)))
    span = max(table.range, outer) + margin
    return min(span, table.range + margin + EXHAUSTIVE_BEYOND), span


def agreement_errors(table: ControllerTable, margin: int) -> list[int]:
    """The errors on which a runtime is checked against :func:`pulse`: ascending, then the int32
    extremes [counts].

    Every integer within the range or the outermost node, plus ``margin``. When nodes lie more
    than :data:`EXHAUSTIVE_BEYOND` counts beyond the range (a node may be 2**23 counts out, which
    would take 2**24 errors), every integer within range + margin + :data:`EXHAUSTIVE_BEYOND`,
    and beyond it the errors within ``margin`` of each node and :data:`EXHAUSTIVE_BEYOND` errors
    spread evenly between neighbouring nodes (and between the outer nodes and the span's ends):
    at most about (2 + nodes) * 4096 errors more, whatever the table.

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    margin : int
        Counts added beyond the range and beyond the outermost node [counts].

    Returns
    -------
    list of int
        The errors [counts].
    """
    every, span = agreement_window(table, margin)
    if every == span:
        return [*range(-span, span + 1), INT32_MIN, INT32_MAX]
    d = table.displacements.astype(np.int64)
    stops = np.unique(np.concatenate([[-span, span], d[np.abs(d) <= span]]))
    picked = [np.arange(-every, every + 1, dtype=np.int64)]
    picked += [np.arange(v - margin, v + margin + 1, dtype=np.int64) for v in d]
    picked += [
        np.rint(np.linspace(a, b, EXHAUSTIVE_BEYOND)).astype(np.int64)
        for a, b in itertools.pairwise(stops)
    ]
    errors = np.unique(np.concatenate(picked))
    errors = errors[(errors >= -span) & (errors <= span)]
    return [*(int(e) for e in errors), INT32_MIN, INT32_MAX]


def pulses(table: ControllerTable, errors: np.ndarray | list[int]) -> list[np.ndarray]:
    """The reference pulse for each error of a sequence (see :func:`pulse`).

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    errors : array_like of int
        Errors, desired minus measured position [counts].

    Returns
    -------
    list of ndarray of float32
        Torque samples of each pulse [N·m].
    """
    return [pulse(table, int(e)) for e in errors]


def strip_trailing_zeros(samples: np.ndarray) -> np.ndarray:
    """A pulse up to its last non-zero sample: trailing zeros apply no torque.

    Parameters
    ----------
    samples : ndarray
        Torque samples [N·m].

    Returns
    -------
    ndarray
        The samples up to the last non-zero one (empty for the zero pulse) [N·m].
    """
    nz = np.flatnonzero(samples != 0)
    return samples[: nz[-1] + 1] if nz.size else samples[:0]


def is_float32(value: float) -> bool:
    """True when a number is exactly representable in float32.

    Parameters
    ----------
    value : float
        The number.

    Returns
    -------
    bool
    """
    return math.isfinite(value) and float(_f32(value)) == value


def canonical_json(table: ControllerTable) -> bytes:
    """The table as the toolkit writes ``controller.json`` (sorted keys, indent 2, newline).

    Parameters
    ----------
    table : ControllerTable
        The controller table.

    Returns
    -------
    bytes
        The UTF-8 text of the file.
    """
    return json_text(table.to_dict()).encode("utf-8")


def table_sha256(table: ControllerTable) -> str:
    """SHA-256 of the table's canonical JSON: the sha256 of a ``controller.json`` the toolkit
    wrote, whether the table is read from that file or held in memory.

    Parameters
    ----------
    table : ControllerTable
        The controller table.

    Returns
    -------
    str
        The hash in hexadecimal.
    """
    return hashlib.sha256(canonical_json(table)).hexdigest()
