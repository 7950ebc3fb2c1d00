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

Memory, bounded by design: the (segment, d) entries of (10), about segments x range / 3 of them,
are never held at once. They are evaluated in chunks of at most :data:`MAX_CHUNK_ELEMENTS`
entries and reduced per segment to what the paths need: the largest left-hand side, the smallest
deadzone at which the segment is valid, and the maxima of blocks of consecutive entries (at most
:data:`MAX_KEPT_ENTRIES` a graph; one entry a block while they fit, so that a weight at any
deadzone is a lookup, and beyond, the part of one block past the deadzone evaluated again).
Peak memory of a graph and its search: about 25 arrays of ``MAX_CHUNK_ELEMENTS`` elements of 8
bytes (50 MiB at 2**18), plus 8 x ``MAX_KEPT_ENTRIES`` bytes (32 MiB) and about 150 bytes a
segment (50 kept, the rest the search's temporaries); pairs of candidates are generated in
chunks of ``MAX_CHUNK_ELEMENTS`` too, and a graph of more than :data:`MAX_SEGMENTS` segments is
refused before they are made. Holding every entry made it O(segments x range): the response
of the first three rounds of a rough rig's campaign at a range of 1,500 counts (5,500
candidates, a million segments, 324 million entries) needed over 5 GiB for two of its arrays
alone; it takes 272 MiB now (tracemalloc), and the two rounds before it 117 MiB instead of
2.4 GiB.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from toolkit.condition import lhs_bounds
from toolkit.design.model import ResponseModel
from toolkit.errors import UsageError

__all__ = [
    "BLEND",
    "EDGE_KINDS",
    "MAX_CHUNK_ELEMENTS",
    "MAX_KEPT_ENTRIES",
    "MAX_SEGMENTS",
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

MAX_CHUNK_ELEMENTS = 2**18
"""Most (segment, d) entries of condition (10), or candidate pairs, evaluated at once [-].

A chunk's temporaries are about 25 arrays of this many elements of 8 bytes (50 MiB). The results
do not depend on it (the reductions are exact maxima), only the peak memory and the time do
(2**18 to 2**20 run alike; 2**22 was a third slower, its arrays out of cache).
"""

MAX_KEPT_ENTRIES = 2**22
"""Most block maxima of (10) one graph (or its predicted blends) keeps, 8 bytes each [-].

While a graph's entries are at most this many, every entry is its own block, so a weight at any
deadzone is a lookup; beyond, blocks of several consecutive entries of an edge, and a weight at a
deadzone inside an edge evaluates the part of one block beyond it again.
"""

MAX_SEGMENTS = 2**22
"""Most segments (edges) of one direction's node graph [-]: about 150 bytes each at the peak of
a search, 0.6 GiB here.

Segments are pairs of candidate nodes, so they grow with the square of the candidates of a
duration (and, for the blends ``toolkit plan`` predicts, of all candidates); past this many the
graph is refused before they are made, naming what would shrink it.
"""

_WEIGHT_CACHE = 4
"""Deadzones whose weights a graph keeps (the design asks for one a few times)."""


def _interior(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integers a..b (inclusive) for each edge: (edge index per item, values, counts)."""
    counts = np.maximum(b - a + 1, 0)
    total = int(counts.sum())
    edge = np.repeat(np.arange(a.size), counts)
    starts = np.cumsum(counts) - counts
    values = np.arange(total) - np.repeat(starts, counts) + np.repeat(a, counts)
    return edge, values.astype(np.int64), counts


def _pieces(
    a: np.ndarray, b: np.ndarray, cap: int
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The integer intervals [a_i, b_i] (none empty), in order, in pieces of at most ``cap``
    integers in all: (interval index, first, last) of each piece's sub-intervals."""
    counts = b - a + 1
    ends = np.cumsum(counts)
    total = int(ends[-1]) if ends.size else 0
    start = 0
    while start < total:
        stop = min(start + cap, total)
        e0 = int(np.searchsorted(ends, start, side="right"))
        e1 = int(np.searchsorted(ends, stop - 1, side="right"))
        idx = np.arange(e0, e1 + 1)
        lo = a[e0 : e1 + 1].copy()
        hi = b[e0 : e1 + 1].copy()
        lo[0] += start - (ends[e0] - counts[e0])
        hi[-1] = a[e1] + (stop - (ends[e1] - counts[e1])) - 1
        yield idx, lo, hi
        start = stop


def _upper_pairs(m: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """The pairs (i, k) with 0 <= i < k < m in row-major order (as ``np.triu_indices(m, 1)``), in
    runs of whole rows of at most MAX_CHUNK_ELEMENTS pairs (at least one row)."""
    cap = MAX_CHUNK_ELEMENTS
    lengths = np.arange(m - 1, 0, -1, dtype=np.int64)  # pairs of row i: m - 1 - i
    ends = np.cumsum(lengths)
    row = 0
    while row < m - 1:
        done = int(ends[row - 1]) if row else 0
        stop = max(int(np.searchsorted(ends, done + cap, side="right")), row + 1)
        i, k, _ = _interior(np.arange(row, stop) + 1, np.full(stop - row, m - 1))
        yield i + row, k
        row = stop


def _check_segments(count: int, sign: int, what: str) -> None:
    """Refuse a graph of more than MAX_SEGMENTS segments, before more are made."""
    if count <= MAX_SEGMENTS:
        return
    word = "positive" if sign > 0 else "negative"
    raise UsageError(
        f"the node graph of the {word} direction would have more than {count} segments "
        f"({what}), beyond the {MAX_SEGMENTS} it may have (MAX_SEGMENTS: segments are pairs of "
        "candidate nodes and grow with their square); fewer candidates would fit: fewer "
        "durations (--durations), a smaller --max-amplitude, a coarser --amplitude-step, or a "
        "response table of fewer pulse shapes"
    )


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
    Each edge serves the integer d strictly between its nodes, up to the range (a terminal edge:
    beyond its node), its entries ``|d| = first .. first + pair_count - 1`` with ``first`` one
    above its source's |displacement|. The left-hand side of (10) at each entry is evaluated in
    chunks (:data:`MAX_CHUNK_ELEMENTS`) and kept per edge as its maximum, the smallest deadzone
    at which the edge is valid, and the maxima of blocks of ``pair_block`` consecutive entries
    (one entry per block while all the graph's entries fit in a chunk, so a weight at any
    deadzone is a lookup; more entries per block beyond, so that the blocks never exceed a chunk,
    and a weight at a deadzone inside an edge evaluates at most a block of its entries again).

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
        Entries of each edge: the integer d strictly between its nodes, up to the range (for a
        terminal edge, beyond its node); 0 when there are none, as between nodes one count
        apart.
    pair_max : ndarray
        Largest left-hand side of (10) of the pulses emitted at an edge's entries (+inf where
        the response table does not know one of them; 0 for an edge without entries).
    pair_required : ndarray of int64
        Largest |d| of an edge's entries where the left-hand side is at least ``alpha`` [counts]
        (-1: none).
    pair_block : ndarray of int64
        Entries per block of each edge [-].
    block_max : ndarray
        Largest left-hand side of each block, grouped by edge in edge order, ceil(pair_count /
        pair_block) blocks an edge.
    blend_rows : dict of (int, int, int) to int
        (src, dst, |d|) -> index of the measured general pulse (``model.gen_row`` and the other
        ``gen_*`` arrays) that equals the blend emitted at d on a cross-duration segment.
    model : ResponseModel or None
        The response model the entries are evaluated from.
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
    pair_max: np.ndarray
    pair_required: np.ndarray
    pair_block: np.ndarray
    block_max: np.ndarray
    blend_rows: dict[tuple[int, int, int], int] = field(default_factory=dict)
    model: ResponseModel | None = field(default=None, repr=False)
    _weights: dict[int, np.ndarray] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    @property
    def size(self) -> int:
        """Number of nodes (the zero node included, the sink excluded)."""
        return int(self.displacement.size)

    @property
    def sink(self) -> int:
        """Index of the sink node, ``size``: the end of every chain."""
        return self.size

    @property
    def pair_first(self) -> np.ndarray:
        """|d| of each edge's first entry: one above its source's |displacement| [counts]."""
        return np.abs(self.displacement)[self.src] + 1

    @property
    def block_count(self) -> np.ndarray:
        """Blocks of each edge in ``block_max``."""
        return -(-self.pair_count // self.pair_block)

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
        dz = int(deadzone)
        cached = self._weights.get(dz)
        if cached is None:
            cached = np.maximum(self._entry_weights(dz), self._node_term(dz))
            if len(self._weights) >= _WEIGHT_CACHE:
                self._weights.pop(next(iter(self._weights)))
            self._weights[dz] = cached
        return cached.copy()

    def _entry_weights(self, dz: int) -> np.ndarray:
        """Largest left-hand side over each edge's entries with |d| > dz, 0 for the others.

        Edges whose entries all lie beyond dz take their maximum, those with all within it 0;
        those that straddle it (from nodes within dz) the maxima of their blocks beyond it and,
        evaluated again, the entries beyond it of the block it falls in.
        """
        first = self.pair_first
        count = self.pair_count
        w = np.where((count > 0) & (first > dz), self.pair_max, 0.0)
        cut = np.flatnonzero((count > 0) & (first <= dz) & (first + count - 1 > dz))
        if cut.size == 0:
            return w
        local = dz + 1 - first[cut]  # the first entry beyond dz, within the edge
        size = self.pair_block[cut]
        block = -(-local // size)  # the first block wholly beyond dz
        blocks = self.block_count[cut]
        part = np.zeros(cut.size)
        whole = np.flatnonzero(block < blocks)
        if whole.size:
            start = (np.cumsum(self.block_count) - self.block_count)[cut[whole]]
            bounds = np.column_stack([start + block[whole], start + blocks[whole]]).ravel()
            if bounds[-1] == self.block_max.size:  # the last run ends with the array
                bounds = bounds[:-1]
            part[whole] = np.maximum.reduceat(self.block_max, bounds)[::2]
        ends = np.minimum(block * size, count[cut])
        rest = np.flatnonzero(local < ends)
        if rest.size:
            lo = first[cut[rest]] + local[rest]
            hi = first[cut[rest]] + ends[rest] - 1
            top = _reduce_entries(self, cut[rest], lo, hi, None)[0]
            part[rest] = np.maximum(part[rest], top)
        w[cut] = np.maximum(part, 0.0)
        return w

    def required_deadzone(self) -> np.ndarray:
        """Smallest deadzone at which each edge is valid at alpha (-1: any)."""
        d = np.abs(self.displacement)
        node_req = np.where((self.node_lhs >= self.alpha) & (d <= self.range), d, -1)
        return np.maximum(self.pair_required, np.concatenate([node_req, [-1]])[self.dst])

    def served(self) -> tuple[np.ndarray, np.ndarray]:
        """Interval of |d| each edge serves: (first, last), last capped at the range."""
        d = np.abs(np.concatenate([self.displacement, [self.range]]))
        first = d[self.src] + 1
        last = np.minimum(d[self.dst], self.range)
        return first, last

    def entries(self, edge: int) -> tuple[np.ndarray, np.ndarray]:
        """The entries of one edge: |d| [counts] and the left-hand side of (10) at each.

        Parameters
        ----------
        edge : int
            Index of the edge.

        Returns
        -------
        (ndarray of int64, ndarray)
            ``|d|`` of the edge's entries and the left-hand side of (10) of the pulse emitted
            at each (+inf where the response table does not know it).
        """
        first = int(self.pair_first[edge])
        values = np.arange(first, first + int(self.pair_count[edge]), dtype=np.int64)
        if values.size == 0:
            return values, np.zeros(0)
        one = np.array([edge])
        lhs = _kind_lhs(self, int(self.kind[edge]), one, np.zeros(values.size, np.int64), values)
        return values, lhs

    def select(self, keep: np.ndarray) -> NodeGraph:
        """The same graph with only the edges where ``keep`` is True (weights kept too).

        Parameters
        ----------
        keep : ndarray of bool
            One flag per edge.

        Returns
        -------
        NodeGraph
        """
        edge_fields = ("src", "dst", "kind", "pair_count", "pair_max", "pair_required")
        out = NodeGraph(
            **{f: getattr(self, f) for f in _NODE_FIELDS},
            **{f: getattr(self, f)[keep] for f in edge_fields},
            pair_block=self.pair_block[keep],
            block_max=self.block_max[np.repeat(keep, self.block_count)],
        )
        out._weights = {dz: w[keep] for dz, w in self._weights.items()}
        return out

    def extended(self, src: np.ndarray, dst: np.ndarray, kind: np.ndarray | int) -> NodeGraph:
        """The graph plus edges, their entries evaluated in chunks.

        Parameters
        ----------
        src, dst : ndarray of int64
            The new edges' nodes, in the order they are appended (``dst`` the sink for a
            terminal edge).
        kind : ndarray of int8 or int
            Their kinds (RECT, BLEND, TERMINAL or PREDICTED), each kind's edges consecutive.

        Returns
        -------
        NodeGraph
        """
        kinds = np.broadcast_to(np.asarray(kind, dtype=np.int8), src.shape)
        reach = np.concatenate([np.abs(self.displacement), [self.range + 1]])  # the sink
        first = reach[src] + 1
        count = np.maximum(np.minimum(reach[dst] - 1, self.range) - first + 1, 0)
        size = max(1, -(-int(count.sum()) // MAX_KEPT_ENTRIES))  # entries per block
        blocks = -(-count // size)
        grown = NodeGraph(
            **{f: getattr(self, f) for f in _NODE_FIELDS},
            src=np.concatenate([self.src, src]).astype(np.int64),
            dst=np.concatenate([self.dst, dst]).astype(np.int64),
            kind=np.concatenate([self.kind, kinds]),
            pair_count=np.concatenate([self.pair_count, count]).astype(np.int64),
            pair_max=np.concatenate([self.pair_max, np.zeros(src.size)]),
            pair_required=np.concatenate(
                [self.pair_required, np.full(src.size, -1, dtype=np.int64)]
            ),
            pair_block=np.concatenate([self.pair_block, np.full(src.size, size, np.int64)]),
            block_max=np.concatenate([self.block_max, np.full(int(blocks.sum()), -np.inf)]),
        )
        has = np.flatnonzero(count > 0)
        if has.size:
            edges = self.src.size + has
            block_start = np.cumsum(grown.block_count) - grown.block_count
            last = first[has] + count[has] - 1
            top, req = _reduce_entries(grown, edges, first[has], last, grown.alpha, block_start)
            grown.pair_max[edges] = top
            grown.pair_required[edges] = req
        return grown


_NODE_FIELDS = (
    "sign",
    "alpha",
    "range",
    "displacement",
    "candidate",
    "samples",
    "amplitude",
    "lower",
    "upper",
    "node_lhs",
    "blend_rows",
    "model",
)
"""The fields of a graph that do not change with its edges."""


def _kind_lhs(
    graph: NodeGraph, kind: int, edges: np.ndarray, which: np.ndarray, values: np.ndarray
) -> np.ndarray:
    """Left-hand side of (10) at entries of edges of one kind: entry j is |d| = ``values[j]`` of
    edge ``edges[which[j]]``."""
    s = graph.src[edges][which]
    t = graph.dst[edges][which]
    e = graph.sign * values
    if kind == TERMINAL:
        return lhs_bounds(graph.lower[s], graph.upper[s], e)
    if kind == BLEND:
        lo, hi = _blend_bounds(graph, s, t, values)
        return lhs_bounds(lo, hi, e)
    assert graph.model is not None
    args = (graph.model, graph.sign, graph.displacement, graph.samples, graph.amplitude, s, t)
    if kind == RECT:
        return _rect_bounds(*args, values)[0]
    return _predicted_lhs(*args, values)


def _reduce_entries(
    graph: NodeGraph,
    edges: np.ndarray,
    first: np.ndarray,
    last: np.ndarray,
    alpha: float | None,
    block_start: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per edge of ``edges`` (each with entries |d| = first..last, none empty): the largest
    left-hand side of (10) and, with ``alpha``, the largest |d| where it is at least alpha (-1:
    none), evaluated in chunks of at most MAX_CHUNK_ELEMENTS entries. With ``block_start`` (the
    first block of every edge of the graph), the edges' blocks in ``graph.block_max`` too."""
    top = np.full(edges.size, -np.inf)
    req = np.full(edges.size, -1, dtype=np.int64)
    kinds = graph.kind[edges]
    for kind in np.unique(kinds):
        of = np.flatnonzero(kinds == kind)
        for idx, lo, hi in _pieces(first[of], last[of], MAX_CHUNK_ELEMENTS):
            which, values, counts = _interior(lo, hi)
            at = of[idx]
            lhs = _kind_lhs(graph, int(kind), edges[at], which, values)
            heads = np.cumsum(counts) - counts
            top[at] = np.maximum(top[at], np.maximum.reduceat(lhs, heads))
            if alpha is not None:
                bad = np.where(lhs >= alpha, values, -1)
                req[at] = np.maximum(req[at], np.maximum.reduceat(bad, heads))
            if block_start is not None:
                _block_maxima(graph, edges[at], first[at], block_start, which, values, lhs)
    return top, req


def _block_maxima(
    graph: NodeGraph,
    edges: np.ndarray,
    first: np.ndarray,
    block_start: np.ndarray,
    which: np.ndarray,
    values: np.ndarray,
    lhs: np.ndarray,
) -> None:
    """Fold a chunk's entries (entry j: |d| ``values[j]`` of ``edges[which[j]]``, whose first
    entry is ``first[which[j]]``) into the maxima of their blocks in ``graph.block_max``."""
    size = graph.pair_block[edges]
    if (size == 1).all():  # one entry a block; consecutive edges: consecutive blocks
        start = int(block_start[edges[0]] + values[0] - first[0])
        graph.block_max[start : start + lhs.size] = lhs
        return
    block = block_start[edges][which] + (values - first[which]) // size[which]
    runs = np.flatnonzero(np.concatenate([[True], block[1:] != block[:-1]]))
    ids = block[runs]
    graph.block_max[ids] = np.maximum(graph.block_max[ids], np.maximum.reduceat(lhs, runs))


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

    Raises
    ------
    UsageError
        More than :data:`MAX_SEGMENTS` segments, before they are built.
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
    total = size - 1
    for n in np.unique(samples[1:]):
        idx = np.flatnonzero(samples == n)
        for i, k in _upper_pairs(idx.size):
            s, t = idx[i], idx[k]
            keep = (absd[s] < absd[t]) & (absd[s] < range)
            srcs.append(s[keep])
            dsts.append(t[keep])
            total += int(srcs[-1].size)
            _check_segments(total, sign, "same-duration segments")
    r_src = np.concatenate(srcs)
    r_dst = np.concatenate(dsts)
    del srcs, dsts
    o = np.lexsort((r_dst, r_src))
    r_src, r_dst = r_src[o], r_dst[o]

    # measured cross-duration blends, and cross-duration neighbours with nothing in between
    blend_rows: dict[tuple[int, int, int], int] = {}
    b_src = np.zeros(0, dtype=np.int64)
    b_dst = np.zeros(0, dtype=np.int64)
    if evidence and model.gen_row.size:
        blend_rows = _match_blends(model, sign, disp, samples, amp, range)
        pairs = sorted({(i, k) for (i, k, _e) in blend_rows})
        if pairs:
            b_src = np.array([p[0] for p in pairs], dtype=np.int64)
            b_dst = np.array([p[1] for p in pairs], dtype=np.int64)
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
    _check_segments(r_src.size + b_src.size + a_src.size + size, sign, "all segments")

    graph = NodeGraph(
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
        src=np.zeros(0, dtype=np.int64),
        dst=np.zeros(0, dtype=np.int64),
        kind=np.zeros(0, dtype=np.int8),
        pair_count=np.zeros(0, dtype=np.int64),
        pair_max=np.zeros(0),
        pair_required=np.zeros(0, dtype=np.int64),
        pair_block=np.zeros(0, dtype=np.int64),
        block_max=np.zeros(0),
        blend_rows=blend_rows,
        model=model,
    )
    # terminal edges: the end node's pulse alone up to the range
    t_src = np.arange(size, dtype=np.int64)
    t_dst = np.full(size, size, dtype=np.int64)
    kind = np.concatenate(
        [
            np.full(r_src.size, RECT),
            np.full(b_src.size + a_src.size, BLEND),  # neighbours one count apart: no d between
            np.full(size, TERMINAL),
        ]
    ).astype(np.int8)
    return graph.extended(
        np.concatenate([r_src, b_src, a_src, t_src]),
        np.concatenate([r_dst, b_dst, a_dst, t_dst]),
        kind,
    )


def _left_right(sign: int, src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Runtime bracket order: left has the smaller signed displacement."""
    return (src, dst) if sign > 0 else (dst, src)


def _rect_bounds(
    model: ResponseModel,
    sign: int,
    disp: np.ndarray,
    samples: np.ndarray,
    amp: np.ndarray,
    s: np.ndarray,
    t: np.ndarray,
    vals: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(LHS, lower, upper, amplitude, shape) of the rectangular blend emitted at each entry: |d|
    ``vals[j]`` between nodes ``s[j]`` and ``t[j]`` of the same duration (or the zero node)."""
    e = sign * vals
    left, right = _left_right(sign, s, t)
    q = emitted_levels(e, disp[left], disp[right], amp[left], amp[right])
    n = samples[t]
    lo = np.full(vals.size, np.nan)
    hi = np.full(vals.size, np.nan)
    shape = np.full(vals.size, -1, dtype=np.int64)
    for g in sorted(model.grids):  # a handful of durations: masks beat np.unique here
        m = n == g
        if m.any():
            lo[m], hi[m], shape[m] = model.rect_bounds(int(g), q[m])
    return lhs_bounds(lo, hi, e), lo, hi, q, shape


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
    lhs, lo, hi, q, shape = _rect_bounds(
        model, sign, disp, samples, amp, src[edge], dst[edge], vals
    )
    return vals, lhs, counts, lo, hi, q, shape


def _predicted_lhs(
    model: ResponseModel,
    sign: int,
    disp: np.ndarray,
    samples: np.ndarray,
    amp: np.ndarray,
    s: np.ndarray,
    t: np.ndarray,
    vals: np.ndarray,
) -> np.ndarray:
    """Left-hand side of (10) of the predicted two-level blend at each entry (|d| ``vals[j]``
    between nodes ``s[j]`` and ``t[j]`` of different durations): the bounds of the farther of
    its first level alone and the rectangle of the longer duration with the same impulse
    (:func:`toolkit.design.blends.predict_blends`)."""
    e = sign * vals
    left, right = _left_right(sign, s, t)
    right_long = samples[right] > samples[left]
    short = np.minimum(samples[left], samples[right])
    long_ = np.maximum(samples[left], samples[right])
    level1 = emitted_levels(e, disp[left], disp[right], amp[left], amp[right])
    zl = np.where(right_long, 0.0, amp[left]).astype(np.float32)
    zr = np.where(right_long, amp[right], 0.0).astype(np.float32)
    level2 = emitted_levels(e, disp[left], disp[right], zl, zr)
    equal = (short * level1.astype(np.float64) + (long_ - short) * level2) / long_
    lo = np.full(vals.size, np.nan)
    hi = np.full(vals.size, np.nan)
    lo1 = np.full(vals.size, np.nan)
    hi1 = np.full(vals.size, np.nan)
    for n in sorted(model.grids):  # a handful of durations: masks beat np.unique here
        m = long_ == n
        if m.any():
            lo[m], hi[m], _ = model.rect_bounds(int(n), equal[m])
        m = short == n
        if m.any():
            lo1[m], hi1[m], _ = model.rect_bounds(int(n), level1[m])
    first_farther = np.nan_to_num(np.abs(lo1 + hi1), nan=-1.0) > np.nan_to_num(
        np.abs(lo + hi), nan=-1.0
    )
    lo = np.where(first_farther, lo1, lo)
    hi = np.where(first_farther, hi1, hi)
    return lhs_bounds(lo, hi, e)


def _blend_bounds(
    graph: NodeGraph, s: np.ndarray, t: np.ndarray, vals: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the measured general pulse equal to the blend at each entry (NaN: none)."""
    lo = np.full(vals.size, np.nan)
    hi = np.full(vals.size, np.nan)
    model = graph.model
    if not graph.blend_rows or model is None:
        return lo, hi
    keys = np.array(list(graph.blend_rows), dtype=np.int64).reshape(-1, 3)
    rows = np.fromiter(graph.blend_rows.values(), dtype=np.int64, count=len(graph.blend_rows))
    span = graph.range + 1
    inside = keys[:, 2] <= graph.range  # a blend beyond the range is no entry of any edge
    keys, rows = keys[inside], rows[inside]
    if rows.size == 0:
        return lo, hi
    if graph.size * graph.size * span < 2**62:  # one int64 key: (src, dst, |d|), sorted
        code = (keys[:, 0] * graph.size + keys[:, 1]) * span + keys[:, 2]
        want = (s * graph.size + t) * span + vals
        at = np.minimum(np.searchsorted(code, want), code.size - 1)
        found = code[at] == want
        g = rows[at[found]]
    else:  # pragma: no cover - beyond any graph memory holds
        got = [
            graph.blend_rows.get((int(a), int(b), int(v)))
            for a, b, v in zip(s, t, vals, strict=True)
        ]
        found = np.array([r is not None for r in got], dtype=bool)
        g = np.array([r for r in got if r is not None], dtype=np.int64)
    lo[found] = model.gen_lower[g]
    hi[found] = model.gen_upper[g]
    return lo, hi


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
    within the tolerance. Node pairs are taken in chunks of at most MAX_CHUNK_ELEMENTS.
    """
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
        step = max(1, MAX_CHUNK_ELEMENTS // b_nodes.size)
        for a0 in np.arange(0, a_nodes.size, step):
            pa_ = np.repeat(a_nodes[a0 : a0 + step], b_nodes.size)
            pb_ = np.tile(b_nodes, min(step, a_nodes.size - a0))
            _match_pairs(model, sign, disp, samples, amp, range, absd, rows, big, pa_, pb_, out)
    return {k: v[1] for k, v in sorted(out.items())}


def _match_pairs(
    model: ResponseModel,
    sign: int,
    disp: np.ndarray,
    samples: np.ndarray,
    amp: np.ndarray,
    range: int,
    absd: np.ndarray,
    rows: np.ndarray,
    big: int,
    pa_: np.ndarray,
    pb_: np.ndarray,
    out: dict[tuple[int, int, int], tuple[float, int]],
) -> None:
    """The matches of general rows ``rows`` (of ``big`` samples) on node pairs (pa_, pb_), into
    ``out`` (the nearest row of each (i, k, |e|), ties to the lowest row)."""
    tol = model.blend_tolerance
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
        lv = emitted_levels(ee, disp[left[idx]], disp[right[idx]], amp[left[idx]], amp[right[idx]])
        zl = np.where(right_long[idx], 0.0, amp[left[idx]]).astype(np.float32)
        zr = np.where(right_long[idx], amp[right[idx]], 0.0).astype(np.float32)
        tail = emitted_levels(ee, disp[left[idx]], disp[right[idx]], zl, zr)
        err = np.maximum(np.abs(lv - l1), np.abs(tail - l2))
        for j in np.flatnonzero(err <= tol):
            key = (int(near[idx[j]]), int(far[idx[j]]), int(abs(ee[j])))
            cand = (float(err[j]), int(r))
            if key not in out or cand < out[key]:
                out[key] = cand
