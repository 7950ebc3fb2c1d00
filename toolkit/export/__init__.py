"""``toolkit export``: runtimes of a controller table for C, Python, ROS 1 and ROS 2.

Each target is a module of this package (``c``, ``python``, ``ros1``, ``ros2``) with a
``build(table, *, name, **options) -> Bundle`` function and its ``OPTIONS``; runtime sources are
real files under ``templates/<target>/``. Every runtime matches the reference pulse
(:func:`toolkit.controller.pulse`) on every integer error; every export is deterministic (a
re-export is byte-identical) and carries the table's provenance (its sha256, the toolkit versions).
Each target module also loads its export back as a runtime (``CRuntime``, ``PythonRuntime``,
``Ros1Runtime``); :func:`export_kind` tells which target a folder holds.

The targets by name and an export built in memory are :mod:`toolkit.export.targets`; an export
written to its folder, and what it wrote, :mod:`toolkit.export.folder`.
"""

from __future__ import annotations

from toolkit._stage import callable_as
from toolkit.export.folder import ExportResult, export, export_kind
from toolkit.export.targets import TARGETS, Target, build_bundle

__all__ = ["TARGETS", "ExportResult", "Target", "build_bundle", "export", "export_kind"]

callable_as(__name__, export)  # toolkit.export(...) is toolkit.export.export(...)
