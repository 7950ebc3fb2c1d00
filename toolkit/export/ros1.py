"""Export target ``ros1``: a catkin package whose rospy node runs the standalone Python runtime.

Layout (``NAME`` is the package name, default ``pulse_controller``)::

    NAME/package.xml               format 3, build type catkin, exec_depend rospy, msgs
    NAME/CMakeLists.txt, setup.py  catkin_python_setup, catkin_install_python
    NAME/config/NAME.yaml          the table as rosparam parameters (nested arrays are fine)
    NAME/launch/NAME.launch        the node with its parameters and topic remappings
    NAME/scripts/NAME_node         the rospy node
    NAME/src/NAME/                 pulse_controller.py (the standalone runtime), pulse_loop.py

The node reads the table from the parameter server, takes ``sensor_msgs/JointState`` (position
[rad] -> counts with ``counts_per_rev``) and a ``std_msgs/Int64`` target [counts], and publishes
``std_msgs/Float64`` effort [N·m] sample by sample, one pulse per pulse period, until the error
is within the deadzone. It needs neither numpy nor the toolkit.
"""

from __future__ import annotations

from typing import Any

from toolkit.controller import ControllerTable
from toolkit.export.common import (
    ROS_OPTIONS,
    Bundle,
    Provenance,
    RosOptions,
    provenance,
    py_float,
    render,
    ros_options,
    template_text,
    xml_text,
    yaml_float,
    yaml_string,
)
from toolkit.export.python import module_source

DEFAULT_NAME = "pulse_controller"
OPTIONS: dict[str, str] = dict(ROS_OPTIONS)
"""Target options: option name -> description."""


def params_yaml(table: ControllerTable, opts: RosOptions, prov: Provenance, template: str) -> str:
    """The table as a rosparam file (``config/NAME.yaml``)."""
    torques = []
    for k, q in enumerate(table.torques):
        items = [yaml_float(v) for v in q]
        row = "[" + ", ".join(items) + "]"
        torques.append(f"  - {row}  # node {k + 1}: {int(table.displacements[k])} counts")
    return render(
        template,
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
            "displacements": ", ".join(str(int(d)) for d in table.displacements),
            "torques": "\n".join(torques),
        },
    )


def package_values(table: ControllerTable, opts: RosOptions, prov: Provenance) -> dict[str, Any]:
    """Placeholder values shared by the package's templates."""
    return {
        "package": opts.package,
        "toolkit_version": prov.exported_with,
        "version": opts.version,
        "provenance_sentence": xml_text(prov.sentence()),
        "maintainer": xml_text(opts.maintainer),
        "maintainer_email": xml_text(opts.maintainer_email),
        "license": xml_text(opts.license),
        "counts_per_rev": opts.counts_per_rev,
        "joint_name": opts.joint_name or "(the first joint)",
        "deadzone": table.deadzone,
        "range": table.range,
        "capacity": table.capacity,
        "sample_period": py_float(table.sample_period),
        "pulse_period": py_float(table.pulse_period),
        "nodes": len(table.torques),
        "table_sha256": prov.table_sha256,
    }


def build(table: ControllerTable, *, name: str | None = None, **options: Any) -> Bundle:
    """The files of the ROS 1 (catkin) package.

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
    prov = provenance(table)
    pkg = opts.package
    values = package_values(table, opts, prov)
    bundle = Bundle()
    bundle.add(
        "package.xml",
        render("ros1/package.xml.in", {**values, "provenance": prov.comment("     ")}),
    )
    bundle.add(
        "CMakeLists.txt",
        render("ros1/CMakeLists.txt.in", {**values, "provenance": prov.comment("# ")}),
    )
    bundle.add("setup.py", render("ros1/setup.py.in", values))
    bundle.add(f"config/{pkg}.yaml", params_yaml(table, opts, prov, "ros1/config/params.yaml.in"))
    bundle.add(
        f"launch/{pkg}.launch",
        render("ros1/launch/node.launch.in", {**values, "provenance": prov.comment("     ")}),
    )
    bundle.add(
        f"scripts/{pkg}_node",
        render("ros1/scripts/node.in", {**values, "provenance": prov.comment("")}),
        executable=True,
    )
    bundle.add(
        f"src/{pkg}/__init__.py",
        f'"""Pulse controller runtime of the ROS 1 package {pkg} (toolkit export)."""\n',
    )
    bundle.add(
        f"src/{pkg}/pulse_controller.py", module_source(table, module=f"{pkg}.pulse_controller")
    )
    bundle.add(f"src/{pkg}/pulse_loop.py", template_text("common/pulse_loop.py"))
    bundle.add(
        "README.md", render("ros1/README.md.in", {**values, "provenance": prov.comment("    ")})
    )
    bundle.summary = (
        f"ROS 1 catkin package {pkg}: rospy node {pkg}_node, {len(table.torques)} nodes, "
        f"deadzone {table.deadzone} counts, {opts.counts_per_rev} counts/rev, joint "
        f"{opts.joint_name or '(first)'}; table sha256 {prov.table_sha256}"
    )
    return bundle
