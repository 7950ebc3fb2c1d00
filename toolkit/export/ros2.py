"""Export target ``ros2``: an ament_python package whose rclpy node runs the standalone runtime.

Layout (``NAME`` is the package name, default ``pulse_controller``)::

    NAME/package.xml                 format 3, <export><build_type>ament_python</build_type>
    NAME/setup.py, setup.cfg, resource/NAME
    NAME/config/params.yaml          NAME: ros__parameters: the table as flat arrays + shapes
    NAME/launch/NAME.launch.py       the node with its parameters and topic remappings
    NAME/NAME/node.py                the rclpy node (console script NAME_node)
    NAME/NAME/pulse_controller.py    the standalone runtime (table embedded, used as defaults)
    NAME/NAME/pulse_loop.py          the loop, shared with the ROS 1 node

The node behaves as the ROS 1 node (both wrap ``pulse_loop.PulseLoop``). No ROS 2 runtime runs in
the toolkit's CI: the tests validate package.xml with catkin_pkg, the parameter file's structure
and shapes, compile the Python, and run the loop against the reference without rclpy.
"""

from __future__ import annotations

from typing import Any

from toolkit.controller import ControllerTable
from toolkit.errors import UsageError
from toolkit.export.common import (
    ROS_OPTIONS,
    Bundle,
    Provenance,
    RosOptions,
    provenance,
    render,
    ros_options,
    template_text,
    wrap,
    yaml_float,
    yaml_string,
)
from toolkit.export.python import module_source
from toolkit.export.ros1 import package_values

__all__ = ["DEFAULT_NAME", "OPTIONS", "build", "params_yaml"]

DEFAULT_NAME = "pulse_controller"
OPTIONS: dict[str, str] = dict(ROS_OPTIONS)
"""Target options: option name -> description."""


def params_yaml(table: ControllerTable, opts: RosOptions, prov: Provenance) -> str:
    """``config/params.yaml``: ``NAME: ros__parameters:`` with flat arrays and their shapes.

    ROS 2 parameters cannot be nested arrays: the torque samples of all nodes are one flat
    array, with the number of samples of each node beside it.

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    opts : RosOptions
        The checked options of the export (package, ``counts_per_rev``, joint).
    prov : Provenance
        The table's provenance, for the header comment.

    Returns
    -------
    str
        The YAML text.
    """
    flat = [yaml_float(v) for q in table.torques for v in q]
    return render(
        "ros2/config/params.yaml.in",
        {
            "package": opts.package,
            "toolkit_version": prov.exported_with,
            "provenance": prov.comment("# "),
            "counts_per_rev": opts.counts_per_rev,
            "joint_name": yaml_string(opts.joint_name),
            "sample_period": yaml_float(table.sample_period),
            "pulse_period": yaml_float(table.pulse_period),
            "deadzone": table.deadzone,
            "range": table.range,
            "alpha": yaml_float(table.alpha),
            "max_pulses": table.max_pulses,
            "table_sha256": prov.table_sha256,
            "n_nodes": len(table.torques),
            "displacements": ", ".join(str(int(d)) for d in table.displacements),
            "torque_lengths": ", ".join(str(len(q)) for q in table.torques),
            "torques": wrap(flat, indent="      ", width=96) + ",",
        },
    )


def build(table: ControllerTable, *, name: str | None = None, **options: Any) -> Bundle:
    """The files of the ROS 2 (ament_python) package.

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    name : str, optional
        Package name (REP 144), default ``pulse_controller``.
    **options
        ``counts_per_rev`` [counts/rev] (required unless the table carries it), ``joint_name``,
        ``maintainer``, ``maintainer_email``, ``license``.
    """
    opts = ros_options(table, name=name, default_name=DEFAULT_NAME, **options)
    if sum(len(q) for q in table.torques) == 0:
        raise UsageError("the table has no torque samples: nothing for a ROS 2 node to send")
    prov = provenance(table)
    pkg = opts.package
    values = package_values(table, opts, prov)
    values.update(
        maintainer_py=opts.maintainer.replace("\\", "\\\\").replace('"', '\\"'),
        maintainer_email_py=opts.maintainer_email.replace("\\", "\\\\").replace('"', '\\"'),
        license_py=opts.license.replace("\\", "\\\\").replace('"', '\\"'),
    )
    bundle = Bundle()
    bundle.add(
        "package.xml",
        render("ros2/package.xml.in", {**values, "provenance": prov.comment("     ")}),
    )
    bundle.add("setup.py", render("ros2/setup.py.in", values))
    bundle.add("setup.cfg", render("ros2/setup.cfg.in", values))
    bundle.add(f"resource/{pkg}", "")
    bundle.add("config/params.yaml", params_yaml(table, opts, prov))
    bundle.add(
        f"launch/{pkg}.launch.py",
        render("ros2/launch/node.launch.py.in", {**values, "provenance": prov.comment("")}),
    )
    bundle.add(
        f"{pkg}/__init__.py",
        f'"""Pulse controller runtime of the ROS 2 package {pkg} (toolkit export)."""\n',
    )
    bundle.add(f"{pkg}/node.py", template_text("ros2/package/node.py"))
    bundle.add(f"{pkg}/pulse_controller.py", module_source(table, module=f"{pkg}.pulse_controller"))
    bundle.add(f"{pkg}/pulse_loop.py", template_text("common/pulse_loop.py"))
    bundle.add(
        "README.md", render("ros2/README.md.in", {**values, "provenance": prov.comment("    ")})
    )
    bundle.summary = (
        f"ROS 2 ament_python package {pkg}: rclpy node {pkg}_node, {len(table.torques)} nodes, "
        f"deadzone {table.deadzone} counts, {opts.counts_per_rev} counts/rev, joint "
        f"{opts.joint_name or '(first)'}; table sha256 {prov.table_sha256} (no ROS 2 runtime "
        "runs in the toolkit's CI)"
    )
    return bundle
