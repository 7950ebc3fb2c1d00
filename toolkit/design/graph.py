"""The node graph: valid segments between candidate nodes, a DAG per direction weighted by (10).

Condition (10) for a desired displacement d depends only on the two nodes that bracket d. Candidate
nodes (every measured rectangular shape, and with fitted statistics amplitudes between them; the
zero pulse as a node of every duration) have the rounded centre of their pulse as displacement
(integer counts, as in the runtime). Per direction, sorted by |displacement|, a segment i -> k is
valid when (10) holds for every integer d it serves with deadzone < |d| <= range: the blends
strictly between the nodes and node k's own pulse at d_k. A terminal edge k -> sink checks node
k's pulse alone for d beyond it up to the range (the paper's μ_1 = μ_J = 1 outside the nodes).

Segments between nodes of different durations blend two rectangular pulses into a two-level pulse
that a rectangular campaign never measured: such a segment is an edge only with evidence, a
``general`` row of the response table that matches the emitted pulse for every d it serves.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from toolkit.condition import lhs_bounds
from toolkit.design.model import ResponseModel

__all__ = [
    "BLEND",
    "EDGE_KINDS",
    "PREDICTED",
    "RECT",
    "TERMINAL",
    "NodeGraph",
    "build_graph",
    "emitted_levels",
]

RECT, BLEND, TERMINAL, PREDICTED = 0, 1, 2, 3
"""Edge kinds: same-duration segment, measured cross-duration blend, terminal, predicted blend."""
EDGE_KINDS = ("rectangular", "measured blend", "terminal", "predicted blend")
"""The edge kinds in words, indexed by kind."""


def _interior(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integers a..b (inclusive) for each edge: (edge index per item, values, counts)."""
    counts = np.maximum(b - a + 1, 0)
    total = int(counts.sum())
    edge = np.repeat(np.arange(a.size), counts)
    starts = np.cumsum(counts) - counts
    values = np.arange(total) - np.repeat(starts, counts) + np.repeat(a, counts)
    return edge, values.astype(np.int64), counts


def emitted_levels(
    e: np.ndarray, d_left: np.ndarray, d_right: np.ndarray, q_left: np.ndarray, q_right: np.ndarray
) -> np.ndarray:
    """Torque level the runtime emits for error e between two node levels (eq. 13, float32).

    ``w = (float)(e − d_left)/(float)(d_right − d_left)``; ``q_left + w·(q_right − q_left)``,
    each operation rounded to float32, exactly as :func:`toolkit.controller.pulse`.

    Parameters
    ----------
    e : ndarray of int
        Error, the desired displacement d [counts].
    d_left, d_right : ndarray of int
        Displacements of the bracketing nodes, left the smaller [counts].
    q_left, q_right : ndarray
        Torque levels of the left and right nodes at one sample [N·m].

    Returns
    -------
    ndarray of float32
        The emitted torque level [N·m].
    """
    num = (np.asarray(e) - np.asarray(d_left)).astype(np.float32)
    den = (np.asarray(d_right) - np.asarray(d_left)).astype(np.float32)
    w = num / den
    ql = np.asarray(q_left, dtype=np.float32)
    qr = np.asarray(q_right, dtype=np.float32)
    return ql + w * (qr - ql)


@dataclass
class NodeGraph:
    """The segments of one direction: a DAG from the zero node to a sink, weighted by (10).

    Nodes are sorted by |displacement|, node 0 is the zero pulse and the sink is node ``size``.
    Each edge holds the left-hand side of (10) for every integer d it serves (``pair_*``, grouped
    by edge), so its weight at any deadzone is a masked maximum.

    Attributes
    ----------
    sign : int
        +1 for positive displacements, -1 for negative.
    alpha : float
        Convergence rate of condition (10) the edges are valid at, 0 < alpha < 1 [-].
    range : int
        Θ*, the largest |d| checked [counts].
    displacement : ndarray of int64
        Signed node displacements [counts].
    candidate : ndarray of int64
        Index into the model's candidates (-1 for the zero node).
    samples : ndarray of int64
        Pulse duration of each node in control samples [-] (0 for the zero node).
    amplitude : ndarray of float32
        Pulse amplitude of each node [N·m] (0 for the zero node).
    lower, upper : ndarray
        Displacement bounds of each node's own pulse [counts] (0 for the zero node).
    node_lhs : ndarray
        Left-hand side of (10) of each node's own pulse at its displacement.
    src, dst, kind : ndarray
        Edges (dst == size for terminal edges) and their kind (RECT, BLEND, TERMINAL, PREDICTED).
    pair_count : ndarray of int64
        Entries of each edge in ``pair_abs`` and ``pair_lhs``: the integer d strictly between
        its nodes, up to the range (for a terminal edge, beyond its node); 0 when there are
        none, as between nodes one count apart.
    pair_abs : ndarray of int64
        |d| of every entry, grouped by edge in edge order [counts].
    pair_lhs : ndarray
        Left-hand side of (10) of the pulse emitted at each entry's d (+inf where the response
        table does not know that pulse).
    blend_rows : dict of (int, int, int) to int
        (src, dst, |d|) -> index of the measured general pulse (``model.gen_row`` and the other
        ``gen_*`` arrays) that equals the blend emitted at d on a cross-duration segment.
    """

    sign: int
    alpha: float
    range: int
    displacement: np.ndarray
    candidate: np.ndarray
    samples: np.ndarray
    amplitude: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    node_lhs: np.ndarray
    src: np.ndarray
    dst: np.ndarray
    kind: np.ndarray
    pair_count: np.ndarray
    pair_abs: np.ndarray
    pair_lhs: np.ndarray
    blend_rows: dict[tuple[int, int, int], int] = field(default_factory=dict)

    @property
    def size(self) -> int:
        """Number of nodes (the zero node included, the sink excluded)."""
        return int(self.displacement.size)

    @property
    def sink(self) -> int:
        """Index of the sink node, ``size``: the end of every chain."""
        return self.size

    @property
    def pair_start(self) -> np.ndarray:
        """Offset of each edge's first entry in ``pair_abs`` and ``pair_lhs``."""
        return np.cumsum(self.pair_count) - self.pair_count

    def _reduce(self, values: np.ndarray, empty: float) -> np.ndarray:
        out = np.full(self.src.size, empty, dtype=np.float64)
        has = self.pair_count > 0
        if has.any():
            out[has] = np.maximum.reduceat(values, self.pair_start[has])
        return out

    def _node_term(self, deadzone: int) -> np.ndarray:
        d = np.abs(self.displacement)
        node_w = np.where((d > deadzone) & (d <= self.range), self.node_lhs, 0.0)
        return np.concatenate([node_w, [0.0]])[self.dst]

    def weights(self, deadzone: int) -> np.ndarray:
        """Largest left-hand side of (10) over each edge's d with |d| > deadzone (0 if none).

        The destination node's own pulse at its displacement counts too, when that is outside
        the deadzone and within the range.

        Parameters
        ----------
        deadzone : int
            Δo: no check for |d| <= deadzone [counts].

        Returns
        -------
        ndarray
            One weight per edge; the edge is valid at alpha where it is below alpha.
        """
        vals = np.where(self.pair_abs > deadzone, self.pair_lhs, 0.0)
        return np.maximum(self._reduce(vals, 0.0), self._node_term(deadzone))

    def required_deadzone(self) -> np.ndarray:
        """Smallest deadzone at which each edge is valid at alpha (-1: any)."""
        bad = np.where(self.pair_lhs >= self.alpha, self.pair_abs, -1).astype(np.float64)
        req = self._reduce(bad, -1.0)
        d = np.abs(self.displacement)
        node_req = np.where((self.node_lhs >= self.alpha) & (d <= self.range), d, -1)
        req = np.maximum(req, np.concatenate([node_req, [-1]])[self.dst])
        return req.astype(np.int64)

    def served(self) -> tuple[np.ndarray, np.ndarray]:
        """Interval of |d| each edge serves: (first, last), last capped at the range."""
        d = np.abs(np.concatenate([self.displacement, [self.range]]))
        first = d[self.src] + 1
        last = np.minimum(d[self.dst], self.range)
        return first, last


def build_graph(
    model: ResponseModel, sign: int, *, alpha: float, range: int, evidence: bool = True
) -> NodeGraph:
    """The node graph of one direction, with (10) evaluated for every served integer d.

    Parameters
    ----------
    model : ResponseModel
        Candidates and statistics.
    sign : {1, -1}
        Direction of the displacements.
    alpha : float
        Convergence rate of (10).
    range : int
        Largest |d| checked [counts].
    evidence : bool
        Add cross-duration segments backed by measured general pulses.
    """
    sel = np.flatnonzero(np.sign(model.cand_displacement) == sign)
    d_abs = np.abs(model.cand_displacement[sel])
    order = np.lexsort(
        (model.cand_amplitude[sel], model.cand_samples[sel], d_abs)
    )  # by |d|, then duration, then amplitude
    sel = sel[order]
    disp = np.concatenate([[0], model.cand_displacement[sel]]).astype(np.int64)
    cand = np.concatenate([[-1], sel]).astype(np.int64)
    samples = np.concatenate([[0], model.cand_samples[sel]]).astype(np.int64)
    amp = np.concatenate([[0.0], model.cand_amplitude[sel]]).astype(np.float32)
    lower = np.concatenate([[0.0], model.cand_lower[sel]])
    upper = np.concatenate([[0.0], model.cand_upper[sel]])
    size = disp.size
    absd = np.abs(disp)
    node_lhs = np.zeros(size)
    if size > 1:
        node_lhs[1:] = lhs_bounds(lower[1:], upper[1:], disp[1:])

    # rectangular segments: same duration, or from the zero node
    srcs = [np.zeros(size - 1, dtype=np.int64)]
    dsts = [np.arange(1, size, dtype=np.int64)]
    for n in np.unique(samples[1:]):
        idx = np.flatnonzero(samples == n)
        i, k = np.triu_indices(idx.size, 1)
        s, t = idx[i], idx[k]
        keep = (absd[s] < absd[t]) & (absd[s] < range)
        srcs.append(s[keep])
        dsts.append(t[keep])
    r_src = np.concatenate(srcs)
    r_dst = np.concatenate(dsts)
    o = np.lexsort((r_dst, r_src))
    r_src, r_dst = r_src[o], r_dst[o]
    r_abs, r_lhs, r_cnt = _rect_pairs(model, sign, disp, samples, amp, r_src, r_dst, range)[:3]

    # measured cross-duration blends, and cross-duration neighbours with nothing in between
    blend_rows: dict[tuple[int, int, int], int] = {}
    b_src = np.zeros(0, dtype=np.int64)
    b_dst = np.zeros(0, dtype=np.int64)
    b_abs = np.zeros(0, dtype=np.int64)
    b_lhs = np.zeros(0)
    b_cnt = np.zeros(0, dtype=np.int64)
    if evidence and model.gen_row.size:
        blend_rows = _match_blends(model, sign, disp, samples, amp, range)
        pairs = sorted({(i, k) for (i, k, _e) in blend_rows})
        if pairs:
            b_src = np.array([p[0] for p in pairs], dtype=np.int64)
            b_dst = np.array([p[1] for p in pairs], dtype=np.int64)
            first = absd[b_src] + 1
            last = np.minimum(absd[b_dst] - 1, range)
            edge, vals, b_cnt = _interior(first, last)
            lo = np.full(vals.size, np.nan)
            hi = np.full(vals.size, np.nan)
            for j in np.arange(vals.size):
                key = (int(b_src[edge[j]]), int(b_dst[edge[j]]), int(vals[j]))
                g = blend_rows.get(key)
                if g is not None:
                    lo[j] = model.gen_lower[g]
                    hi[j] = model.gen_upper[g]
            b_abs = vals
            b_lhs = lhs_bounds(lo, hi, sign * vals)
    adj_s, adj_t = [], []
    if size > 2:
        for v in np.unique(absd[1:]):
            here = np.flatnonzero(absd == v)
            nxt = np.flatnonzero(absd == v + 1)
            if nxt.size == 0 or v >= range:
                continue
            for s in here:
                for t in nxt:
                    if samples[s] != samples[t]:
                        adj_s.append(int(s))
                        adj_t.append(int(t))
    a_src = np.asarray(adj_s, dtype=np.int64)
    a_dst = np.asarray(adj_t, dtype=np.int64)

    # terminal edges: the end node's pulse alone up to the range
    t_src = np.arange(size, dtype=np.int64)
    t_dst = np.full(size, size, dtype=np.int64)
    edge, vals, t_cnt = _interior(absd + 1, np.full(size, range))
    t_abs = vals
    t_lhs = lhs_bounds(lower[edge], upper[edge], sign * vals)

    src = np.concatenate([r_src, b_src, a_src, t_src])
    dst = np.concatenate([r_dst, b_dst, a_dst, t_dst])
    kind = np.concatenate(
        [
            np.full(r_src.size, RECT),
            np.full(b_src.size, BLEND),
            np.full(a_src.size, BLEND),
            np.full(t_src.size, TERMINAL),
        ]
    ).astype(np.int8)
    count = np.concatenate([r_cnt, b_cnt, np.zeros(a_src.size, dtype=np.int64), t_cnt])
    return NodeGraph(
        sign=int(sign),
        alpha=float(alpha),
        range=int(range),
        displacement=disp,
        candidate=cand,
        samples=samples,
        amplitude=amp,
        lower=lower,
        upper=upper,
        node_lhs=node_lhs,
        src=src,
        dst=dst,
        kind=kind,
        pair_count=count.astype(np.int64),
        pair_abs=np.concatenate([r_abs, b_abs, t_abs]).astype(np.int64),
        pair_lhs=np.concatenate([r_lhs, b_lhs, t_lhs]),
        blend_rows=blend_rows,
    )


def _left_right(sign: int, src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Runtime bracket order: left has the smaller signed displacement."""
    return (src, dst) if sign > 0 else (dst, src)


def _rect_pairs(
    model: ResponseModel,
    sign: int,
    disp: np.ndarray,
    samples: np.ndarray,
    amp: np.ndarray,
    src: np.ndarray,
    dst: np.ndarray,
    range: int,
):
    """(|d|, LHS, counts, lower, upper, amplitude, shape) of the rectangular blends of edges."""
    absd = np.abs(disp)
    edge, vals, counts = _interior(absd[src] + 1, np.minimum(absd[dst] - 1, range))
    e = sign * vals
    left, right = _left_right(sign, src[edge], dst[edge])
    q = emitted_levels(e, disp[left], disp[right], amp[left], amp[right])
    n = samples[dst[edge]]
    lo = np.full(vals.size, np.nan)
    hi = np.full(vals.size, np.nan)
    shape = np.full(vals.size, -1, dtype=np.int64)
    for g in sorted(model.grids):  # a handful of durations: masks beat np.unique here
        m = n == g
        if m.any():
            lo[m], hi[m], shape[m] = model.rect_bounds(int(g), q[m])
    return vals, lhs_bounds(lo, hi, e), counts, lo, hi, q, shape


def _match_blends(
    model: ResponseModel,
    sign: int,
    disp: np.ndarray,
    samples: np.ndarray,
    amp: np.ndarray,
    range: int,
) -> dict[tuple[int, int, int], int]:
    """Measured general pulses equal to a cross-duration blend: (i, k, |e|) -> general index.

    For a row of levels (L1 for m samples, L2 up to M samples) and nodes of m and M samples, the
    weight w follows from L2 (w·A_R when the right node is longer, (1 − w)·A_L when the left one
    is); the nearest integer e is recomputed exactly in float32 and kept when both levels match
    within the tolerance.
    """
    tol = model.blend_tolerance
    absd = np.abs(disp)
    out: dict[tuple[int, int, int], tuple[float, int]] = {}
    groups = sorted(set(zip(model.gen_short.tolist(), model.gen_long.tolist(), strict=True)))
    for m, big in groups:
        rows = np.flatnonzero((model.gen_short == m) & (model.gen_long == big))
        a_nodes = np.flatnonzero(samples == m)
        b_nodes = np.flatnonzero(samples == big)
        a_nodes = a_nodes[a_nodes > 0]
        b_nodes = b_nodes[b_nodes > 0]
        if rows.size == 0 or a_nodes.size == 0 or b_nodes.size == 0:
            continue
        pa_, pb_ = np.meshgrid(a_nodes, b_nodes, indexing="ij")
        pa_, pb_ = pa_.ravel(), pb_.ravel()
        keep = absd[pa_] != absd[pb_]
        pa_, pb_ = pa_[keep], pb_[keep]
        near = np.where(absd[pa_] < absd[pb_], pa_, pb_)
        far = np.where(absd[pa_] < absd[pb_], pb_, pa_)
        keep = absd[near] < range
        near, far = near[keep], far[keep]
        left, right = _left_right(sign, near, far)
        right_long = samples[right] == big
        for r in rows:
            l1, l2 = model.gen_level1[r], model.gen_level2[r]
            with np.errstate(divide="ignore", invalid="ignore"):
                w = np.where(
                    right_long,
                    l2 / amp[right].astype(np.float64),
                    1.0 - l2 / amp[left].astype(np.float64),
                )
            ef = disp[left] + w * (disp[right] - disp[left])
            ok = np.isfinite(ef)
            e = np.where(ok, np.rint(np.where(ok, ef, 0.0)), 0).astype(np.int64)
            ok &= (e > disp[left]) & (e < disp[right])
            if not ok.any():
                continue
            idx = np.flatnonzero(ok)
            ee = e[idx]
            lv = emitted_levels(
                ee, disp[left[idx]], disp[right[idx]], amp[left[idx]], amp[right[idx]]
            )
            zl = np.where(right_long[idx], 0.0, amp[left[idx]]).astype(np.float32)
            zr = np.where(right_long[idx], amp[right[idx]], 0.0).astype(np.float32)
            tail = emitted_levels(ee, disp[left[idx]], disp[right[idx]], zl, zr)
            err = np.maximum(np.abs(lv - l1), np.abs(tail - l2))
            for j in np.flatnonzero(err <= tol):
                key = (int(near[idx[j]]), int(far[idx[j]]), int(abs(ee[j])))
                cand = (float(err[j]), int(r))
                if key not in out or cand < out[key]:
                    out[key] = cand
    return {k: v[1] for k, v in sorted(out.items())}
