"""Export target ``ros1``: a catkin package with two nodes, rospy and roscpp, of one controller.

Layout (``NAME`` is the package name, default ``pulse_controller``)::

    NAME/package.xml               format 3, build type catkin, roscpp, rospy, msgs
    NAME/CMakeLists.txt, setup.py  catkin_python_setup, the C runtime, the roscpp node
    NAME/config/NAME.yaml          the table as rosparam parameters (nested arrays are fine)
    NAME/launch/NAME.launch        the node (impl:=py|cpp) with its parameters and remappings
    NAME/scripts/NAME_node         the rospy node
    NAME/scripts/NAME_runner       the experiment runner (a plan as JSON in, experiments CSV out)
    NAME/src/NAME/                 pulse_controller.py (the standalone runtime), pulse_loop.py
    NAME/src/NAME_node.cpp         the roscpp node, executable NAME_cpp_node
    NAME/src/c/                    the C runtime and its test, as ``--target c`` writes them

Both nodes read the table from the parameter server (the roscpp node checks it against the table
compiled into it), take ``sensor_msgs/JointState`` (position [rad] -> counts with
``counts_per_rev``) and a ``std_msgs/Int64`` target [counts], and publish ``std_msgs/Float64``
effort [N·m] sample by sample, one pulse per pulse period, until the error is within the
deadzone. Neither needs numpy nor the toolkit.

:class:`Ros1Runtime` runs an export back, its parameter file through its own node core without
rospy, for ``toolkit verify``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit.controller import ControllerTable
from toolkit.errors import DataError, UsageError
from toolkit.export import c
from toolkit.export.common import (
    ROS_OPTIONS,
    Bundle,
    Provenance,
    RosOptions,
    Runtime,
    import_file,
    markdown_text,
    provenance,
    py_float,
    read_provenance,
    render,
    ros_options,
    template_text,
    xml_text,
    yaml_float,
    yaml_string,
)
from toolkit.export.python import module_source

if TYPE_CHECKING:
    from toolkit.sim.rig import Rig

__all__ = [
    "C_RUNTIME_FILES",
    "DEFAULT_NAME",
    "OPTIONS",
    "Ros1Runtime",
    "build",
    "package_values",
    "params_yaml",
]

DEFAULT_NAME = "pulse_controller"
OPTIONS: dict[str, str] = dict(ROS_OPTIONS)
"""Target options: option name -> description."""
C_RUNTIME_FILES = (
    "pulse_controller.h",
    "pulse_controller.c",
    "pulse_table.c",
    "pulse_table.h",
    "tests/test_pulse_controller.c",
    "test_vectors/pulse.txt",
)
"""The files of ``toolkit export --target c`` the package ships under ``src/c/``, unchanged."""


def params_yaml(table: ControllerTable, opts: RosOptions, prov: Provenance, template: str) -> str:
    """The table as a rosparam file (``config/NAME.yaml``).

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    opts : RosOptions
        The checked options of the export (package, ``counts_per_rev``, joint).
    prov : Provenance
        The table's provenance, for the header comment.
    template : str
        Path of the parameter-file template under ``templates/``
        (``ros1/config/params.yaml.in``).

    Returns
    -------
    str
        The YAML text: ``counts_per_rev`` and ``joint_name``, the periods, the deadzone, the
        node displacements and one row of torque samples per node (nested arrays), plus the
        range, alpha, max_pulses and table sha256 for information.
    """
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
    """Placeholder values shared by the package's templates.

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    opts : RosOptions
        The checked options of the export.
    prov : Provenance
        The table's provenance.

    Returns
    -------
    dict
        Placeholder name -> value, for :func:`~toolkit.export.common.render`; the package.xml
        fields are escaped for XML.
    """
    return {
        "package": opts.package,
        "toolkit_version": prov.exported_with,
        "version": opts.version,
        "provenance_sentence": xml_text(prov.sentence()),
        "maintainer": xml_text(opts.maintainer),
        "maintainer_email": xml_text(opts.maintainer_email),
        "license": xml_text(opts.license),
        "counts_per_rev": opts.counts_per_rev,
        "joint_name": markdown_text(opts.joint_name) if opts.joint_name else "(the first joint)",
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
        f"scripts/{pkg}_runner",
        render("ros1/scripts/runner.in", {**values, "provenance": prov.comment("")}),
        executable=True,
    )
    bundle.add(
        f"launch/{pkg}_runner.launch",
        render(
            "ros1/launch/runner.launch.in",
            {
                **values,
                "provenance": prov.comment("     "),
                "joint_name_param": xml_text(opts.joint_name),
            },
        ),
    )
    bundle.add(
        f"src/{pkg}/__init__.py",
        f'"""Pulse controller runtime of the ROS 1 package {pkg} (toolkit export)."""\n',
    )
    bundle.add(
        f"src/{pkg}/pulse_controller.py", module_source(table, module=f"{pkg}.pulse_controller")
    )
    bundle.add(f"src/{pkg}/pulse_loop.py", template_text("common/pulse_loop.py"))
    runtime = c.build(table)
    for relpath in C_RUNTIME_FILES:
        bundle.add(f"src/c/{relpath}", runtime.files[relpath][0])
    bundle.add(
        f"src/{pkg}_node.cpp",
        render(
            "ros1/src/node.cpp.in",
            {
                **values,
                "provenance": prov.comment("// "),
                "symbol": c.DEFAULT_NAME,
                "capacity_macro": f"{c.DEFAULT_NAME}_CAPACITY",
                "range_macro": f"{c.DEFAULT_NAME}_RANGE",
            },
        ),
    )
    bundle.add(
        "README.md", render("ros1/README.md.in", {**values, "provenance": prov.comment("    ")})
    )
    bundle.summary = (
        f"ROS 1 catkin package {pkg}: rospy node {pkg}_node and roscpp node {pkg}_cpp_node "
        f"(C runtime), {len(table.torques)} nodes, "
        f"deadzone {table.deadzone} counts, {opts.counts_per_rev} counts/rev, joint "
        f"{opts.joint_name or '(first)'}; table sha256 {prov.table_sha256}"
    )
    return bundle


# ---------------------------------------------------------------------------------------------
# Running the export back
# ---------------------------------------------------------------------------------------------
class Ros1Runtime(Runtime):
    """The ROS 1 package: its parameter file run by its own node core, without rospy.

    The table comes from ``config/NAME.yaml`` (parsed as rosparam would), the controller and the
    loop from the package's ``src/NAME/pulse_controller.py`` and ``src/NAME/pulse_loop.py``.
    Each pulse is decided as the node decides it: a joint state [rad] and a target [counts] go
    into ``PulseLoop``, which starts the pulse at the pulse period and emits its samples and a
    closing zero (the zero is the command the rig holds after every pulse anyway).

    Parameters
    ----------
    folder : path
        The package folder.
    rig : Rig
        The rig the package will drive; its encoder must match ``counts_per_rev``.
    """

    name = "ros1"

    def __init__(self, folder: str | os.PathLike[str], rig: Rig) -> None:
        super().__init__()
        self.folder = Path(folder)
        configs = sorted((self.folder / "config").glob("*.yaml"))
        if len(configs) != 1:
            raise DataError(
                f"expected one parameter file config/NAME.yaml, found {len(configs)}",
                file=str(self.folder),
            )
        self.config = configs[0]
        params = self._read_yaml(self.config)
        package = self.config.stem
        src = self.folder / "src" / package
        for name in ("pulse_controller.py", "pulse_loop.py"):
            if not (src / name).is_file():
                raise DataError(
                    f"the ROS 1 package lacks src/{package}/{name}", file=str(self.folder)
                )
        runtime = import_file(src / "pulse_controller.py", "ros1_controller")
        loop = import_file(src / "pulse_loop.py", "ros1_loop")
        for key in (
            "displacements",
            "torques",
            "deadzone",
            "sample_period",
            "pulse_period",
            "counts_per_rev",
        ):
            if key not in params:
                raise DataError("parameter missing", file=str(self.config), column=key)
        cpr = params["counts_per_rev"]
        if cpr != rig.counts_per_rev:
            raise DataError(
                f"counts_per_rev {cpr} differs from the {rig.counts_per_rev} counts/rev of rig "
                f"{rig.name}: the node would misread the joint states",
                file=str(self.config),
                column="counts_per_rev",
            )
        try:
            self.controller = runtime.PulseController(
                params["displacements"],
                params["torques"],
                params["deadzone"],
                params["sample_period"],
                params["pulse_period"],
            )
        except (TypeError, ValueError) as err:
            raise DataError(f"the node rejects the table: {err}", file=str(self.config)) from None
        self._loop = loop.PulseLoop
        self.counts_per_rev = int(cpr)
        self.joint_name = str(params.get("joint_name") or "")
        self._rad = 2.0 * math.pi / rig.counts_per_rev
        self.params = params
        sha = params.get("table_sha256")
        self.table_sha256 = str(sha) if sha else None
        self.input_sha256 = read_provenance(self.config.read_text(encoding="utf-8"))[1]
        self.description = f"config/{self.config.name} run by src/{package}/pulse_loop.py"

    @staticmethod
    def _read_yaml(path: Path) -> dict[str, Any]:
        try:
            import yaml
        except ImportError:
            raise UsageError(
                "the ros1 runtime reads its YAML parameters with PyYAML: pip install PyYAML"
            ) from None
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except yaml.YAMLError as err:
            raise DataError(f"not valid YAML: {err}", file=str(path)) from None
        if not isinstance(data, dict):
            raise DataError("not a rosparam mapping", file=str(path))
        return data

    def constants(self) -> dict[str, float]:
        """Sample period, pulse period [s] and deadzone [counts] of the parameter file."""
        return {
            "sample_period": float(self.params["sample_period"]),
            "pulse_period": float(self.params["pulse_period"]),
            "deadzone": int(self.params["deadzone"]),
        }

    def pulse(self, error_counts: int) -> np.ndarray:
        """The pulse the node's loop starts for an error.

        A fresh ``PulseLoop`` gets the target 0 [counts] and the joint state of the position
        ``-error_counts`` [rad]; it must start one pulse at the pulse period and emit its
        samples and one closing zero.

        Parameters
        ----------
        error_counts : int
            Desired minus measured position [counts]; the controller saturates it to int32.

        Returns
        -------
        ndarray
            Torque samples [N·m], one per sample period, without the closing zero; empty
            inside the deadzone.

        Raises
        ------
        DataError
            The loop decided no pulse, or emitted other samples than the pulse and one zero.
        """
        loop = self._loop(self.controller, self.counts_per_rev, self.joint_name)
        # The joint state a driver publishes for the reading -error, the target 0: the node's
        # error target - position is then the episode's error.
        loop.on_target(0)
        loop.on_joint_state([self.joint_name or "joint"], [-int(error_counts) * self._rad], 0.0)
        started = loop.on_pulse_period(0.0)
        if started is None:
            raise DataError(
                "the node's loop decided no pulse on a fresh joint state", file=str(self.folder)
            )
        emitted = []
        t = 0.0
        while (sample := loop.next_sample(t)) is not None:
            emitted.append(sample)
            t += self.controller.sample_period
        expect = [*started, 0.0] if started else []
        if emitted != expect:
            raise DataError(
                f"the node's loop emitted {len(emitted)} samples for a pulse of {len(started)} "
                "(expected the pulse and one closing zero)",
                file=str(self.folder),
            )
        return np.asarray(started, dtype=np.float64)
