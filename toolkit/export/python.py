"""Export target ``python``: one standalone module, standard library only, the table embedded.

The module (``pulse_controller.py``, or ``NAME.py``) defines ``SAMPLE_PERIOD``, ``PULSE_PERIOD``,
``DEADZONE`` and ``pulse(error_counts: int) -> list[float]`` (docs/architecture.md, the
contracts), plus the class ``PulseController`` that runs any table (the ROS nodes build one from
their parameters). Its values equal the reference :func:`toolkit.controller.pulse` bit for bit: it
rounds to binary32 with ``struct`` after every operation, which is exact for these operations.

:class:`PythonRuntime` imports an export back from its file, for ``toolkit verify``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.controller import ControllerTable
from toolkit.errors import DataError
from toolkit.export.common import (
    Bundle,
    Provenance,
    Runtime,
    check_python_module_name,
    import_file,
    provenance,
    py_float,
    read_provenance,
    render,
    wrap,
)

__all__ = ["DEFAULT_NAME", "OPTIONS", "PythonRuntime", "build", "module_source"]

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


def _readme(table: ControllerTable, module: str, prov: Provenance) -> str:
    """The README of the Python export.

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    module : str
        The module's name (its file is ``MODULE.py``).
    prov : Provenance
        The table's provenance.

    Returns
    -------
    str
        ``README.md`` in Markdown.
    """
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
    **options
        None: the target has no options (:data:`OPTIONS`); any given here is ignored.
    """
    module = check_python_module_name(DEFAULT_NAME if name is None else name)
    prov = provenance(table)
    bundle = Bundle()
    bundle.add(f"{module}.py", module_source(table, module=module))
    bundle.add("README.md", _readme(table, module, prov))
    bundle.summary = (
        f"python runtime {module}.py: {len(table.torques)} nodes, deadzone {table.deadzone} "
        f"counts, pulses of up to {table.capacity} samples; table sha256 {prov.table_sha256}"
    )
    return bundle


# ---------------------------------------------------------------------------------------------
# Running the export back
# ---------------------------------------------------------------------------------------------
def _python_module_file(folder: Path) -> Path:
    """The runtime module of a Python export: ``pulse_controller.py``, or the one module there
    that defines ``TABLE_SHA256``."""
    default = folder / "pulse_controller.py"
    if default.is_file():
        return default
    found = sorted(
        p for p in folder.glob("*.py") if "TABLE_SHA256 =" in p.read_text(encoding="utf-8")
    )
    if len(found) != 1:
        raise DataError(
            f"expected one runtime module (pulse_controller.py) in the Python export, found "
            f"{len(found)}",
            file=str(folder),
        )
    return found[0]


class PythonRuntime(Runtime):
    """The standalone module of ``toolkit export --target python``, imported from its file.

    Parameters
    ----------
    folder : path
        The export folder.
    """

    name = "python"

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        super().__init__()
        self.folder = Path(folder)
        self.file = _python_module_file(self.folder)
        self.module = import_file(self.file, "python")
        for constant in ("SAMPLE_PERIOD", "PULSE_PERIOD", "DEADZONE", "pulse"):
            if not hasattr(self.module, constant):
                raise DataError(f"the runtime module defines no {constant}", file=str(self.file))
        sha = getattr(self.module, "TABLE_SHA256", None)
        self.table_sha256 = str(sha) if sha else None
        self.input_sha256 = read_provenance(self.module.__doc__ or "")[1]
        self.description = f"{self.file.name} (imported from its file)"
        self._pulse = self.module.pulse

    def constants(self) -> dict[str, float]:
        """The module's sample period, pulse period [s] and deadzone [counts]."""
        return {
            "sample_period": float(self.module.SAMPLE_PERIOD),
            "pulse_period": float(self.module.PULSE_PERIOD),
            "deadzone": int(self.module.DEADZONE),
        }

    def pulse(self, error_counts: int) -> np.ndarray:
        """The pulse the module's ``pulse`` returns for an error.

        Parameters
        ----------
        error_counts : int
            Desired minus measured position [counts]; the module saturates it to int32.

        Returns
        -------
        ndarray
            Torque samples [N·m], one per sample period (the module's binary32 values as
            float64); empty inside the deadzone.
        """
        return np.asarray(self._pulse(error_counts), dtype=np.float64)
