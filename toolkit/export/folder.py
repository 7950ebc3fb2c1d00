"""An export in its folder: :func:`export` writes one, :func:`export_kind` tells which target one
holds, and :class:`ExportResult` is what an export wrote.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from toolkit.controller import ControllerTable, as_controller
from toolkit.errors import UsageError
from toolkit.evidence import check_evidence
from toolkit.export.common import check_output, write_bundle
from toolkit.export.targets import TARGETS, build_bundle
from toolkit.io import input_error

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["ExportResult", "export", "export_kind"]


@dataclass(frozen=True)
class ExportResult:
    """What an export wrote.

    Parameters
    ----------
    target : str
        The target's name: ``c``, ``python``, ``ros1`` or ``ros2`` (a key of :data:`TARGETS`).
    out : Path
        The output folder.
    files : tuple of Path
        Every file written, in sorted order.
    summary : str
        One paragraph for the command's output.
    table : ControllerTable, optional
        The table that was exported, for :meth:`plot`; None when the result carries none.
    """

    target: str
    out: Path
    files: tuple[Path, ...]
    summary: str
    table: ControllerTable | None = None

    def to_frame(self) -> pd.DataFrame:
        """The files written: relative ``path``, ``bytes`` and ``sha256``, sorted by path."""
        rows = []
        for f in self.files:
            data = Path(f).read_bytes()
            rows.append(
                {
                    "path": Path(f).relative_to(self.out).as_posix(),
                    "bytes": len(data),
                    "sha256": hashlib.sha256(data).hexdigest(),
                }
            )
        return pd.DataFrame(rows, columns=["path", "bytes", "sha256"])

    def plot(self, ax: Axes | None = None) -> Axes:
        """The pulses the exported runtime emits, torque against error and sample (eq. 13).

        See :func:`toolkit.plots.pulse_map`; the runtime's test vectors hold the same values.

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Where to draw.

        Returns
        -------
        matplotlib Axes

        Raises
        ------
        UsageError
            The result carries no controller table.
        """
        from toolkit.plots import pulse_map

        if self.table is None:
            raise UsageError("this export result carries no controller table to plot")
        return pulse_map(self.table, ax)


def export(
    controller: ControllerTable | Mapping[str, Any] | str | os.PathLike[str],
    *,
    target: str,
    out: str | os.PathLike[str],
    name: str | None = None,
    force: bool = False,
    uncertified: bool = False,
    **options: Any,
) -> ExportResult:
    """Export a controller table as a runtime package.

    Parameters
    ----------
    controller : ControllerTable, mapping or path
        The table (``controller.json`` or ``certified.json``), validated against its schema.
    target : {"c", "python", "ros1", "ros2"}
        The runtime to generate.
    out : path
        Output folder, written atomically; it must not exist or be empty, unless ``force``.
    name : str, optional
        C: the table's symbol (default ``PC_TABLE``), a C identifier. Python: the module name
        (default ``pulse_controller``). ROS: the package name (default ``pulse_controller``),
        REP 144.
    force : bool
        Replace a non-empty output folder.
    uncertified : bool
        Export a table that carries no out-of-sample certificate (a design, not yet checked on
        fresh experiments by ``toolkit certify``); every generated file then says it is not
        certified. Without it such a table is refused.
    **options
        Target options; None values are ignored. C: ``dac_bits`` [bits] and
        ``dac_full_scale`` [N·m] (together) for the integer DAC runtime. ROS 1 and ROS 2:
        ``counts_per_rev`` [counts/rev] (required), ``joint_name``, ``maintainer``,
        ``maintainer_email``, ``license``.

    Returns
    -------
    ExportResult

    Raises
    ------
    DataError
        The table fails its schema.
    EvidenceError
        The table states a deadzone, range or nodes its certificates do not support
        (:func:`toolkit.evidence.check_evidence`).
    UsageError
        Unknown target or option, a bad name or option value, an output folder that exists and
        is not empty (without ``force``), a table without an out-of-sample certificate (without
        ``uncertified``). Nothing is written.
    """
    out_path = Path(out)
    if target not in TARGETS:
        raise UsageError(f"unknown target {target!r} (known targets: {', '.join(TARGETS)})")
    table = as_controller(controller)
    check_evidence(table)
    if table.out_of_sample is None and not uncertified:
        raise UsageError(
            f"{table.file or 'the table'} is a design, not certified: nothing has checked its "
            f"deadzone {table.deadzone} on fresh experiments; certify it (toolkit plan --validate, "
            "measure the plan, toolkit certify) or export it as it is with --uncertified "
            "(uncertified=True), which every generated file then states"
        )
    check_output(out_path, force)
    bundle = build_bundle(table, target=target, name=name, **options)
    files = write_bundle(bundle, out_path, force=force)
    return ExportResult(
        target=target,
        out=out_path,
        files=tuple(files),
        summary=f"{bundle.summary}\n-> {out_path}",
        table=table,
    )


def export_kind(folder: str | os.PathLike[str]) -> str:
    """Which runtime an export folder holds: ``c``, ``python`` or ``ros1``.

    Parameters
    ----------
    folder : path-like
        The folder ``toolkit export`` wrote.

    Returns
    -------
    str

    Raises
    ------
    MissingFileError
        The folder does not exist.
    UsageError
        It is no export ``verify`` can run.
    """
    path = Path(folder)
    if not path.is_dir():
        raise input_error(path, "export folder", folder=True)
    if (path / "pulse_controller.h").is_file() and (path / "pulse_table.c").is_file():
        return "c"
    manifest = path / "package.xml"
    if manifest.is_file():
        text = manifest.read_text(encoding="utf-8")
        if "catkin" in text:
            return "ros1"
        raise UsageError(f"{path}: a ROS 2 package; verify runs the c, python and ros1 exports")
    if any("TABLE_SHA256 =" in p.read_text(encoding="utf-8") for p in path.glob("*.py")):
        return "python"
    raise UsageError(f"{path}: not an export of toolkit export (c, python or ros1)")
