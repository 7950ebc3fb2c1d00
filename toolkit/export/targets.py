"""The export targets: their names, options and build functions, and an export built in memory.

Each target is a module of :mod:`toolkit.export` (``c``, ``python``, ``ros1``, ``ros2``) with a
``build(table, *, name, **options) -> Bundle`` function, its ``OPTIONS`` and its
``DEFAULT_NAME``; :data:`TARGETS` lists them by name and :func:`build_bundle` checks a target and
its options and builds its files, nothing written.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from toolkit.controller import ControllerTable, as_controller
from toolkit.errors import UsageError
from toolkit.export import c, python, ros1, ros2
from toolkit.export.common import Bundle

__all__ = ["TARGETS", "Target", "build_bundle"]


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
