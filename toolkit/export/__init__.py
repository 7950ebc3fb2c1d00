"""``toolkit export``: runtimes of a controller table for C, Python, ROS 1 and ROS 2.

Each target is a module of this package (``c``, ``python``, ``ros1``, ``ros2``) with a
``build(table, *, name, **options) -> Bundle`` function and its ``OPTIONS``; runtime sources are
real files under ``templates/<target>/``. Every runtime matches the reference pulse
(:func:`toolkit.controller.pulse`) on every integer error; every export is deterministic (a
re-export is byte-identical) and carries the table's provenance (its sha256, the toolkit versions).
Each target module also loads its export back as a runtime (``CRuntime``, ``PythonRuntime``,
``Ros1Runtime``); :func:`export_kind` tells which target a folder holds.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from toolkit._stage import callable_as
from toolkit.controller import ControllerTable, as_controller
from toolkit.errors import MissingFileError, UsageError
from toolkit.export import c, python, ros1, ros2
from toolkit.export.common import Bundle, check_output, write_bundle

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["TARGETS", "ExportResult", "Target", "build_bundle", "export", "export_kind"]


@dataclass(frozen=True)
class Target:
    """An export target.

    Parameters
    ----------
    name : str
        The ``--target`` value.
    description : str
        One line for the help text.
    build : callable
        ``build(table, *, name, **options) -> Bundle``.
    options : mapping
        Option name -> description (the ``--OPTION`` flags of the command).
    default_name : str
        The ``--name`` used when none is given.
    """

    name: str
    description: str
    build: Callable[..., Bundle]
    options: Mapping[str, str]
    default_name: str


TARGETS: dict[str, Target] = {
    "c": Target(
        "c",
        "C99 runtime: pulse_controller.h/.c, generated pulse_table.c, CMake, Makefile, tests",
        c.build,
        c.OPTIONS,
        c.DEFAULT_NAME,
    ),
    "python": Target(
        "python",
        "one standalone pulse_controller.py, standard library only",
        python.build,
        python.OPTIONS,
        python.DEFAULT_NAME,
    ),
    "ros1": Target(
        "ros1",
        "catkin package with a rospy node (JointState in, std_msgs/Float64 effort out)",
        ros1.build,
        ros1.OPTIONS,
        ros1.DEFAULT_NAME,
    ),
    "ros2": Target(
        "ros2",
        "ament_python package with an rclpy node (JointState in, std_msgs/Float64 effort out)",
        ros2.build,
        ros2.OPTIONS,
        ros2.DEFAULT_NAME,
    ),
}
"""The export targets by name."""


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


def build_bundle(
    controller: ControllerTable | Mapping[str, Any] | str | os.PathLike[str],
    *,
    target: str,
    name: str | None = None,
    **options: Any,
) -> Bundle:
    """The files of an export, in memory (see :func:`export`); nothing is written.

    Parameters
    ----------
    controller : ControllerTable, mapping or path
        The table (``controller.json`` or ``certified.json``), validated against its schema.
    target : {"c", "python", "ros1", "ros2"}
        The runtime to generate.
    name : str, optional
        The table's symbol (C), module name (Python) or package name (ROS); see :func:`export`.
    **options
        Target options (see :func:`export`); None values are ignored.

    Returns
    -------
    Bundle
        The files and the summary of the export.

    Raises
    ------
    DataError
        The table fails its schema.
    UsageError
        Unknown target or option, a bad name or option value.
    """
    if target not in TARGETS:
        raise UsageError(f"unknown target {target!r} (known targets: {', '.join(TARGETS)})")
    spec = TARGETS[target]
    given = {k: v for k, v in options.items() if v is not None}
    unknown = sorted(set(given) - set(spec.options))
    if unknown:
        known = ", ".join(spec.options) or "none"
        raise UsageError(
            f"unknown option{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} for target "
            f"{target} (its options: {known})"
        )
    table = as_controller(controller)
    return spec.build(table, name=name, **given)


def export(
    controller: ControllerTable | Mapping[str, Any] | str | os.PathLike[str],
    *,
    target: str,
    out: str | os.PathLike[str],
    name: str | None = None,
    force: bool = False,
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
    UsageError
        Unknown target or option, a bad name or option value, an output folder that exists and
        is not empty (without ``force``). Nothing is written.
    """
    out_path = Path(out)
    if target not in TARGETS:
        raise UsageError(f"unknown target {target!r} (known targets: {', '.join(TARGETS)})")
    check_output(out_path, force)
    bundle = build_bundle(controller, target=target, name=name, **options)
    files = write_bundle(bundle, out_path, force=force)
    return ExportResult(
        target=target,
        out=out_path,
        files=tuple(files),
        summary=f"{bundle.summary}\n-> {out_path}",
        table=as_controller(controller),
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
        raise MissingFileError(path, "export folder")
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


callable_as(__name__, export)  # toolkit.export(...) is toolkit.export.export(...)
