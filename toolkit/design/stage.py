"""The design stage: the node set of condition (10) from a response table, certified.

:func:`design` reads as the method: the options are checked and the design alpha chosen (alpha
less the reserve); the bounds of every pulse the runtime can emit are modelled from the response
table (:mod:`toolkit.design.model`) and the node graph of each direction built at that alpha
(:mod:`toolkit.design.graph`); the deadzone is the one asked for, or the smallest at which a
design exists (within the node budget); the reserve objective keeps a node at or beyond each end
of the range; the node chain of each direction is an exact dynamic programme
(:mod:`toolkit.design.paths`); and the chains are assembled into the certified design
(:mod:`toolkit.design.certificate`). Where no node set exists, the error carries the diagnosis
(:mod:`toolkit.design.diagnosis`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from toolkit._checks import (
    check_alpha,
    check_choice,
    check_count,
    check_deadzone,
    check_positive,
)
from toolkit.condition import design_alpha
from toolkit.controller import ControllerTable
from toolkit.design.certificate import certified_design
from toolkit.design.diagnosis import Diagnosis, diagnose
from toolkit.design.graph import TERMINAL, NodeGraph, build_graph
from toolkit.design.model import BLEND_TOLERANCE, ResponseModel, response_model
from toolkit.design.paths import (
    OBJECTIVES,
    Chain,
    _budget_split,
    aimed_alpha,
    shortest_path,
    smallest_deadzone,
)
from toolkit.design.result import Design
from toolkit.errors import FewRepeats, InfeasibleDesign

__all__ = ["DEFAULT_NODE_BUDGET", "TIE_BREAKS", "design"]

DEFAULT_NODE_BUDGET = 32
"""Node budget of the ``reserve`` objective, the zero node included [-].

A bracket search over 32 nodes costs a few comparisons in every runtime; the budget bounds the
table, not the work.
"""
TIE_BREAKS = ("margin", "none")
"""Among minimal node sets: the largest worst-case margin, or the first found."""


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
    exclude_nodes: Sequence[str] = (),
    max_nodes: int | None = None,
    allow_few_repeats: bool = False,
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
    exclude_nodes : sequence of str
        Shapes (``shape_id``) that may not be nodes; they stay evidence for the bounds of the
        pulses between measured amplitudes (the campaign leaves out the breakaway knee,
        :func:`toolkit.identification.knee_shapes`).
    max_nodes : int, optional
        A node budget (the zero node included) [-]: the largest worst-case margin of (10) with
        at most this many nodes, then the fewest nodes; with ``deadzone="auto"``, the smallest
        deadzone at which the budget suffices. :data:`DEFAULT_NODE_BUDGET` for the ``reserve``
        objective; none for ``fewest``.
    allow_few_repeats : bool
        Design even when the bounds of the shapes the table rests on (its nodes and measured
        blends) come from fewer experiments than their coverage and confidence need (the response
        metadata's ``bounds.min_pool``: pooled experiments for inflated bounds, repeats of the
        shape for raw extremes); the summary then says how many shapes fall short.

    Returns
    -------
    Design

    Raises
    ------
    UsageError, DataError
        Bad options or data (exit code 2).
    InfeasibleDesign
        No node set at the design alpha and the deadzone; ``err.diagnosis`` says why (exit 1).
    FewRepeats
        The bounds the table rests on come from too few experiments (without
        ``allow_few_repeats``): the message names the shapes and the repeats needed (exit 1).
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
        exclude_nodes=exclude_nodes,
    )
    graphs = {s: build_graph(model, s, alpha=a_design, range=rng) for s in (1, -1)}
    if dz_req is None:
        dz = _smallest_deadzone(model, graphs, rng, budget, tie, alpha=a, reserve=res)
    else:
        dz = dz_req
    graphs, ends = _with_end_nodes(graphs, obj, dz, budget)
    paths = _node_chains(model, graphs, dz, budget, tie, alpha=a, reserve=res)
    result = certified_design(
        model,
        graphs,
        paths,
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
            **({"exclude_nodes": model.exclude_nodes} if model.exclude_nodes else {}),
        },
    )
    result.few_repeats = few_repeats(model, result.table)
    if result.few_repeats and not allow_few_repeats:
        raise FewRepeats(_few_repeats_text(model, result.few_repeats))
    return result


def few_repeats(model: ResponseModel, table: ControllerTable) -> dict[str, int]:
    """The shapes the table rests on whose bounds come from too few experiments.

    The shapes are those of its nodes and of the pulses its certificate measured exactly
    (blends); each needs ``min_pool`` experiments (the response metadata: the smallest N with
    1 - coverage**N >= confidence): pooled ones for inflated or fitted bounds (the shapes the
    response lists under ``bounds.below_confidence``), repeats of the shape for raw extremes.

    Parameters
    ----------
    model : ResponseModel
        The design's response model.
    table : ControllerTable
        The designed table.

    Returns
    -------
    dict of str to int
        Shape -> the experiments its bounds rest on (pooled, or repeats) [-], in table order.
    """
    bounds = (model.data.metadata or {}).get("bounds") or {}
    need = int(bounds.get("min_pool") or 0)
    used = [n.get("shape_id") for n in table.to_dict()["nodes"]]
    used += list(table.certificate["evidence"])
    shapes = list(dict.fromkeys(s for s in used if s is not None))
    frame = model.data.table
    repeats = dict(zip(frame["shape_id"].astype(str), frame["n"].astype(int), strict=True))
    if table.statistics == "raw":
        return {s: repeats[s] for s in shapes if s in repeats and repeats[s] < need}
    short = bounds.get("below_confidence") or {}
    coverage = float(bounds.get("coverage", 0.9))
    pooled = {s: _pool_of(float(c), coverage) for s, c in short.items()}
    return {s: pooled[s] for s in shapes if s in pooled}


def _pool_of(confidence: float, coverage: float) -> int:
    """The pool size N whose pooled extreme reaches ``confidence``: 1 - coverage**N [-]."""
    if not 0.0 < confidence < 1.0:
        return 0
    return round(np.log1p(-confidence) / np.log(coverage))


def _few_repeats_text(model: ResponseModel, short: dict[str, int]) -> str:
    """The refusal of a design on too few repeats: the shapes, what they have, what they need."""
    bounds = (model.data.metadata or {}).get("bounds") or {}
    need = int(bounds.get("min_pool") or 0)
    cov, conf = float(bounds.get("coverage", 0.9)), float(bounds.get("confidence", 0.9))
    what = "repeats" if model.statistics == "raw" else "pooled experiments"
    shown = ", ".join(f"{s} ({n})" for s, n in list(short.items())[:8])
    more = f" and {len(short) - 8} more" if len(short) > 8 else ""
    return (
        f"the bounds of {len(short)} shape(s) the table rests on come from fewer {what} than "
        f"{cov:.0%}/{conf:.0%} bounds need ({need}): {shown}{more}; measure more repeats of them "
        "(toolkit simulate or your rig, then toolkit ingest), or design anyway with "
        "--allow-few-repeats (allow_few_repeats=True), which the summary then states"
    )


def _smallest_deadzone(
    model: ResponseModel,
    graphs: dict[int, NodeGraph],
    range: int,
    budget: int | None,
    tie: str,
    *,
    alpha: float,
    reserve: float | None,
) -> int:
    """``deadzone="auto"``: the smallest deadzone at which both directions have a node chain.

    A minimax path per direction; under a node budget, the smallest at which the budget
    suffices, by bisection (feasibility grows with the deadzone).
    """
    mins = [smallest_deadzone(graphs[s]) for s in (1, -1)]
    if any(m is None for m in mins):
        failing = [s for s, m in zip((1, -1), mins, strict=True) if m is None]
        raise _infeasible(model, graphs, range - 1, alpha, reserve, failing)
    dz = max(m for m in mins if m is not None)
    if budget is not None and _budget_split(graphs, dz, budget) is None:
        lo, hi = dz + 1, range - 1  # feasibility grows with the deadzone: bisect
        if lo > hi or _budget_split(graphs, hi, budget) is None:
            raise _over_budget(graphs, dz, budget, tie)
        while lo < hi:
            mid = (lo + hi) // 2
            if _budget_split(graphs, mid, budget) is None:
                lo = mid + 1
            else:
                hi = mid
        dz = lo
    return dz


def _with_end_nodes(
    graphs: dict[int, NodeGraph], objective: str, deadzone: int, budget: int | None
) -> tuple[dict[int, NodeGraph], str]:
    """The graphs the chains are chosen in, and how the ends of the range are served.

    The ``reserve`` objective keeps a node at or beyond each end of the range (``"nodes"``)
    where the candidates of both directions reach it and the node budget allows; otherwise an
    end node's pulse serves the errors beyond it (``"terminal"``).
    """
    if objective == "reserve":
        covered = {s: _ends_covered(graphs[s]) for s in (1, -1)}
        if all(c is not None for c in covered.values()):
            if _budget_split(covered, deadzone, budget) is not None:  # type: ignore[arg-type]
                return covered, "nodes"  # type: ignore[return-value]
    return graphs, "terminal"


def _node_chains(
    model: ResponseModel,
    graphs: dict[int, NodeGraph],
    deadzone: int,
    budget: int | None,
    tie: str,
    *,
    alpha: float,
    reserve: float | None,
) -> dict[int, Chain]:
    """The node chain of each direction, keyed by sign.

    Under a node budget, the largest worst-case margin the budget allows, then the fewest
    nodes; without one, the fewest nodes (``tie`` among them). Raises the diagnosis where a
    direction has no chain.
    """
    if budget is not None:
        target = _budget_split(graphs, deadzone, budget)
        if target is None:
            if all(shortest_path(graphs[s], deadzone) is not None for s in (1, -1)):
                raise _over_budget(graphs, deadzone, budget, tie)
            paths = {s: shortest_path(graphs[s], deadzone) for s in (1, -1)}
        else:
            paths = {s: shortest_path(graphs[s], deadzone, threshold=target) for s in (1, -1)}
    else:
        paths = {s: shortest_path(graphs[s], deadzone, tie_break=tie) for s in (1, -1)}
    failing = [s for s in (1, -1) if paths[s] is None]
    if failing:
        raise _infeasible(model, graphs, deadzone, alpha, reserve, failing)
    return paths  # type: ignore[return-value]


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
    return graph.select(keep)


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
