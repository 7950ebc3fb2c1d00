"""Controllers held against each other on the same episodes: the like-for-like comparison.

:func:`compare` verifies each controller table through the reference runtime on the same rig,
starts, targets, sub-count positions and drifts (one seed), and the PID baseline once, with the
time budget of the first table; :class:`Comparison` lays the figures side by side: nodes, the
deadzone at design and after certification, pulses, final errors (mean, p95 and max, and within
one stated accuracy for every row), time to position. Maxima are compared with maxima and p95s
with p95s; a row's deadzone is its own, so ``within`` the common accuracy is the column that
compares them all.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from toolkit._checks import check_count
from toolkit.controller import ControllerTable, as_controller
from toolkit.errors import UsageError
from toolkit.io import json_text

__all__ = ["ACCURACY", "Comparison", "compare"]

ACCURACY = 4
"""The accuracy every controller is also measured against: the paper's ±4 counts [counts]."""

COLUMNS: tuple[tuple[str, str], ...] = (
    ("controller", "controller"),
    ("nodes", "nodes"),
    ("deadzone_design", "deadzone: design"),
    ("deadzone_certified", "certified"),
    ("max_pulses", "max_pulses"),
    ("pulse_period", "pulse period [s]"),
    ("pulses_mean", "pulses: mean"),
    ("pulses_max", "max"),
    ("final_mean", "final error: mean"),
    ("final_p95", "p95"),
    ("final_max", "max [counts]"),
    ("within", "within ±{accuracy}"),
    ("time_mean", "time to position: mean"),
    ("time_p95", "p95"),
    ("time_max", "max [s]"),
)
"""The figures of a row (key, header of the Markdown table)."""


@dataclass(frozen=True)
class Comparison:
    """Figures of several controllers (and the PID) on the same episodes.

    Attributes
    ----------
    rows : tuple of dict
        One per controller, then the PID: the keys of :data:`COLUMNS` (None where a figure does
        not apply, such as the PID's nodes); pulses [-], final |error| [counts], time [s].
    settings : dict
        rig, episodes, seed, targets [counts], accuracy [counts], pid_duration [s] or None.
    """

    rows: tuple[dict[str, Any], ...]
    settings: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """The comparison as a plain dictionary (for ``--json``)."""
        return {"settings": dict(self.settings), "rows": [dict(r) for r in self.rows]}

    def to_json(self) -> str:
        """The comparison as JSON text (sorted keys)."""
        return json_text(self.to_dict())

    def to_markdown(self) -> str:
        """The comparison as a Markdown table, with a line saying what it was measured on."""
        s = self.settings
        head = [h.format(accuracy=s["accuracy"]) for _, h in COLUMNS]
        lines = ["| " + " | ".join(head) + " |", "|" + " --- |" + " ---: |" * (len(head) - 1)]
        for row in self.rows:
            lines.append("| " + " | ".join(_cell(k, row[k]) for k, _ in COLUMNS) + " |")
        pid = (
            f"; the PID had {s['pid_duration']:g} s per episode (the first table's max_pulses "
            "× pulse period) and gains searched for it"
            if s["pid_duration"] is not None
            else ""
        )
        lines.append("")
        lines.append(
            f"{s['episodes']} episodes on rig {s['rig']} (seed {s['seed']}, targets within "
            f"±{s['targets']} counts), the same for every row, through the reference runtime{pid}."
        )
        return "\n".join(lines)


def _cell(key: str, value: Any) -> str:
    if value is None:
        return "–"
    if key == "within":
        return f"{value:.1%}"
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)


def _name(table: Any, k: int) -> str:
    if isinstance(table, str | os.PathLike):
        return Path(table).stem
    return f"table {k + 1}"


def compare(
    tables: Mapping[str, Any] | Sequence[Any],
    *,
    rig: Any = "paper",
    episodes: int = 1000,
    seed: int = 1,
    targets: int = 100,
    accuracy: int = ACCURACY,
    pid: bool = True,
) -> Comparison:
    """Verify each controller table on the same episodes and lay the figures side by side.

    Parameters
    ----------
    tables : mapping of name to table, or sequence of tables
        Controller tables (``ControllerTable``, documents or paths); a sequence is named by the
        file stems.
    rig : str, path or Rig
        The rig of every episode (:func:`toolkit.verify.verify`).
    episodes : int
        Episodes per controller [-].
    seed : int
        Seed of the episodes, the same for every controller.
    targets : int
        Largest |target − start| [counts].
    accuracy : int
        The accuracy every row is measured against as well as its own deadzone [counts].
    pid : bool
        Add the PID baseline, with the first table's time budget.

    Returns
    -------
    Comparison

    Raises
    ------
    UsageError
        No table, a bad option.
    """
    from toolkit.verify import verify

    named = (
        dict(tables)
        if isinstance(tables, Mapping)
        else {_name(t, k): t for k, t in enumerate(tables)}
    )
    if not named:
        raise UsageError("compare needs at least one controller table")
    accuracy = check_count(accuracy, "accuracy")
    rows: list[dict[str, Any]] = []
    pid_row = None
    pid_duration = None
    for k, (name, source) in enumerate(named.items()):
        table = as_controller(source)
        v = verify(
            table,
            rig=rig,
            runtimes="reference",
            episodes=episodes,
            seed=seed,
            targets=targets,
            pid=pid and k == 0,
            min_success=0.0,
        )
        run = v.runs["reference"]
        rows.append(
            {
                "controller": name,
                **_table_figures(table),
                **_episode_figures(run.figures, np.abs(run.final_errors), accuracy),
            }
        )
        if v.pid is not None:
            pid_duration = v.pid.duration
            final = np.abs(v.pid.final_errors)
            pid_row = {
                "controller": "PID",
                **dict.fromkeys(
                    ("nodes", "deadzone_design", "deadzone_certified", "max_pulses"), None
                ),
                "pulse_period": None,
                "pulses_mean": None,
                "pulses_max": None,
                **_final(v.pid.figures["final_error"], final, accuracy),
                **_times(v.pid.figures["time_to_position"]),
            }
    if pid_row is not None:
        rows.append(pid_row)
    settings = {
        "rig": rig if isinstance(rig, str) else getattr(rig, "name", str(rig)),
        "episodes": episodes,
        "seed": seed,
        "targets": targets,
        "accuracy": accuracy,
        "pid_duration": pid_duration,
    }
    return Comparison(tuple(rows), settings)


def _table_figures(table: ControllerTable) -> dict[str, Any]:
    """Nodes, deadzones (design and, for a certified table, certified), max_pulses, period."""
    doc = table.to_dict()
    oos = doc.get("out_of_sample")
    return {
        "nodes": len(doc["nodes"]),
        "deadzone_design": oos["design_deadzone"] if oos else table.deadzone,
        "deadzone_certified": oos["deadzone"] if oos else None,
        "max_pulses": table.max_pulses,
        "pulse_period": table.pulse_period,
    }


def _episode_figures(figures: Mapping[str, Any], final: np.ndarray, accuracy: int) -> dict:
    pulses = figures["pulses"]
    return {
        "pulses_mean": pulses["mean"],
        "pulses_max": None if pulses["max"] is None else int(pulses["max"]),
        **_final(figures["final_error"], final, accuracy),
        **_times(figures["time_to_position"]),
    }


def _final(fe: Mapping[str, Any], final: np.ndarray, accuracy: int) -> dict[str, Any]:
    return {
        "final_mean": fe["mean"],
        "final_p95": fe["p95"],
        "final_max": None if fe["max"] is None else int(fe["max"]),
        "within": float(np.mean(final <= accuracy)) if final.size else None,
    }


def _times(tt: Mapping[str, Any]) -> dict[str, Any]:
    return {
        f"time_{k}": (None if tt[k] is None or not math.isfinite(tt[k]) else float(tt[k]))
        for k in ("mean", "p95", "max")
    }
