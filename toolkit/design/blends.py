"""The blends worth measuring: two-level pulses that would allow fewer nodes or a smaller deadzone.

``toolkit plan response.parquet --alpha ... --out plan.parquet`` (:func:`plan_blends`): the
two-level pulses of the cross-duration segments that would allow fewer nodes or a smaller
deadzone, if their measured displacements bear out the prediction. Until measured, a blend is
predicted from two rectangles it moves at least as far as: its first level alone, and the
rectangle of the longer duration with the same impulse (:func:`predict_blends`); predictions only
choose what to measure, the design accepts a blend on measured evidence alone.

Memory: the predicted segments pair every two candidates of different durations, and their
(segment, d) entries are those of a graph (:mod:`toolkit.design.graph`): the pairs generated and
the entries evaluated in chunks of ``MAX_CHUNK_ELEMENTS``, at most ``MAX_KEPT_ENTRIES`` block
maxima kept, about 150 bytes a segment, more than ``MAX_SEGMENTS`` refused before they are made.
Held at once, 16 bytes each and more beside, they made the plan O(entries): the toy rig's
15 million took 390 MiB (160 MiB now), on a ten times finer encoder at a range of 1,280
counts its 42 million 1.0 GiB (190 MiB now).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from toolkit._checks import check_alpha, check_count, check_deadzone
from toolkit._version import __version__
from toolkit.controller import strip_trailing_zeros
from toolkit.design.graph import (
    PREDICTED,
    NodeGraph,
    _check_segments,
    _upper_pairs,
    build_graph,
    emitted_levels,
)
from toolkit.design.model import BLEND_TOLERANCE, ResponseModel, response_model
from toolkit.design.paths import _layered, _trace, aimed_alpha, smallest_deadzone
from toolkit.plans import Plan, PulseSet, plan_frame
from toolkit.schemas import PLAN_VERSION

__all__ = ["plan_blends", "predict_blends"]


def predict_blends(model: ResponseModel, sign: int, graph: NodeGraph) -> NodeGraph:
    """The graph plus every cross-duration segment, its blends' bounds predicted.

    A two-level blend (level L1 for m samples, then L2 up to M samples) moves at least like each
    of two rectangles, if displacement grows with same-signed torque: its first level alone (m
    samples at L1), and the rectangle of the longer duration M with the same impulse, amplitude
    (m·L1 + (M − m)·L2)/M. The prediction takes the bounds of whichever of the two moves farther
    (its bounds interpolated from the response table like any emitted rectangle). On the bundled
    paper rig it predicted the centres of 252 measured blends with a median error of 0.7 counts
    (mean 1.8), and where it erred it mostly under-predicted: a short peak above breakaway
    followed by a low tail moves farther than either rectangle. Predictions only choose what to
    measure; the design accepts a blend on measured evidence alone.

    Parameters
    ----------
    model : ResponseModel
        The response model the rectangles' bounds are interpolated from.
    sign : {1, -1}
        Direction of the displacements (the graph's).
    graph : NodeGraph
        The measured node graph of that direction (:func:`toolkit.design.graph.build_graph`).

    Returns
    -------
    NodeGraph
        The same nodes and edges, plus a PREDICTED edge for every cross-duration segment
        between non-zero nodes with an integer d strictly between them, whose end node's own
        pulse satisfies (10) (or lies beyond the range); its left-hand sides of (10) from the
        predicted bounds.
    """
    absd = np.abs(graph.displacement)
    samples = graph.samples
    useful = (graph.node_lhs < graph.alpha) | (absd > graph.range)
    srcs, dsts = [], []
    total = graph.src.size
    for i, k in _upper_pairs(graph.size):
        keep = (i > 0) & (samples[i] != samples[k]) & (absd[i] < absd[k] - 1)
        keep &= absd[i] < graph.range
        # a node whose own pulse breaks (10) at its displacement ends no useful segment
        keep &= useful[k]
        srcs.append(i[keep])
        dsts.append(k[keep])
        total += int(srcs[-1].size)
        _check_segments(total, graph.sign, "with the predicted blends")
    i = np.concatenate(srcs) if srcs else np.zeros(0, dtype=np.int64)
    k = np.concatenate(dsts) if dsts else np.zeros(0, dtype=np.int64)
    del srcs, dsts
    return graph.extended(i, k, PREDICTED)


def _fewest_predicted(graph: NodeGraph, deadzone: int) -> tuple[int, list[int]] | None:
    """Minimal node count at a deadzone, then the fewest blends to measure, then the margin."""
    w = graph.weights(deadzone)
    valid = np.flatnonzero(w < graph.alpha)
    first, last = graph.served()
    pulses = np.maximum(np.minimum(last, graph.range) - np.maximum(first, deadzone + 1) + 1, 0)
    measure = np.where(graph.kind[valid] == PREDICTED, pulses[valid], 0).astype(np.float64)
    eps = 1.0 / (graph.size + 2)
    cost = measure + eps * w[valid]
    layer, _, pred = _layered(graph.size + 1, graph.src[valid], graph.dst[valid], cost, "sum")
    if layer[graph.sink] < 0:
        return None
    pred = np.where(pred >= 0, valid[np.maximum(pred, 0)], -1)
    nodes, edges = _trace(graph, pred)
    return len(nodes), list(edges)


def _design_state(graphs: dict[int, NodeGraph], deadzone: int | None):
    """(deadzone, node count per direction, chosen edges per direction), or None."""
    if deadzone is None:
        mins = [smallest_deadzone(graphs[s]) for s in (1, -1)]
        if any(m is None for m in mins):
            return None
        deadzone = max(m for m in mins if m is not None)
    chains = {s: _fewest_predicted(graphs[s], deadzone) for s in (1, -1)}
    if any(c is None for c in chains.values()):
        return None
    return deadzone, {s: c[0] for s, c in chains.items()}, {s: c[1] for s, c in chains.items()}


def plan_blends(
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
    between: str = "linear",
    sample_period: float | None = None,
    repeats: int = 10,
    blend_tolerance: float = BLEND_TOLERANCE,
    exclude_nodes: Sequence[str] = (),
) -> Plan:
    """The blended two-level pulses whose measurement would allow fewer nodes or a smaller deadzone.

    Parameters
    ----------
    response : path, DataFrame or pyarrow Table
        The response table.
    alpha : float
        Convergence rate of condition (10), 0 < alpha < 1 [-].
    range : int
        Θ*, the largest error the guarantee covers [counts].
    deadzone : int or "auto"
        Δo [counts], or the smallest at which a design exists.
    objective : {"reserve", "fewest"}
        As in :func:`toolkit.design.design`: with ``reserve`` the blends are planned for a
        design at ``(1 - reserve) alpha``.
    reserve : float, optional
        Fraction of alpha kept free (:data:`toolkit.condition.DEFAULT_RESERVE` by default) [-].
    statistics, durations, max_amplitude, amplitude_step, between, sample_period, blend_tolerance
        As in :func:`toolkit.design.design` (durations [s], amplitudes [N·m], sample period [s],
        tolerance [N·m]).
    exclude_nodes : sequence of str
        As in :func:`toolkit.design.design`.
    repeats : int
        Experiments per planned pulse.

    Returns
    -------
    Plan
        The pulses the controller would emit on the cross-duration segments of the best
        predicted design (fewest nodes at the smallest deadzone, then the fewest pulses to
        measure, then the margin), for every integer d they serve outside the deadzone and not
        yet measured; empty when blends would not help. ``segments`` lists the segments;
        ``metadata["gain"]`` says what they would allow.
    """
    a = check_alpha(alpha)
    rng = check_count(range, "range", minimum=1)
    dz_req = check_deadzone(deadzone, rng)
    reps = check_count(repeats, "repeats", minimum=1)
    a = aimed_alpha(a, objective, reserve)[1]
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
    measured = {s: build_graph(model, s, alpha=a, range=rng) for s in (1, -1)}
    optimistic = {s: predict_blends(model, s, g) for s, g in measured.items()}
    base = _design_state(measured, dz_req)
    best = _design_state(optimistic, dz_req)

    def describe(state) -> str:
        if state is None:
            return "no design"
        return f"{1 + sum(state[1].values())} nodes with deadzone {state[0]}"

    helps = best is not None and (
        base is None
        or best[0] < base[0]
        or (best[0] == base[0] and sum(best[1].values()) < sum(base[1].values()))
    )
    pulses = PulseSet()
    seg_rows: list[dict[str, Any]] = []
    if helps:
        assert best is not None
        dz = best[0]
        for sign in (1, -1):
            g = optimistic[sign]
            for e in best[2][sign]:
                if g.kind[e] != PREDICTED:
                    continue
                s, t = int(g.src[e]), int(g.dst[e])
                left, right = (s, t) if sign > 0 else (t, s)
                d_l, d_r = int(g.displacement[left]), int(g.displacement[right])
                n_l, n_r = int(g.samples[left]), int(g.samples[right])
                first = abs(int(g.displacement[s])) + 1
                last = min(abs(int(g.displacement[t])) - 1, rng)
                served = []
                for v in np.arange(max(first, dz + 1), last + 1):
                    if (s, t, int(v)) in g.blend_rows:
                        continue  # measured already
                    d = sign * int(v)
                    served.append(d)
                    p = _blend_samples(d, d_l, d_r, g.amplitude[left], g.amplitude[right], n_l, n_r)
                    pulses.add(p, d)
                seg_rows.append(
                    {
                        "direction": sign,
                        "from_displacement": int(g.displacement[s]),
                        "to_displacement": int(g.displacement[t]),
                        "from_amplitude": float(g.amplitude[s]),
                        "from_duration": int(g.samples[s]) * model.period,
                        "to_amplitude": float(g.amplitude[t]),
                        "to_duration": int(g.samples[t]) * model.period,
                        "pulses": len(served),
                    }
                )
        gain = f"measured blends could give {describe(best)} instead of {describe(base)}"
    elif base is None:
        gain = "no design exists, even with the blends predicted to work"
    else:
        gain = f"no cross-duration blend would improve on {describe(base)}"
    segments = pd.DataFrame(
        seg_rows,
        columns=[
            "direction",
            "from_displacement",
            "to_displacement",
            "from_amplitude",
            "from_duration",
            "to_amplitude",
            "to_duration",
            "pulses",
        ],
    )
    torques, desired = pulses.torques, pulses.desired
    meta = {
        "schema_version": PLAN_VERSION,
        "kind": "blends",
        "repeats": reps,
        "alpha": a,
        "range": rng,
        "deadzone": None if best is None or not helps else best[0],
        "desired": desired,
        "gain": gain,
        "segments": segments.to_dict(orient="records"),
        "response_sha256": model.data.sha256,
        "toolkit_version": __version__,
        "options": {
            "deadzone": "auto" if dz_req is None else dz_req,
            "statistics": model.statistics,
            "between": model.between,
            "durations": None if durations is None else [float(t) for t in durations],
            "max_amplitude": model.max_amplitude,
            "amplitude_step": model.amplitude_step,
            "blend_tolerance": model.blend_tolerance,
            **({"exclude_nodes": model.exclude_nodes} if model.exclude_nodes else {}),
            "prediction": "the farther of the first level alone and the equal-impulse rectangle",
        },
    }
    return Plan(plan_frame(torques, model.period, reps), meta, segments)


def _blend_samples(
    d: int, d_left: int, d_right: int, a_left: float, a_right: float, n_left: int, n_right: int
) -> np.ndarray:
    """The two-level pulse the runtime emits for d between two rectangular nodes (float32)."""
    n = max(n_left, n_right)
    left = np.zeros(n, dtype=np.float32)
    right = np.zeros(n, dtype=np.float32)
    left[:n_left] = a_left
    right[:n_right] = a_right
    out = emitted_levels(np.full(n, d), np.full(n, d_left), np.full(n, d_right), left, right)
    return strip_trailing_zeros(out.astype(np.float32))
