"""Shortest paths through the node graph: the node set of a design, solved exactly.

A node set is a path from the zero node to the sink of each direction's graph. The minimal set is
the shortest path (a dynamic programme over the DAG, :func:`shortest_path`); among minimal sets the
largest worst-case margin (lexicographic: node count, then the bottleneck max of the left-hand
side of (10), then its sum). Under a node budget, the smallest bottleneck with at most that many
nodes (:func:`bottleneck_by_count`). The smallest deadzone and alpha at which a path exists are
minimax paths. :func:`flow_path` is the same path as a min-cost flow in cvxpy: the cross-check of
the programme and the extension point for side constraints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolkit._checks import check_choice, check_fraction
from toolkit.condition import DEFAULT_RESERVE, design_alpha
from toolkit.design.graph import NodeGraph
from toolkit.errors import UsageError

__all__ = [
    "OBJECTIVES",
    "Chain",
    "aimed_alpha",
    "bottleneck_by_count",
    "flow_path",
    "shortest_path",
    "smallest_alpha",
    "smallest_deadzone",
]


OBJECTIVES = ("reserve", "fewest")
"""What a design's node set optimises: a reserve below alpha within a node budget (the largest
worst-case margin), or the fewest nodes (:func:`toolkit.design.design`)."""


def aimed_alpha(alpha: float, objective: str, reserve: float | None) -> tuple[float | None, float]:
    """The reserve of an objective and the alpha its design aims at.

    Parameters
    ----------
    alpha : float
        The promised convergence rate, already checked [-].
    objective : {"reserve", "fewest"}
        The design objective.
    reserve : float, optional
        Fraction of alpha kept free; of the ``reserve`` objective only (default
        :data:`toolkit.condition.DEFAULT_RESERVE`) [-].

    Returns
    -------
    (reserve, alpha) : (float or None, float)
        The reserve (None for ``fewest``) and ``(1 - reserve) alpha`` (alpha for ``fewest``).

    Raises
    ------
    UsageError
        An unknown objective, a reserve outside [0, 1), or a reserve given with ``fewest``.
    """
    if check_choice(objective, "objective", OBJECTIVES) == "fewest":
        if reserve is not None:
            raise UsageError("reserve belongs to the reserve objective, not to objective 'fewest'")
        return None, alpha
    res = (
        DEFAULT_RESERVE
        if reserve is None
        else check_fraction(reserve, "reserve", interval="[0, 1)")
    )
    return res, design_alpha(alpha, res)


@dataclass(frozen=True)
class Chain:
    """A node chain of one direction.

    Attributes
    ----------
    nodes : tuple of int
        Graph nodes from the first node after the zero node to the end node.
    edges : tuple of int
        Graph edges from the zero node to the sink.
    count : int
        Number of nodes (the zero node excluded).
    bottleneck : float
        Largest left-hand side of (10) along the path.
    total : float
        Sum of the edges' largest left-hand sides.
    """

    nodes: tuple[int, ...]
    edges: tuple[int, ...]
    count: int
    bottleneck: float
    total: float


def _layered(
    n_total: int, src: np.ndarray, dst: np.ndarray, cost: np.ndarray, mode: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fewest edges from node 0, then the best ``max`` or ``sum`` of costs, per node.

    Exact by prefix optimality: a path with the fewest edges only passes through prefixes with
    the fewest edges, and among those the best value extends best. Ties go to the lowest edge.
    Returns (layer, value, predecessor edge).
    """
    layer = np.full(n_total, -1, dtype=np.int64)
    value = np.full(n_total, np.inf)
    pred = np.full(n_total, -1, dtype=np.int64)
    layer[0] = 0
    value[0] = 0.0
    frontier = np.zeros(n_total, dtype=bool)
    frontier[0] = True
    level = 0
    eidx = np.arange(src.size)
    while frontier.any():
        level += 1
        sel = frontier[src] & (layer[dst] < 0)
        if not sel.any():
            break
        s, t, c, ei = src[sel], dst[sel], cost[sel], eidx[sel]
        v = np.maximum(value[s], c) if mode == "max" else value[s] + c
        o = np.lexsort((ei, v, t))
        ts = t[o]
        first = np.concatenate([[True], ts[1:] != ts[:-1]])
        ch = o[first]
        layer[t[ch]] = level
        value[t[ch]] = v[ch]
        pred[t[ch]] = ei[ch]
        frontier[:] = False
        frontier[t[ch]] = True
    return layer, value, pred


def _trace(graph: NodeGraph, pred: np.ndarray) -> tuple[tuple[int, ...], tuple[int, ...]]:
    edges = []
    node = graph.sink
    while node != 0:
        e = int(pred[node])
        edges.append(e)
        node = int(graph.src[e])
    edges.reverse()
    nodes = tuple(int(graph.dst[e]) for e in edges[:-1])
    return nodes, tuple(edges)


def shortest_path(
    graph: NodeGraph,
    deadzone: int,
    *,
    alpha: float | None = None,
    tie_break: str = "margin",
    threshold: float | None = None,
) -> Chain | None:
    """The minimal node chain of one direction at a deadzone (exact dynamic programme).

    Parameters
    ----------
    graph : NodeGraph
        The direction's segments.
    deadzone : int
        No check for |d| <= deadzone [counts].
    alpha : float, optional
        Convergence rate (the graph's by default).
    tie_break : {"margin", "none"}
        ``margin``: among minimal chains the smallest bottleneck, then the smallest sum of edge
        maxima; ``none``: the first minimal chain (lowest edges).
    threshold : float, optional
        Use only segments whose largest left-hand side of (10) is at most this; then the fewest
        nodes and the smallest sum (see :func:`bottleneck_by_count` for node budgets).

    Returns
    -------
    Chain or None
        None when no chain of valid segments reaches the range.
    """
    alpha = graph.alpha if alpha is None else alpha
    w = graph.weights(deadzone)
    valid = w < alpha
    if threshold is not None:
        valid &= w <= threshold
    src, dst = graph.src[valid], graph.dst[valid]
    ids = np.flatnonzero(valid)
    n_total = graph.size + 1
    if tie_break == "none":
        layer, _, pred = _layered(n_total, src, dst, np.zeros(src.size), "max")
    elif threshold is not None:
        layer, _, pred = _layered(n_total, src, dst, w[valid], "sum")
    else:
        layer, value, pred = _layered(n_total, src, dst, w[valid], "max")
        if layer[graph.sink] < 0:
            return None
        b = value[graph.sink]
        keep = w[valid] <= b
        layer2, _, pred2 = _layered(n_total, src[keep], dst[keep], w[valid][keep], "sum")
        if layer2[graph.sink] != layer[graph.sink]:  # pragma: no cover - proof in docstring
            raise RuntimeError("lexicographic programme lost the minimal count")
        ids = ids[keep]
        layer, pred = layer2, pred2
    if layer[graph.sink] < 0:
        return None
    pred = np.where(pred >= 0, ids[np.maximum(pred, 0)], -1)
    nodes, edges = _trace(graph, pred)
    we = w[list(edges)]
    return Chain(nodes, edges, len(nodes), float(we.max()), float(we.sum()))


def bottleneck_by_count(
    graph: NodeGraph, deadzone: int, max_count: int, *, alpha: float | None = None
) -> np.ndarray:
    """Smallest bottleneck of (10) over chains with at most c nodes, for c = 0..max_count.

    A dynamic programme over (edges used, node): chains of exactly k edges end at the sink with
    k − 1 nodes; the running minimum over k gives "at most". Infinite where no chain exists.

    Parameters
    ----------
    graph : NodeGraph
        The direction's segments.
    deadzone : int
        No check for |d| <= deadzone [counts].
    max_count : int
        Largest node budget c of one direction, the zero node excluded [-].
    alpha : float, optional
        Convergence rate; only segments valid at it are used (the graph's by default) [-].

    Returns
    -------
    ndarray
        Of length ``max_count + 1``: at index c the smallest bottleneck (largest left-hand
        side of (10) along the chain) over chains with at most c nodes; inf where there is none.
    """
    alpha = graph.alpha if alpha is None else alpha
    w = graph.weights(deadzone)
    valid = w < alpha
    src, dst, wv = graph.src[valid], graph.dst[valid], w[valid]
    cur = np.full(graph.size + 1, np.inf)
    cur[0] = -np.inf
    out = np.full(max_count + 1, np.inf)
    for k in range(1, max_count + 2):
        nxt = np.full(graph.size + 1, np.inf)
        np.minimum.at(nxt, dst, np.maximum(cur[src], wv))
        out[k - 1] = nxt[graph.sink]
        cur = nxt
    return np.minimum.accumulate(out)


def _budget_split(graphs: dict[int, NodeGraph], deadzone: int, max_nodes: int) -> float | None:
    """Smallest worst-case bottleneck of both directions with at most ``max_nodes`` nodes."""
    budget = max_nodes - 1  # the zero node
    if budget < 2:
        return None
    b_pos = bottleneck_by_count(graphs[1], deadzone, budget - 1)
    b_neg = bottleneck_by_count(graphs[-1], deadzone, budget - 1)
    c = np.arange(1, budget)
    worst = np.maximum(b_pos[c], b_neg[budget - c])
    best = float(worst.min()) if worst.size else np.inf
    return best if math.isfinite(best) else None


def _minimax(graph: NodeGraph, cost: np.ndarray) -> float:
    """Smallest, over chains from the zero node to the sink, of the largest edge cost."""
    n_total = graph.size + 1
    best = np.full(n_total, np.inf)
    best[0] = -np.inf
    order = np.lexsort((graph.src, graph.dst))
    dst_sorted = graph.dst[order]
    bounds = np.searchsorted(dst_sorted, np.arange(n_total + 1))
    for v in range(1, n_total):
        e = order[bounds[v] : bounds[v + 1]]
        if e.size:
            best[v] = np.min(np.maximum(best[graph.src[e]], cost[e]))
    return float(best[graph.sink])


def smallest_deadzone(graph: NodeGraph) -> int | None:
    """Smallest deadzone at which a chain exists at the graph's alpha (None: none below range).

    Parameters
    ----------
    graph : NodeGraph
        The direction's segments.

    Returns
    -------
    int or None
        The deadzone Δo [counts], below the graph's range; None when no deadzone below the
        range gives a chain.
    """
    v = _minimax(graph, graph.required_deadzone().astype(np.float64))
    if not math.isfinite(v):
        return None
    dz = max(int(v), 0)
    return dz if dz < graph.range else None


def smallest_alpha(graph: NodeGraph, deadzone: int) -> float:
    """Infimum of the alphas at which a chain exists at a deadzone: any larger alpha serves.

    Parameters
    ----------
    graph : NodeGraph
        The direction's segments.
    deadzone : int
        No check for |d| <= deadzone [counts].

    Returns
    -------
    float
        The smallest, over chains to the sink, of the largest left-hand side of (10) along the
        chain [-]; inf when no chain exists at any alpha.
    """
    return _minimax(graph, graph.weights(deadzone))


def flow_path(
    graph: NodeGraph,
    deadzone: int,
    *,
    alpha: float | None = None,
    solver: str = "CLARABEL",
    integer: bool = False,
    threshold: float | None = None,
) -> tuple[float, np.ndarray] | None:
    """The same minimal chain as a min-cost flow in cvxpy (cross-check and extension point).

    One unit of flow from the zero node to the sink over the valid segments; each segment into a
    real node costs 1 (a node) plus ε times its largest left-hand side of (10), with ε small
    enough that the count dominates. The path polytope is integral, so the LP relaxation (Clarabel)
    has the shortest-path optimum; ``integer=True`` solves it as a MILP (HiGHS). Side constraints
    the dynamic programme cannot hold (a budget on distinct durations, a preference for short
    pulses) can be added to this model.

    Parameters
    ----------
    graph : NodeGraph
        The direction's segments.
    deadzone : int
        No check for |d| <= deadzone [counts].
    alpha : float, optional
        Convergence rate; only segments valid at it are used (the graph's by default) [-].
    solver : str
        The cvxpy solver; ``"CLARABEL"`` for the LP, a MILP solver such as ``"HIGHS"`` with
        ``integer=True``.
    integer : bool
        Boolean flow variables (a MILP) instead of the LP relaxation.
    threshold : float, optional
        Use only segments whose largest left-hand side is at most this (the bottleneck search).

    Returns
    -------
    (objective, flow) or None
        ``objective = count + ε·sum``, the flow per edge; None when infeasible.
    """
    import cvxpy as cp
    import scipy.sparse as sp

    alpha = graph.alpha if alpha is None else alpha
    w = graph.weights(deadzone)
    valid = w < alpha
    if threshold is not None:
        valid &= w <= threshold
    ids = np.flatnonzero(valid)
    n_total = graph.size + 1
    if ids.size == 0:
        return None
    eps = 1.0 / (graph.size + 2)
    cost = np.where(graph.dst[ids] == graph.sink, 0.0, 1.0) + eps * w[ids]
    rows = np.concatenate([graph.src[ids], graph.dst[ids]])
    cols = np.concatenate([np.arange(ids.size), np.arange(ids.size)])
    vals = np.concatenate([np.ones(ids.size), -np.ones(ids.size)])
    inc = sp.csr_matrix((vals, (rows, cols)), shape=(n_total, ids.size))
    b = np.zeros(n_total)
    b[0], b[graph.sink] = 1.0, -1.0
    x = cp.Variable(ids.size, boolean=integer)
    cons = [inc @ x == b, x >= 0, x <= 1]
    prob = cp.Problem(cp.Minimize(cost @ x), cons)
    prob.solve(solver=solver)
    if prob.status not in ("optimal", "optimal_inaccurate"):
        return None
    flow = np.zeros(graph.src.size)
    flow[ids] = np.asarray(x.value).ravel()
    return float(prob.value), flow
