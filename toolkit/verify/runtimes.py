"""The runtimes under test: the reference and the exports, opened from their folders and checked.

Every runtime has one interface (:class:`toolkit.export.common.Runtime`): ``pulse(error)`` returns
the torque samples [N·m] of one pulse.

- ``reference``: :func:`toolkit.controller.pulse`.
- ``python``: the standalone module of ``toolkit export --target python``, imported from its
  file (not from the toolkit).
- ``c``: the C export compiled by ``gcc`` into a shared library and called through ``ctypes``
  (``pc_pulse`` on the generated table).
- ``ros1``: the table parsed from the package's ``config/NAME.yaml`` and run by the package's
  own node core without rospy: ``PulseController`` and ``PulseLoop`` from ``src/NAME/``, fed a
  joint state in radians and a target in counts, as the node's callbacks feed them.

An export is run only when its provenance names the very table under test
(:func:`check_provenance`), and every runtime is compared with the reference on every integer
error around the range (:func:`static_check`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.controller import (
    ControllerTable,
    agreement_errors,
    pulse,
    table_sha256,
)
from toolkit.errors import DataError, UsageError
from toolkit.export import export, export_kind
from toolkit.export.c import CRuntime, find_compiler
from toolkit.export.common import Runtime
from toolkit.export.python import PythonRuntime
from toolkit.export.ros1 import Ros1Runtime
from toolkit.sim.rig import Rig

__all__ = [
    "EXPORT_TARGETS",
    "RUNTIMES",
    "STATIC_MARGIN",
    "ReferenceRuntime",
    "assign_exports",
    "check_provenance",
    "open_runtime",
    "parse_runtimes",
    "static_check",
    "static_errors",
]

RUNTIMES = ("reference", "python", "c", "ros1")
"""The runtimes ``verify`` can run, by name."""

EXPORT_TARGETS = {"python": "python", "c": "c", "ros1": "ros1"}
"""Runtime -> the ``toolkit export`` target it runs."""

STATIC_MARGIN = 50
"""The static agreement check covers every error within the range (or the outermost node) plus
this many counts, and the int32 extremes (:func:`toolkit.controller.agreement_errors`) [counts]."""


class ReferenceRuntime(Runtime):
    """The toolkit's reference, :func:`toolkit.controller.pulse`.

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    """

    name = "reference"

    def __init__(self, table: ControllerTable) -> None:
        super().__init__()
        self.table = table
        self.description = "toolkit.controller.pulse"

    def pulse(self, error_counts: int) -> np.ndarray:
        """Torque samples of the pulse for an error, one per sample period (eq. 13).

        Parameters
        ----------
        error_counts : int
            Error, desired − measured position [counts]; saturated to int32.

        Returns
        -------
        ndarray of float64
            The float32 samples of :func:`toolkit.controller.pulse` [N·m]; empty inside the
            deadzone.
        """
        return pulse(self.table, error_counts).astype(np.float64)


def parse_runtimes(runtimes: str | Sequence[str]) -> tuple[str, ...]:
    """Runtime names from ``"python,c"`` or a sequence, in order, without repeats.

    Parameters
    ----------
    runtimes : str or sequence of str
        Names among :data:`RUNTIMES`, comma-separated in one string or as items; case and
        surrounding spaces are ignored.

    Returns
    -------
    tuple of str
        The names, lower case.

    Raises
    ------
    UsageError
        An unknown or empty list of runtimes.
    """
    items = runtimes.split(",") if isinstance(runtimes, str) else list(runtimes)
    names: list[str] = []
    for item in items:
        name = str(item).strip().lower()
        if not name:
            continue
        if name not in RUNTIMES:
            raise UsageError(f"unknown runtime {item!r} (known runtimes: {', '.join(RUNTIMES)})")
        if name not in names:
            names.append(name)
    if not names:
        raise UsageError(f"no runtime given (known runtimes: {', '.join(RUNTIMES)})")
    return tuple(names)


def assign_exports(
    exports: Sequence[str | os.PathLike[str]] | Mapping[str, str | os.PathLike[str]] | None,
    runtimes: tuple[str, ...],
) -> dict[str, Path]:
    """Export folder per runtime, from a list of folders (kinds detected) or a mapping.

    Parameters
    ----------
    exports : path, sequence of paths, mapping of str to path, or None
        Export folders, their kinds detected from their contents; or runtime name -> folder,
        each checked to be an export of that kind.
    runtimes : tuple of str
        The runtimes requested (:func:`parse_runtimes`); every export must be one of them.

    Returns
    -------
    dict of str to Path
        Runtime name -> its export folder; empty when ``exports`` is None.

    Raises
    ------
    UsageError
        A folder of another kind than its runtime, two exports of one kind, or an export of a
        runtime that is not requested.
    """
    if exports is None:
        return {}
    if isinstance(exports, str | os.PathLike):
        exports = [exports]
    pairs: list[tuple[str, Path]] = []
    if isinstance(exports, Mapping):
        for name, folder in exports.items():
            kind = export_kind(folder)
            if kind != name:
                raise UsageError(f"{folder}: a {kind} export, given for runtime {name}")
            pairs.append((kind, Path(folder)))
    else:
        pairs = [(export_kind(folder), Path(folder)) for folder in exports]
    out: dict[str, Path] = {}
    for kind, folder in pairs:
        if kind in out:
            raise UsageError(f"two {kind} exports given: {out[kind]} and {folder}")
        if kind not in runtimes:
            raise UsageError(
                f"{folder} is a {kind} export but runtime {kind} is not requested "
                f"(--runtime {','.join(runtimes)})"
            )
        out[kind] = folder
    return out


def open_runtime(
    name: str,
    table: ControllerTable,
    *,
    rig: Rig,
    workdir: str | os.PathLike[str],
    folder: str | os.PathLike[str] | None = None,
) -> Runtime:
    """The runtime ``name`` of a table, from its export folder or a fresh export in ``workdir``.

    Parameters
    ----------
    name : str
        One of :data:`RUNTIMES`.
    table : ControllerTable
        The controller table under test.
    rig : Rig
        The rig (its encoder resolution configures a fresh ROS 1 export).
    workdir : path
        A scratch folder for fresh exports and the compiled C library.
    folder : path, optional
        An existing export of the table.

    Raises
    ------
    UsageError
        An unknown runtime, or no C compiler.
    DataError
        The export's provenance differs from the table, or its periods or deadzone do.
    """
    if name not in RUNTIMES:
        raise UsageError(f"unknown runtime {name!r} (known runtimes: {', '.join(RUNTIMES)})")
    if name == "reference":
        return ReferenceRuntime(table)
    if name == "c":
        find_compiler()  # before exporting anything
    fresh = folder is None
    if fresh:
        options: dict[str, Any] = {}
        if name == "ros1":
            options["counts_per_rev"] = rig.counts_per_rev
        folder = Path(workdir) / f"export-{name}"
        # verify checks designs too: its own scratch export states what the table is
        export(table, target=EXPORT_TARGETS[name], out=folder, uncertified=True, **options)
    assert folder is not None
    runtime: Runtime
    if name == "python":
        runtime = PythonRuntime(folder)
    elif name == "c":
        runtime = CRuntime(folder, workdir)
    else:
        runtime = Ros1Runtime(folder, rig)
    runtime.temporary = fresh
    check_provenance(runtime, table)
    return runtime


def check_provenance(runtime: Runtime, table: ControllerTable) -> None:
    """The export must come from this very table, with its periods and deadzone.

    Parameters
    ----------
    runtime : Runtime
        An opened export runtime: its recorded table and input hashes, and its constants
        where it exposes them.
    table : ControllerTable
        The controller table under test.

    Raises
    ------
    DataError
        Naming the export and what differs.
    """
    want = table_sha256(table)
    where = str(runtime.folder)
    if runtime.table_sha256 is None:
        raise DataError("the export records no controller table sha256 (provenance)", file=where)
    if runtime.table_sha256 != want:
        data = table.provenance.get("input_sha256")
        if runtime.input_sha256 and data and runtime.input_sha256 != data:
            why = "designed from other response data"
        else:
            why = "another table from the same response data (a design and its certified table?)"
        raise DataError(
            f"the {runtime.name} export was made from controller table sha256 "
            f"{runtime.table_sha256}, not from this table ({want}): {why}; re-export it",
            file=where,
        )
    constants = getattr(runtime, "constants", None)
    if constants is None:
        return
    have = constants()
    want_values = {
        "sample_period": table.sample_period,
        "pulse_period": table.pulse_period,
        "deadzone": table.deadzone,
    }
    for key, value in have.items():
        expect = want_values[key]
        same = (
            float(np.float32(value)) == float(np.float32(expect))
            if isinstance(value, float)
            else value == expect
        )
        if not same:
            raise DataError(
                f"the {runtime.name} export has {key} {value}, the table {expect}",
                file=where,
                column=key,
            )


def static_errors(table: ControllerTable) -> list[int]:
    """Errors of the static agreement check: every integer within the range or the outermost
    node plus :data:`STATIC_MARGIN` (sampled beyond the range for nodes far out,
    :func:`toolkit.controller.agreement_errors`), and the int32 extremes [counts].

    Parameters
    ----------
    table : ControllerTable
        The controller table: its range and node displacements.

    Returns
    -------
    list of int
        The errors, ascending, then INT32_MIN and INT32_MAX [counts].
    """
    return agreement_errors(table, STATIC_MARGIN)


def static_check(runtime: Runtime, table: ControllerTable) -> tuple[int, list[int]]:
    """Compare a runtime with the reference on :func:`static_errors`: (errors checked, errors
    where the pulses differ).

    Parameters
    ----------
    runtime : Runtime
        The runtime under test.
    table : ControllerTable
        The controller table; the reference is :func:`toolkit.controller.pulse` on it.

    Returns
    -------
    checked : int
        Number of errors compared [-].
    differing : list of int
        The errors where the pulses differ bit for bit (float64 bytes) [counts].
    """
    errors = static_errors(table)
    bad = []
    for e in errors:
        want = pulse(table, e).astype(np.float64).tobytes()
        if runtime.pulse(e).tobytes() != want:
            bad.append(e)
    return len(errors), bad
