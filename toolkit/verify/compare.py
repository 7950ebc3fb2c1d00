"""Controllers held against each other on the same episodes: the like-for-like comparison.

:func:`compare` verifies each controller table through the reference runtime on the same rig,
starts, targets, sub-count positions and drifts (one seed), and the baselines once (the PID and
the peer controllers of :mod:`toolkit.sim.peers`), with the time budget of the first table;
:class:`Comparison` lays the figures side by side: nodes, the deadzone at design and after
certification, pulses, final errors (mean, p95 and max, and within one stated accuracy for every
row), time to position. Maxima are compared with maxima and p95s
with p95s; a row's deadzone is its own, so ``within`` the common accuracy is the column that
compares them all. A second table (:data:`LIKE_FOR_LIKE`) gives every controller, the baselines
too, the figures of :func:`toolkit.verify.peers.controller_figures`.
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
from toolkit.verify.peers import controller_figures, parse_baselines, table_figures
from toolkit.verify.verification import Verification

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

LIKE_FOR_LIKE: tuple[tuple[str, str], ...] = (
    ("controller", "controller"),
    ("success", "success"),
    ("final_median", "final \\|e\\|: median"),
    ("final_p95", "p95"),
    ("final_max", "max [counts]"),
    ("pulses_median", "pulses: median"),
    ("pulses_p95", "p95"),
    ("pulses_max", "max"),
    ("settle_median", "time to settle: median"),
    ("settle_p95", "p95"),
    ("settle_max", "max [s]"),
    ("limit_cycles", "limit cycles"),
    ("overshoots", "overshoots"),
)
"""The second table: every controller, the peers too, by the same figures (key, header):
success inside the deadzone (a table's own, the first table's for the PID and the peers) within
``max_pulses`` pulse periods, final |error|, pulses and time to settle, limit cycles, overshoots."""


@dataclass(frozen=True)
class Comparison:
    """Figures of several controllers (and the PID) on the same episodes.

    Attributes
    ----------
    rows : tuple of dict
        One per controller, then the PID: the keys of :data:`COLUMNS` (None where a figure does
        not apply, such as the PID's nodes); pulses [-], final |error| [counts], time [s].
    settings : dict
        rig, episodes, seed, targets [counts], accuracy [counts], pid_duration [s] or None (the
        baselines' episode length), peers (the peer controllers run).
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
        lines = _markdown(COLUMNS, self.rows, s)
        pid = ""
        if s["pid_duration"] is not None:
            who = "the baselines" if s.get("peers") else "the PID"
            pid = (
                f"; {who} had {s['pid_duration']:g} s per episode (the first table's max_pulses "
                "× pulse period) and were tuned for it"
            )
        lines.append("")
        lines.append(
            f"{s['episodes']} episodes on rig {s['rig']} (seed {s['seed']}, targets within "
            f"±{s['targets']} counts), the same for every row, through the reference runtime{pid}."
        )
        if s.get("peers"):
            lines += ["", *_markdown(LIKE_FOR_LIKE, self.rows, s), ""]
            lines.append(
                "Like for like: the same episodes, pulse period and torque limit, each baseline "
                f"tuned by the PID's search budget, episodes of {s['pid_duration']:g} s; success "
                "is inside the deadzone (each table's own, the first table's for the baselines) "
                "within max_pulses pulse periods."
            )
        return "\n".join(lines)


def _markdown(
    columns: Sequence[tuple[str, str]], rows: Sequence[Mapping[str, Any]], settings: Mapping
) -> list[str]:
    """A Markdown table of ``rows`` by ``columns``."""
    head = [h.format(accuracy=settings["accuracy"]) for _, h in columns]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" + " ---: |" * (len(head) - 1)]
    for row in rows:
        lines.append("| " + " | ".join(_cell(k, row.get(k)) for k, _ in columns) + " |")
    return lines


def _cell(key: str, value: Any) -> str:
    if value is None:
        return "–"
    if key in ("within", "success"):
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
    baselines: str | Sequence[str] = "all",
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
    baselines : str or sequence of str
        The baselines to add (:data:`toolkit.verify.peers.BASELINES`: the PID and the peer
        controllers of :mod:`toolkit.sim.peers`; "all", the default, or "none"), with the first
        table's deadzone, pulse period and time budget.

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
    chosen = parse_baselines(baselines)
    pid = "pid" in chosen
    chosen = tuple(b for b in chosen if b != "pid")
    rows: list[dict[str, Any]] = []
    baselines: list[dict[str, Any]] = []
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
            peers=chosen if k == 0 else (),
            min_success=0.0,
        )
        run = v.runs["reference"]
        rows.append(
            {
                "controller": name,
                **_table_figures(table),
                **_episode_figures(run.figures, np.abs(run.final_errors), accuracy),
                **_like_for_like(
                    table_figures(run.errors, table.deadzone, table.max_pulses, table.pulse_period)
                ),
            }
        )
        if k == 0 and (v.pid is not None or v.peers):
            pid_duration = v.settings["pid_duration"]
            baselines = _baseline_rows(v, accuracy)
    rows += baselines
    settings = {
        "rig": rig if isinstance(rig, str) else getattr(rig, "name", str(rig)),
        "episodes": episodes,
        "seed": seed,
        "targets": targets,
        "accuracy": accuracy,
        "pid_duration": pid_duration,
        "peers": list(chosen),
    }
    return Comparison(tuple(rows), settings)


_NOT_A_TABLE = ("nodes", "deadzone_design", "deadzone_certified", "max_pulses", "pulse_period")


def _baseline_rows(v: Verification, accuracy: int) -> list[dict[str, Any]]:
    """The rows of the PID and the peers of ``v``, the first table's verification."""
    rows = []
    dz = v.table.deadzone
    if v.pid is not None:
        final = np.abs(v.pid.final_errors)
        like = controller_figures(None, final, v.pid.time_to_position, None, deadzone=dz)
        rows.append(
            {
                "controller": "PID",
                **dict.fromkeys(_NOT_A_TABLE, None),
                "pulses_mean": None,
                "pulses_max": None,
                **_final(v.pid.figures["final_error"], final, accuracy),
                **_times(v.pid.figures["time_to_position"]),
                **_like_for_like(like),
            }
        )
    for p in v.peers.values():
        final = np.abs(p.final_errors)
        rows.append(
            {
                "controller": p.name.upper() if p.name != "impulse" else "PID+impulse",
                **dict.fromkeys(_NOT_A_TABLE, None),
                "pulses_mean": None,
                "pulses_max": p.figures["pulses"]["max"],
                "final_mean": float(final.mean()) if final.size else None,
                "final_p95": p.figures["final_error"]["p95"],
                "final_max": p.figures["final_error"]["max"],
                "within": float(np.mean(final <= accuracy)) if final.size else None,
                **dict.fromkeys(("time_mean", "time_p95", "time_max"), None),
                **_like_for_like(p.figures),
            }
        )
    return rows


def _like_for_like(f: Mapping[str, Any]) -> dict[str, Any]:
    """The keys of :data:`LIKE_FOR_LIKE` from :func:`controller_figures`."""
    pulses = f["pulses"] or dict.fromkeys(("median", "p95", "max"))
    return {
        "success": f["success_rate"],
        "final_median": f["final_error"]["median"],
        "pulses_median": pulses["median"],
        "pulses_p95": pulses["p95"],
        **{f"settle_{k}": f["time_to_settle"][k] for k in ("median", "p95", "max")},
        "limit_cycles": f["limit_cycles"],
        "overshoots": f["overshoots"],
    }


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
