"""The design: the node set that satisfies condition (10), its certificate and Corollary 2.1.

The paper (section 3) picks the interpolation nodes of the fuzzy-logic controller by hand and checks
the stability margin by eye (Fig. 7b). Here the node set is computed, and proved:

* **Condition (10).** For a desired displacement d the controller emits the weighted sum of the two
  bracketing nodes' pulses (eq. 13). With displacement bounds [lower, upper] of that emitted pulse
  and the midrange centre, the left-hand side of (10) is
  ``(scatter + |centre − d|)/|d| = max(upper − d, d − lower)/|d|`` (:mod:`toolkit.condition`);
  (10) holds where it is below α. The bounds of every pulse the runtime can emit come from the
  response table (:mod:`toolkit.design.model`).
* **The node graph** (:mod:`toolkit.design.graph`): valid segments between candidate nodes, per
  direction; blends across durations only on measured evidence, and :mod:`toolkit.design.blends`
  plans the ones worth measuring (``toolkit plan``).
* **The node set** (:mod:`toolkit.design.paths`): paths from the zero node to the sink, exact
  dynamic programmes. The promise is checked later on fresh data (:mod:`toolkit.certify`), and a
  node costs nearly nothing in any runtime, so the default objective (``reserve``) aims at that
  check: condition (10) at ``(1 - reserve) alpha`` (:func:`toolkit.condition.design_alpha`),
  the smallest deadzone at which that holds within a node budget, then the largest worst-case
  margin within the budget, then the fewest nodes; with a node at or beyond each end of the range
  where the candidates reach it (as the paper's Table 2 covers ±Θ* by its end nodes), so that no
  error in range is served by an end node's pulse alone. ``objective="fewest"`` is the minimal
  node set at alpha itself (lexicographic: node count, then the bottleneck max of the left-hand
  side, then its sum). Where none exists, :mod:`toolkit.design.diagnosis` says why.
* **Deadzone.** No pulse for ``|e| <= deadzone``; (10) is checked for ``|d| > deadzone``.
  ``deadzone="auto"`` is the smallest deadzone at which a design exists at the design alpha
  (a minimax path; under a node budget, a bisection).
* **Corollary 2.1.** ``max_pulses = Integer[(ln Δo − ln Θ*)/ln α] + 1`` (floor), with
  Δo = max(deadzone, 1): errors are integers, so |e| < 1 means e = 0.

The certificate of every design is checked again through the reference runtime before anything is
written (:func:`recheck`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import pandas as pd

from toolkit._checks import (
    check_alpha,
    check_choice,
    check_count,
    check_deadzone,
    check_positive,
)
from toolkit._stage import callable_as
from toolkit.condition import design_alpha, lhs_bounds, worst
from toolkit.controller import ControllerTable, TableDocument, float32_list
from toolkit.design.diagnosis import Diagnosis, diagnose
from toolkit.design.document import (
    PULSE_PERIOD_STEP,
    MarginPlot,
    controller_document,
    nodes_text,
    pulse_period_rule,
    recheck,
)
from toolkit.design.given import GivenTable, given_nodes
from toolkit.design.graph import BLEND, RECT, TERMINAL, NodeGraph, _rect_pairs, build_graph
from toolkit.design.model import BLEND_TOLERANCE, ResponseModel, response_model
from toolkit.design.paths import (
    OBJECTIVES,
    Chain,
    _budget_split,
    aimed_alpha,
    shortest_path,
    smallest_deadzone,
)
from toolkit.errors import InfeasibleDesign, UsageError

__all__ = [
    "DEFAULT_NODE_BUDGET",
    "OBJECTIVES",
    "PULSE_PERIOD_STEP",
    "TIE_BREAKS",
    "Design",
    "GivenTable",
    "design",
    "given_nodes",
    "nodes_text",
    "recheck",
]

DEFAULT_NODE_BUDGET = 32
"""Node budget of the ``reserve`` objective, the zero node included [-].

A bracket search over 32 nodes costs a few comparisons in every runtime; the budget bounds the
table, not the work.
"""
TIE_BREAKS = ("margin", "none")
"""Among minimal node sets: the largest worst-case margin, or the first found."""


_f32 = np.float32


def _certificate_from_graph(
    model: ResponseModel, graph: NodeGraph, path: Chain, deadzone: int
) -> dict[int, tuple[float, float, float, float | None, float, int | None]]:
    """For every |d| in 1..range: (lhs, lower, upper, amplitude, duration, shape index)."""
    out: dict[int, tuple] = {}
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
    return None if x is None or not math.isfinite(x) else float(x)


class Design(MarginPlot, TableDocument):
    """A certified controller design: the nodes, the certificate, the table.

    Attributes
    ----------
    table : ControllerTable
        The controller table (``controller.json``).
    nodes : pandas.DataFrame
        node, displacement [counts], amplitude [N·m], duration [s], samples, lower, upper,
        shape_id: like the paper's Table 2.
    certificate : pandas.DataFrame
        displacement d [counts], lhs (left-hand side of (10), NaN inside the deadzone), lower,
        upper [counts], emitted amplitude [N·m] (NaN for two-level blends), duration [s],
        evidence (shape id measured exactly as emitted).
    candidates : int
        Candidate nodes considered.
    segments : int
        Segments evaluated (both directions, terminal edges included).
    model : ResponseModel
        The response model the design was computed from.
    graphs : dict of int to NodeGraph
        The node graph of each direction, keyed by sign (+1, -1).
    paths : dict of int to Chain
        The chosen node chain of each direction, keyed by sign.
    """

    def __init__(
        self,
        table: ControllerTable,
        nodes: pd.DataFrame,
        certificate: pd.DataFrame,
        *,
        model: ResponseModel,
        graphs: dict[int, NodeGraph],
        paths: dict[int, Chain],
    ) -> None:
        self.table = table
        self.nodes = nodes
        self.certificate = certificate
        self.model = model
        self.graphs = graphs
        self.paths = paths
        self.candidates = model.n_candidates
        self.segments = int(sum(g.src.size for g in graphs.values()))

    alpha = property(lambda self: self.table.alpha, doc="Convergence rate α.")
    range = property(lambda self: self.table.range, doc="Θ* [counts].")
    deadzone = property(lambda self: self.table.deadzone, doc="Δo [counts].")
    max_pulses = property(lambda self: self.table.max_pulses, doc="n_o of Corollary 2.1.")
    statistics = property(lambda self: self.table.statistics, doc="Statistics used.")

    @property
    def worst(self) -> float:
        """Largest left-hand side of (10) outside the deadzone."""
        return float(np.nanmax(self.certificate["lhs"].to_numpy(dtype=np.float64)))

    def to_frame(self) -> pd.DataFrame:
        """The nodes like the paper's Table 2: node, displacement, amplitude, duration."""
        return self.nodes[["node", "displacement", "amplitude", "duration"]].copy()

    def table_text(self) -> str:
        """The nodes as text, like the paper's Table 2 (durations in ms)."""
        return nodes_text(self.nodes)

    @property
    def objective(self) -> dict[str, Any]:
        """What made the node set: name, reserve, design_alpha, max_nodes, ends."""
        return dict(self.table.certificate.get("objective") or {"name": "fewest"})

    def summary(self) -> str:
        """One paragraph: nodes, deadzone, max_pulses, margins, the objective."""
        o = self.objective
        if o["name"] == "reserve":
            how = (
                f"reserve objective: designed at alpha {o['design_alpha']:.4g} "
                f"(reserve {o['reserve']:g}) with at most {o['max_nodes']} nodes, "
                + (
                    "a node at each end of the range"
                    if o["ends"] == "nodes"
                    else "end nodes' pulses to the range"
                )
            )
        else:
            how = "fewest-nodes objective"
        return (
            f"{len(self.nodes)} nodes at alpha {self.alpha:g}, range {self.range}: deadzone "
            f"{self.deadzone} counts, max_pulses {self.max_pulses}, worst left-hand side of (10) "
            f"{self.worst:.4f} ({how}; {self.statistics} statistics, {self.candidates} "
            f"candidates, {self.segments} segments); pulse period {self.table.pulse_period:g} s"
        )

    def __repr__(self) -> str:
        return f"Design({self.summary()})"


def design(
    response: Any,
    *,
    alpha: float,
    range: int,
    deadzone: int | str = "auto",
    objective: str = "reserve",
    reserve: float | None = None,
    statistics: str = "inflated",
    durations: Sequence[float] | None = None,
    max_amplitude: float | None = None,
    amplitude_step: float | None = None,
    tie_break: str = "margin",
    pulse_period: float | None = None,
    sample_period: float | None = None,
    between: str = "linear",
    blend_tolerance: float = BLEND_TOLERANCE,
    max_nodes: int | None = None,
) -> Design:
    """The node set satisfying condition (10) with a reserve (or the fewest nodes), certified.

    Parameters
    ----------
    response : path, DataFrame or pyarrow Table
        The response table (``toolkit ingest`` output).
    alpha : float
        Convergence rate, 0 < alpha < 1 [-].
    range : int
        Θ*, the largest error the guarantee covers [counts].
    deadzone : int or "auto"
        Δo [counts], or the smallest at which a design exists.
    objective : {"reserve", "fewest"}
        ``reserve``: (10) at ``(1 - reserve) alpha``, the smallest deadzone at which that holds
        with at most ``max_nodes`` nodes, then the largest worst-case margin within the budget,
        then the fewest nodes, with a node at or beyond each end of the range where the
        candidates reach it. ``fewest``: the fewest nodes at alpha (``tie_break`` among them).
    reserve : float, optional
        Of the ``reserve`` objective: the fraction of alpha kept free on the design data,
        0 <= reserve < 1 (:data:`toolkit.condition.DEFAULT_RESERVE` by default) [-].
    statistics : {"inflated", "raw", "fitted"}
        Displacement bounds used in (10).
    durations : sequence of float, optional
        Node pulse durations allowed [s].
    max_amplitude : float, optional
        Largest node amplitude |A| [N·m].
    amplitude_step : float, optional
        With fitted statistics, candidate amplitudes on this step [N·m].
    tie_break : {"margin", "none"}
        Of the ``fewest`` objective: among minimal node sets the largest worst-case margin, or
        the first.
    pulse_period : float, optional
        Time between pulses [s]; by default the longest settling time rounded up to 0.01 s.
    sample_period : float, optional
        Control sample period [s]; by default from the response table.
    between : {"linear", "hull"}
        Bounds of rectangular pulses between measured amplitudes.
    blend_tolerance : float
        Per-sample tolerance matching blends to measured general pulses [N·m].
    max_nodes : int, optional
        A node budget (the zero node included) [-]: the largest worst-case margin of (10) with
        at most this many nodes, then the fewest nodes; with ``deadzone="auto"``, the smallest
        deadzone at which the budget suffices. :data:`DEFAULT_NODE_BUDGET` for the ``reserve``
        objective; none for ``fewest``.

    Returns
    -------
    Design

    Raises
    ------
    UsageError, DataError
        Bad options or data (exit code 2).
    InfeasibleDesign
        No node set at the design alpha and the deadzone; ``err.diagnosis`` says why (exit 1).
    """
    a = check_alpha(alpha)
    rng = check_count(range, "range", minimum=1)
    dz_req = check_deadzone(deadzone, rng)
    obj = check_choice(objective, "objective", OBJECTIVES)
    tie = check_choice(tie_break, "tie_break", TIE_BREAKS)
    pp = check_positive(pulse_period, "pulse_period", "s")
    res, a_design = aimed_alpha(a, obj, reserve)
    if obj == "reserve":
        max_nodes = DEFAULT_NODE_BUDGET if max_nodes is None else max_nodes
    budget = None if max_nodes is None else check_count(max_nodes, "max_nodes", minimum=3)
    model = response_model(
        response,
        range=rng,
        statistics=statistics,
        between=between,
        sample_period=sample_period,
        durations=durations,
        max_amplitude=max_amplitude,
        amplitude_step=amplitude_step,
        blend_tolerance=blend_tolerance,
    )
    graphs = {s: build_graph(model, s, alpha=a_design, range=rng) for s in (1, -1)}
    if dz_req is None:
        mins = [smallest_deadzone(graphs[s]) for s in (1, -1)]
        if any(m is None for m in mins):
            failing = [s for s, m in zip((1, -1), mins, strict=True) if m is None]
            raise _infeasible(model, graphs, rng - 1, a, res, failing)
        dz = max(m for m in mins if m is not None)
        if budget is not None and _budget_split(graphs, dz, budget) is None:
            lo, hi = dz + 1, rng - 1  # feasibility grows with the deadzone: bisect
            if lo > hi or _budget_split(graphs, hi, budget) is None:
                raise _over_budget(graphs, dz, budget, tie)
            while lo < hi:
                mid = (lo + hi) // 2
                if _budget_split(graphs, mid, budget) is None:
                    lo = mid + 1
                else:
                    hi = mid
            dz = lo
    else:
        dz = dz_req
    ends = "terminal"
    if obj == "reserve":
        covered = {s: _ends_covered(graphs[s]) for s in (1, -1)}
        if all(c is not None for c in covered.values()):
            if _budget_split(covered, dz, budget) is not None:  # type: ignore[arg-type]
                graphs, ends = covered, "nodes"  # type: ignore[assignment]
    if budget is not None:
        target = _budget_split(graphs, dz, budget)
        if target is None:
            if all(shortest_path(graphs[s], dz) is not None for s in (1, -1)):
                raise _over_budget(graphs, dz, budget, tie)
            paths = {s: shortest_path(graphs[s], dz) for s in (1, -1)}
        else:
            paths = {s: shortest_path(graphs[s], dz, threshold=target) for s in (1, -1)}
    else:
        paths = {s: shortest_path(graphs[s], dz, tie_break=tie) for s in (1, -1)}
    failing = [s for s in (1, -1) if paths[s] is None]
    if failing:
        raise _infeasible(model, graphs, dz, a, res, failing)
    return _assemble(
        model,
        graphs,
        paths,  # type: ignore[arg-type]
        alpha=a,
        range=rng,
        deadzone=dz,
        pulse_period=pp,
        objective={
            "name": obj,
            "reserve": res,
            "design_alpha": a_design,
            "max_nodes": budget,
            "ends": ends,
        },
        options={
            "alpha": a,
            "range": rng,
            "deadzone": "auto" if dz_req is None else dz_req,
            "objective": obj,
            "reserve": res,
            "statistics": model.statistics,
            "between": model.between,
            "durations": None if durations is None else [float(t) for t in durations],
            "max_amplitude": model.max_amplitude,
            "amplitude_step": model.amplitude_step,
            "tie_break": tie,
            "pulse_period": pp,
            "sample_period": None if sample_period is None else float(sample_period),
            "blend_tolerance": model.blend_tolerance,
            "max_nodes": budget,
        },
    )


def _ends_covered(graph: NodeGraph) -> NodeGraph | None:
    """The graph without the terminal edges of nodes inside the range (None: no node reaches it).

    A chain through it ends at a node at or beyond the range, so every error in range is served
    between two nodes (or by a node's own pulse at its displacement), as the paper's Table 2
    covers ±Θ* by its end nodes, and none by an end node's pulse alone far from its centre.
    """
    reach = np.abs(graph.displacement) >= graph.range
    if not reach[1:].any():
        return None
    keep = (graph.kind != TERMINAL) | reach[graph.src]
    if keep.all():
        return graph
    entry = np.repeat(keep, graph.pair_count)
    return replace(
        graph,
        src=graph.src[keep],
        dst=graph.dst[keep],
        kind=graph.kind[keep],
        pair_count=graph.pair_count[keep],
        pair_abs=graph.pair_abs[entry],
        pair_lhs=graph.pair_lhs[entry],
    )


def _infeasible(
    model: ResponseModel,
    graphs: dict[int, NodeGraph],
    deadzone: int,
    alpha: float,
    reserve: float | None,
    failing: list[int],
) -> InfeasibleDesign:
    """No node set: the diagnosis at the design alpha, and how to design without a reserve."""
    a_design = alpha if reserve is None else design_alpha(alpha, reserve)
    diag = diagnose(model, graphs, deadzone, a_design, failing)
    text = diag.text()
    if reserve:
        text += (
            f" (designed at alpha {a_design:g}: alpha {alpha:g} less the reserve {reserve:g}; "
            "a smaller --reserve, or --objective fewest, designs closer to alpha)"
        )
    err = InfeasibleDesign(text)
    err.diagnosis = diag  # type: ignore[attr-defined]
    return err


def _over_budget(
    graphs: dict[int, NodeGraph], deadzone: int, budget: int, tie: str
) -> InfeasibleDesign:
    """The error for a node budget below the fewest nodes a design needs."""
    chains = [shortest_path(graphs[s], deadzone, tie_break=tie) for s in (1, -1)]
    fewest = 1 + sum(c.count for c in chains if c is not None)
    alpha = graphs[1].alpha
    text = (
        f"no node set of at most {budget} nodes satisfies condition (10) at alpha {alpha:g} "
        f"with deadzone {deadzone}: the fewest is {fewest}"
    )
    err = InfeasibleDesign(text)
    err.diagnosis = Diagnosis(  # type: ignore[attr-defined]
        alpha, deadzone, [], {}, None, [f"a node budget of {fewest} or more"]
    )
    return err


def _assemble(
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
    period = model.period
    chain: list[tuple[NodeGraph, int]] = [(graphs[-1], n) for n in reversed(paths[-1].nodes)]
    chain.append((graphs[1], 0))
    chain.extend((graphs[1], n) for n in paths[1].nodes)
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
    cert: dict[int, tuple] = {}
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
    pp, rule = pulse_period_rule(model, pulse_period, general_rows)
    longest = max(int(g.samples[n]) for g, n in chain) * period
    if longest > pp + 1e-12:
        raise UsageError(
            f"the longest node pulse, {longest:g} s, does not fit in the pulse period {pp:g} s "
            "(the time between pulses): give a longer --pulse-period, or check the unit of the "
            "durations (--map duration=COLUMN:ms at ingest)"
        )
    certificate = {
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
        "objective": objective,
    }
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
    frame = pd.DataFrame(
        {
            "displacement": certificate["displacement"],
            "lhs": [np.nan if v is None else v for v in lhs],
            "lower": [np.nan if v is None else v for v in lo],
            "upper": [np.nan if v is None else v for v in hi],
            "amplitude": [np.nan if v is None else v for v in amps],
            "duration": [np.nan if v is None else v for v in durs],
            "evidence": ev,
        }
    )
    _verify(table, model, frame)
    return Design(
        table,
        pd.DataFrame(rows),
        frame,
        model=model,
        graphs=graphs,
        paths=paths,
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


callable_as(__name__, design)  # toolkit.design(...) is toolkit.design.design(...)
