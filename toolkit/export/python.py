"""Export target ``python``: one standalone module, standard library only, the table embedded.

The module (``pulse_controller.py``, or ``NAME.py``) defines ``SAMPLE_PERIOD``, ``PULSE_PERIOD``,
``DEADZONE`` and ``pulse(error_counts: int) -> list[float]`` (DESIGN.md, "Python runtime"), plus
the class ``PulseController`` that runs any table (the ROS nodes build one from their
parameters). Its values equal the reference :func:`toolkit.controller.pulse` bit for bit: it
rounds to binary32 with ``struct`` after every operation, which is exact for these operations.
"""

from __future__ import annotations

from typing import Any

from toolkit.controller import ControllerTable
from toolkit.export.common import (
    Bundle,
    Provenance,
    check_python_module_name,
    provenance,
    py_float,
    render,
    wrap,
)

DEFAULT_NAME = "pulse_controller"
OPTIONS: dict[str, str] = {}
"""Target options (none): option name -> description."""


def _tuple(items: list[str]) -> str:
    """Items as the inside of a Python tuple display (a trailing comma for one item)."""
    if len(items) == 1:
        return items[0] + ","
    return ", ".join(items)


def module_source(table: ControllerTable, *, module: str = DEFAULT_NAME) -> str:
    """The source of the standalone runtime for a table.

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    module : str
        The module's name, for its usage notes.
    """
    prov = provenance(table)
    torques = []
    for k, q in enumerate(table.torques):
        items = [py_float(v) for v in q]
        head = f"    # node {k + 1}: displacement {int(table.displacements[k])} counts\n"
        if not items:
            torques.append(head + "    (),")
        elif len(items) == 1:
            torques.append(head + f"    ({items[0]},),")
        else:
            body = wrap(items, indent="        ", width=99)
            torques.append(head + "    (\n" + body + ",\n    ),")
    return render(
        "python/pulse_controller.py.in",
        {
            "toolkit_version": prov.exported_with,
            "provenance": prov.comment(""),
            "module": module,
            "sample_period": py_float(table.sample_period),
            "pulse_period": py_float(table.pulse_period),
            "deadzone": table.deadzone,
            "range": table.range,
            "alpha": py_float(table.alpha),
            "max_pulses": table.max_pulses,
            "table_sha256": prov.table_sha256,
            "displacements": _tuple([str(int(d)) for d in table.displacements]),
            "torques": "\n".join(torques),
        },
    )


def readme(table: ControllerTable, module: str, prov: Provenance) -> str:
    """The README of the Python export."""
    return render(
        "python/README.md.in",
        {
            "module": module,
            "provenance": prov.comment("    "),
            "deadzone": table.deadzone,
            "range": table.range,
            "sample_period": py_float(table.sample_period),
            "pulse_period": py_float(table.pulse_period),
            "capacity": table.capacity,
        },
    )


def build(table: ControllerTable, *, name: str | None = None, **options: Any) -> Bundle:
    """The files of the Python export: ``NAME.py`` and ``README.md``.

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    name : str, optional
        Module name (default ``pulse_controller``): a Python identifier.
    """
    module = check_python_module_name(DEFAULT_NAME if name is None else name)
    prov = provenance(table)
    bundle = Bundle()
    bundle.add(f"{module}.py", module_source(table, module=module))
    bundle.add("README.md", readme(table, module, prov))
    bundle.summary = (
        f"python runtime {module}.py: {len(table.torques)} nodes, deadzone {table.deadzone} "
        f"counts, pulses of up to {table.capacity} samples; table sha256 {prov.table_sha256}"
    )
    return bundle
