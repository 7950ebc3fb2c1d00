"""The certificate of a chosen node set, and the certified design assembled from it.

:func:`certified_design` turns the node chains that :mod:`toolkit.design.paths` chose into a
:class:`toolkit.design.result.Design`, in the order of the method: the nodes (a pulse each, like
the paper's Table 2), the left-hand side of condition (10) for every error in range with the
bounds and the evidence of the pulse emitted for it, the pulse period, the controller document,
and a re-check of the whole certificate through the reference runtime before anything is written.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from toolkit.condition import lhs_bounds, worst
from toolkit.controller import ControllerTable, float32_list
from toolkit.design.document import controller_document, pulse_period_rule, recheck
from toolkit.design.graph import BLEND, RECT, TERMINAL, NodeGraph, _rect_pairs
from toolkit.design.model import ResponseModel
from toolkit.design.paths import Chain
from toolkit.design.result import Design
from toolkit.errors import UsageError

__all__ = ["certified_design"]

_f32 = np.float32

_Item = tuple[float, float, float, float | None, float, int | None]
"""For one |d|: (lhs, lower, upper, amplitude, duration, shape index) of the pulse emitted."""


def certified_design(
    model: ResponseModel,
    graphs: dict[int, NodeGraph],
    paths: dict[int, Chain],
    *,
    alpha: float,
    range: int,
    deadzone: int,
    pulse_period: float | None,
    objective: dict[str, Any],
    options: dict[str, Any],
) -> Design:
    """The design of the chosen node chains: nodes, certificate, controller table, re-checked.

    Parameters
    ----------
    model : ResponseModel
        The response model the graphs were built from.
    graphs : dict of int to NodeGraph
        The node graph of each direction, keyed by sign (+1, -1).
    paths : dict of int to Chain
        The chosen node chain of each direction, keyed by sign.
    alpha : float
        Convergence rate α of the certificate, 0 < alpha < 1 [-].
    range : int
        Θ*, the largest error the certificate covers [counts].
    deadzone : int
        Δo: no pulse for |e| <= deadzone [counts].
    pulse_period : float or None
        Time between pulses [s]; None derives it from the settling times.
    objective : dict
        What made the node set (name, reserve, design_alpha, max_nodes, ends), recorded in the
        certificate.
    options : dict
        The options of the design, recorded in the controller document.

    Returns
    -------
    Design

    Raises
    ------
    UsageError
        The longest node pulse does not fit in the pulse period, or no pulse period.
    RuntimeError
        The re-check through the runtime disagrees with the certificate.
    """
    chain = _node_chain(graphs, paths)
    nodes_doc, rows = _nodes(model, chain)
    certificate = _certificate(model, graphs, paths, alpha=alpha, range=range, deadzone=deadzone)
    certificate["objective"] = objective
    pp, rule = _pulse_period(model, graphs, paths, chain, pulse_period)
    doc = controller_document(
        model,
        alpha=alpha,
        range=range,
        deadzone=deadzone,
        pulse_period=pp,
        rule=rule,
        nodes=nodes_doc,
        certificate=certificate,
        options=options,
    )
    table = ControllerTable(doc)
    frame = _certificate_frame(certificate)
    _verify(table, model, frame)
    return Design(
        table,
        pd.DataFrame(rows),
        frame,
        model=model,
        graphs=graphs,
        paths=paths,
    )


def _node_chain(
    graphs: dict[int, NodeGraph], paths: dict[int, Chain]
) -> list[tuple[NodeGraph, int]]:
    """The nodes in order of displacement: the negative chain reversed, zero, the positive."""
    chain: list[tuple[NodeGraph, int]] = [(graphs[-1], n) for n in reversed(paths[-1].nodes)]
    chain.append((graphs[1], 0))
    chain.extend((graphs[1], n) for n in paths[1].nodes)
    return chain


def _nodes(
    model: ResponseModel, chain: list[tuple[NodeGraph, int]]
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Each node's pulse: its entry of the controller document and its row of the nodes table
    (like the paper's Table 2)."""
    period = model.period
    nodes_doc, rows = [], []
    for i, (g, n) in enumerate(chain):
        samples = int(g.samples[n])
        amp32 = _f32(g.amplitude[n])
        row = _node_shape(model, g, n)
        shape = model.shape_ids[row] if row is not None else None
        torque = float32_list(np.full(samples, amp32, dtype=np.float32))
        doc = {
            "displacement": int(g.displacement[n]),
            "amplitude": float(amp32),
            "duration": round(samples * period, 12),
            "torque": torque,
            "shape_id": shape,
            "lower": float(g.lower[n]),
            "upper": float(g.upper[n]),
        }
        nodes_doc.append(doc)
        rows.append(
            {
                "node": i + 1,
                "displacement": doc["displacement"],
                "amplitude": doc["amplitude"],
                "duration": doc["duration"],
                "samples": samples,
                "lower": doc["lower"],
                "upper": doc["upper"],
                "shape_id": shape,
            }
        )
    return nodes_doc, rows


def _certificate(
    model: ResponseModel,
    graphs: dict[int, NodeGraph],
    paths: dict[int, Chain],
    *,
    alpha: float,
    range: int,
    deadzone: int,
) -> dict[str, Any]:
    """The certificate document: for every d in -range..range the left-hand side of (10), the
    bounds, amplitude, duration and evidence of the pulse emitted (None inside the deadzone),
    and the worst d."""
    cert: dict[int, _Item] = {}
    for s in (1, -1):
        for v, item in _certificate_from_graph(model, graphs[s], paths[s], deadzone).items():
            cert[s * v] = item
    d_all = list(np.arange(-range, range + 1))
    lhs, lo, hi, amps, durs, ev = [], [], [], [], [], []
    for d in d_all:
        d = int(d)
        if abs(d) <= deadzone:
            lhs.append(None), lo.append(None), hi.append(None)
            amps.append(None), durs.append(None), ev.append(None)
            continue
        item = cert[d]
        lhs.append(float(item[0]))
        lo.append(float(item[1]))
        hi.append(float(item[2]))
        amps.append(_none_if_nan(item[3]))
        durs.append(round(float(item[4]), 12))
        ev.append(model.shape_ids[item[5]] if item[5] is not None else None)
    worst_lhs, worst_d = worst(lhs, d_all)
    return {
        "statistics": model.statistics,
        "between": model.between,
        "alpha": alpha,
        "deadzone": deadzone,
        "displacement": [int(d) for d in d_all],
        "lhs": lhs,
        "lower": lo,
        "upper": hi,
        "amplitude": amps,
        "duration": durs,
        "evidence": ev,
        "worst": worst_lhs,
        "worst_displacement": None if worst_d is None else int(worst_d),
    }


def _pulse_period(
    model: ResponseModel,
    graphs: dict[int, NodeGraph],
    paths: dict[int, Chain],
    chain: list[tuple[NodeGraph, int]],
    given: float | None,
) -> tuple[float, dict[str, Any]]:
    """The pulse period and its rule (the settling times of the pulses the design emits count),
    refused when the longest node pulse does not fit in it."""
    general_rows = sorted(
        {
            int(model.gen_row[r])
            for s in (1, -1)
            for e in paths[s].edges
            if graphs[s].kind[e] == BLEND
            for (i, k, _v), r in graphs[s].blend_rows.items()
            if (i, k) == (int(graphs[s].src[e]), int(graphs[s].dst[e]))
        }
    )
    longest = max(int(g.samples[n]) for g, n in chain) * model.period
    if given is not None:  # a node pulse longer than the period is said first
        _check_fits(longest, given)
    pp, rule = pulse_period_rule(model, given, general_rows)
    _check_fits(longest, pp)
    return pp, rule


def _check_fits(longest: float, pulse_period: float) -> None:
    """Refuse a node pulse of ``longest`` [s] longer than the pulse period [s]."""
    if longest > pulse_period + 1e-12:
        raise UsageError(
            f"the longest node pulse, {longest:g} s, does not fit in the pulse period "
            f"{pulse_period:g} s (the time between pulses): give a longer --pulse-period, or "
            "check the unit of the durations (--map duration=COLUMN:ms at ingest)"
        )


def _certificate_frame(certificate: dict[str, Any]) -> pd.DataFrame:
    """The certificate as a table, NaN where the document has None."""
    return pd.DataFrame(
        {
            "displacement": certificate["displacement"],
            "lhs": [np.nan if v is None else v for v in certificate["lhs"]],
            "lower": [np.nan if v is None else v for v in certificate["lower"]],
            "upper": [np.nan if v is None else v for v in certificate["upper"]],
            "amplitude": [np.nan if v is None else v for v in certificate["amplitude"]],
            "duration": [np.nan if v is None else v for v in certificate["duration"]],
            "evidence": certificate["evidence"],
        }
    )


def _verify(table: ControllerTable, model: ResponseModel, frame: pd.DataFrame) -> None:
    """Re-check the certificate against the data through the runtime, before anything is written."""
    again = recheck(table, model)
    a = frame["lhs"].to_numpy(dtype=np.float64)
    b = again["lhs"].to_numpy(dtype=np.float64)
    same = (np.isnan(a) & np.isnan(b)) | (np.abs(a - b) <= 1e-12 * np.maximum(1.0, np.abs(a)))
    if not same.all():
        d = int(frame["displacement"].to_numpy()[np.flatnonzero(~same)[0]])
        raise RuntimeError(
            f"certificate re-check failed at d = {d}: design {a[d + table.range]!r}, "
            f"runtime {b[d + table.range]!r}"
        )
    fails = np.flatnonzero(~np.isnan(b) & (b >= table.alpha))
    if fails.size:
        d = int(again["displacement"].to_numpy()[fails[0]])
        raise RuntimeError(f"certificate re-check: condition (10) fails at d = {d}")


def _certificate_from_graph(
    model: ResponseModel, graph: NodeGraph, path: Chain, deadzone: int
) -> dict[int, _Item]:
    """For every |d| in 1..range: (lhs, lower, upper, amplitude, duration, shape index)."""
    out: dict[int, _Item] = {}
    sign = graph.sign
    period = model.period
    for e in path.edges:
        s, t, k = int(graph.src[e]), int(graph.dst[e]), int(graph.kind[e])
        if k == TERMINAL:
            for v in range(abs(int(graph.displacement[s])) + 1, graph.range + 1):
                lo, hi = graph.lower[s], graph.upper[s]
                out[v] = (
                    float(lhs_bounds(lo, hi, sign * v)),
                    lo,
                    hi,
                    float(graph.amplitude[s]),
                    int(graph.samples[s]) * period,
                    _node_shape(model, graph, s),
                )
            continue
        if k == RECT:
            vals, lhs, _, lo, hi, q, shape = _rect_pairs(
                model,
                sign,
                graph.displacement,
                graph.samples,
                graph.amplitude,
                np.array([s]),
                np.array([t]),
                graph.range,
            )
            for j, v in enumerate(vals):
                out[int(v)] = (
                    float(lhs[j]),
                    float(lo[j]),
                    float(hi[j]),
                    float(q[j]),
                    int(graph.samples[t]) * period,
                    int(shape[j]) if shape[j] >= 0 else None,
                )
        elif k == BLEND:
            first = abs(int(graph.displacement[s])) + 1
            last = min(abs(int(graph.displacement[t])) - 1, graph.range)
            dur = max(int(graph.samples[s]), int(graph.samples[t])) * period
            for v in range(first, last + 1):
                r = graph.blend_rows.get((s, t, v))
                if r is None:  # only inside the deadzone: nothing is emitted there
                    if v > deadzone:  # pragma: no cover - the edge would be invalid
                        raise RuntimeError(f"blend without evidence at |d| = {v}")
                    continue
                lo, hi = float(model.gen_lower[r]), float(model.gen_upper[r])
                out[v] = (
                    float(lhs_bounds(lo, hi, sign * v)),
                    lo,
                    hi,
                    None,
                    dur,
                    int(model.gen_row[r]),
                )
        else:  # pragma: no cover - predicted edges never reach a design
            raise RuntimeError("a predicted blend cannot be certified")
        v = abs(int(graph.displacement[t]))
        if v <= graph.range:
            out[v] = (
                float(graph.node_lhs[t]),
                float(graph.lower[t]),
                float(graph.upper[t]),
                float(graph.amplitude[t]),
                int(graph.samples[t]) * period,
                _node_shape(model, graph, t),
            )
    return out


def _node_shape(model: ResponseModel, graph: NodeGraph, node: int) -> int | None:
    """Response row of a node's pulse, or None (zero pulse, interpolated amplitude)."""
    c = int(graph.candidate[node])
    if c < 0 or model.cand_shape[c] < 0:
        return None
    return int(model.cand_shape[c])


def _none_if_nan(x: float) -> float | None:
    """None for a missing or non-finite value, else the value as a float."""
    return None if x is None or not math.isfinite(x) else float(x)
