"""Experiment plans: the blended pulses worth measuring, and the validation of a controller table.

A plan is a Parquet file with one row per pulse shape, read by ``toolkit simulate --plan`` or by a
real rig's logger: ``torque`` (list<float64>, N·m per sample) with ``sample_period`` [s], or
``amplitude`` [N·m] and ``duration`` [s] for a rectangular pulse, and ``repeats``. The file's
schema metadata holds ``toolkit.plan`` (JSON): the kind of plan, the desired displacements each
row serves, and its provenance. Plans are deterministic: the same inputs give the same bytes.

* :func:`plan_blends` (``toolkit plan response.parquet --alpha ... --out plan.parquet``): the
  two-level pulses of the cross-duration segments that would allow fewer nodes or a smaller
  deadzone, if their measured displacements bear out the prediction. Until measured, a blend is
  predicted from two rectangles it moves at least as far as: its first level alone, and the
  rectangle of the longer duration with the same impulse (:func:`predict_blends`); predictions
  only choose what to measure, the design accepts a blend on measured evidence alone.
* :func:`plan_validation` (``toolkit plan --validate controller.json --repeats 20``): the pulse
  the controller emits for every integer d in range, both directions, outside the deadzone, so
  that ``toolkit certify`` can recompute condition (10) on fresh data alone.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

import toolkit
from toolkit.controller import ControllerTable, as_controller
from toolkit.design import (
    BLEND_TOLERANCE,
    PREDICTED,
    NodeGraph,
    ResponseModel,
    _interior,
    _layered,
    _trace,
    build_graph,
    check_alpha,
    check_count,
    check_deadzone,
    emitted_levels,
    lhs_bounds,
    response_model,
    smallest_deadzone,
)
from toolkit.errors import DataError, UsageError
from toolkit.io import write_parquet
from toolkit.schemas import Column, arrow_schema, conform

PLAN_VERSION = 1
METADATA_KEY = "toolkit.plan"
PLAN_COLUMNS: tuple[Column, ...] = (
    Column("amplitude", pa.float64(), "N·m", False, True),
    Column("duration", pa.float64(), "s", False, True),
    Column("torque", pa.list_(pa.float64()), "N·m", False, True),
    Column("sample_period", pa.float64(), "s", False, True),
    Column("repeats", pa.int64(), None, False, True),
)
PLAN = arrow_schema(PLAN_COLUMNS)


@dataclass
class Plan:
    """Pulse shapes to measure.

    Attributes
    ----------
    frame : pandas.DataFrame
        One row per shape: amplitude [N·m], duration [s], torque (N·m per sample),
        sample_period [s], repeats.
    metadata : dict
        ``kind`` ("blends" or "validation"), ``desired`` (the displacements each row serves,
        [counts]), provenance and, for blends, the segments and what they would allow.
    """

    frame: pd.DataFrame
    metadata: dict[str, Any]
    segments: pd.DataFrame = field(default_factory=pd.DataFrame)

    def __len__(self) -> int:
        return len(self.frame)

    def to_arrow(self) -> pa.Table:
        """The plan as an Arrow table with its metadata."""
        f = self.frame
        torque = [None if t is None else [float(x) for x in t] for t in f["torque"]]
        arrays = [
            pa.array(f["amplitude"].to_numpy(dtype=np.float64), mask=f["amplitude"].isna()),
            pa.array(f["duration"].to_numpy(dtype=np.float64), mask=f["duration"].isna()),
            pa.array(torque, type=pa.list_(pa.float64())),
            pa.array(f["sample_period"].to_numpy(dtype=np.float64), mask=f["sample_period"].isna()),
            pa.array(f["repeats"].to_numpy(dtype=np.int64, na_value=0), mask=f["repeats"].isna()),
        ]
        text = json.dumps(self.metadata, sort_keys=True, ensure_ascii=False)
        return pa.Table.from_arrays(arrays, schema=PLAN.with_metadata({METADATA_KEY: text}))

    def write(self, path: str | os.PathLike[str]) -> None:
        """Write the plan as Parquet, atomically and byte-reproducibly."""
        write_parquet(self.to_arrow(), path)

    def summary(self) -> str:
        """One paragraph for the terminal."""
        m = self.metadata
        n_exp = int(self.frame["repeats"].sum()) if len(self.frame) else 0
        head = f"{len(self.frame)} pulse shapes, {n_exp} experiments"
        if m.get("kind") == "validation":
            return (
                f"validation plan: {head}: the pulses emitted for every d with "
                f"{m['deadzone']} < |d| <= {m['range']}"
            )
        return f"blend plan: {head}. {m.get('gain', '')}".rstrip()


def read_plan(path: str | os.PathLike[str]) -> Plan:
    """Read a plan: one row per pulse shape to measure.

    The one reader of the plan contract, for ``toolkit simulate --plan`` as for the toolkit's own
    plans. Columns: ``torque`` (list<float64>, N·m per sample) with ``sample_period`` [s], or
    ``amplitude`` [N·m] with ``duration`` [s]; ``repeats`` (experiments of the shape; null or
    absent: the campaign's default). A row may give both forms when they describe the same
    rectangular pulse. The metadata a plan was written with is optional.

    Raises
    ------
    UsageError
        The file does not exist.
    DataError
        Not Parquet, or a column or row that breaks the plan contract (file, column, row).
    """
    path = Path(path)
    file = str(path)
    try:
        table = pq.read_table(path)
    except FileNotFoundError:
        raise UsageError(f"plan file '{file}' does not exist") from None
    except (pa.ArrowInvalid, OSError) as err:
        raise DataError(f"not a Parquet file ({err})", file=file) from None
    names = set(table.column_names)
    has_torque, has_rect = "torque" in names, bool({"amplitude", "duration"} & names)
    if not (has_torque or has_rect):
        raise DataError(
            "a plan needs columns 'torque' and 'sample_period', or 'amplitude' and 'duration'",
            file=file,
        )
    for col in ("amplitude", "duration") if has_rect else ():
        if col not in names:
            raise DataError("required column is missing", file=file, column=col)
    if has_torque and "sample_period" not in names:
        raise DataError("required with 'torque'", file=file, column="sample_period")
    raw = (table.schema.metadata or {}).get(METADATA_KEY.encode())
    meta = json.loads(raw) if raw else {}
    frame = conform(_nan_as_null(table), PLAN_COLUMNS, file).to_pandas()
    frame["repeats"] = frame["repeats"].astype("Int64")
    frame["torque"] = [
        None if t is None else np.asarray(t, dtype=np.float64) for t in frame["torque"]
    ]
    for row in range(len(frame)):
        _check_plan_row(frame, row, file)
    return Plan(frame, meta)


def _nan_as_null(table: pa.Table) -> pa.Table:
    """NaN in a plan's float columns means 'not given' (as a hand-made frame writes it)."""
    for name in ("amplitude", "duration", "sample_period", "repeats"):
        if name in table.column_names and pa.types.is_floating(table.column(name).type):
            col = table.column(name)
            i = table.column_names.index(name)
            table = table.set_column(i, name, pc.if_else(pc.is_nan(col), None, col))
    return table


def _check_plan_row(frame: pd.DataFrame, row: int, file: str) -> None:
    """One row of a plan: a pulse in either form (or both, agreeing), and sane repeats."""
    repeats = frame.at[row, "repeats"]
    if pd.notna(repeats) and repeats < 1:
        raise DataError(
            f"repeats {repeats} must be at least 1", file=file, column="repeats", row=row
        )
    torque, period = frame.at[row, "torque"], frame.at[row, "sample_period"]
    amplitude, duration = frame.at[row, "amplitude"], frame.at[row, "duration"]
    if torque is not None:
        if torque.size == 0:
            raise DataError("empty torque list", file=file, column="torque", row=row)
        if pd.isna(period) or period <= 0:
            raise DataError(
                f"sample_period {period} must be a positive number",
                file=file,
                column="sample_period",
                row=row,
            )
        if pd.notna(amplitude) or pd.notna(duration):
            same = (
                pd.notna(amplitude)
                and pd.notna(duration)
                and bool(np.all(torque == amplitude))
                and abs(torque.size * period - duration) <= 1e-9 * max(1.0, duration)
            )
            if not same:
                raise DataError(
                    "torque samples and amplitude/duration describe different pulses",
                    file=file,
                    column="torque",
                    row=row,
                )
        return
    if pd.isna(amplitude) or pd.isna(duration):
        column = (
            "torque"
            if pd.isna(amplitude) and pd.isna(duration)
            else ("amplitude" if pd.isna(amplitude) else "duration")
        )
        raise DataError(
            "a plan row needs torque samples or amplitude and duration",
            file=file,
            column=column,
            row=row,
        )
    if duration < 0:
        raise DataError(
            f"duration {duration} must be non-negative", file=file, column="duration", row=row
        )


class _PulseSet:
    """Distinct pulses in first-seen order, each with the desired displacements it serves."""

    def __init__(self) -> None:
        self._index: dict[bytes, int] = {}
        self.torques: list[np.ndarray] = []
        self.desired: list[list[int]] = []

    def add(self, torque: np.ndarray, desired: int) -> None:
        """Record that ``torque`` [N·m per sample] is emitted for ``desired`` [counts]."""
        k = self._index.setdefault(torque.tobytes(), len(self.torques))
        if k == len(self.torques):
            self.torques.append(torque)
            self.desired.append([])
        self.desired[k].append(desired)


def _strip(samples: np.ndarray) -> np.ndarray:
    nz = np.flatnonzero(samples != 0)
    return samples[: nz[-1] + 1] if nz.size else samples[:0]


def _frame(torques: list[np.ndarray], period: float, repeats: int) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "amplitude": pd.Series([np.nan] * len(torques), dtype=np.float64),
            "duration": pd.Series([np.nan] * len(torques), dtype=np.float64),
            "torque": [np.asarray(t, dtype=np.float64) for t in torques],
            "sample_period": pd.Series([period] * len(torques), dtype=np.float64),
            "repeats": pd.Series([repeats] * len(torques), dtype=np.int64),
        }
    )


def _controller_sha256(table: ControllerTable) -> str:
    text = json.dumps(table.to_dict(), sort_keys=True, ensure_ascii=False, indent=2) + "\n"
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def plan_validation(
    controller: ControllerTable | str | os.PathLike[str], *, repeats: int = 20
) -> Plan:
    """The pulses a controller emits for every integer d in range, as a plan.

    Parameters
    ----------
    controller : ControllerTable or path
        The table to validate.
    repeats : int
        Experiments per pulse shape.

    Returns
    -------
    Plan
        One row per distinct emitted pulse (trailing zeros removed), as float32 torque samples
        [N·m]; ``metadata["desired"]`` lists the d each row serves [counts], both directions,
        deadzone < |d| <= range.
    """
    table = as_controller(controller)
    reps = check_count(repeats, "repeats", minimum=1)
    pulses = _PulseSet()
    for d in range(-table.range, table.range + 1):
        if abs(d) > table.deadzone:
            pulses.add(_strip(table.pulse(d)), d)
    torques, desired = pulses.torques, pulses.desired
    meta = {
        "schema_version": PLAN_VERSION,
        "kind": "validation",
        "repeats": reps,
        "range": table.range,
        "deadzone": table.deadzone,
        "desired": desired,
        "controller_sha256": _controller_sha256(table),
        "toolkit_version": toolkit.__version__,
    }
    return Plan(_frame(torques, table.sample_period, reps), meta)


PAIR_CHUNK = 1_000_000
"""Blends evaluated per batch when predicting (bounds memory)."""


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
    """
    absd = np.abs(graph.displacement)
    disp, samples, amp = graph.displacement, graph.samples, graph.amplitude
    i, k = np.triu_indices(graph.size, 1)
    keep = (i > 0) & (samples[i] != samples[k]) & (absd[i] < absd[k] - 1) & (absd[i] < graph.range)
    # a node whose own pulse breaks (10) at its displacement ends no useful segment
    keep &= (graph.node_lhs[k] < graph.alpha) | (absd[k] > graph.range)
    i, k = i[keep], k[keep]
    first = absd[i] + 1
    last = np.minimum(absd[k] - 1, graph.range)
    counts = last - first + 1
    ends = np.cumsum(counts)
    pair_abs, pair_lhs = [], []
    start = 0
    while start < i.size:
        stop = int(np.searchsorted(ends, ends[start] - counts[start] + PAIR_CHUNK, side="right"))
        stop = max(stop, start + 1)
        c = slice(start, stop)
        edge, vals, _ = _interior(first[c], last[c])
        e = sign * vals
        s_, t_ = i[c][edge], k[c][edge]
        left, right = (s_, t_) if sign > 0 else (t_, s_)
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
        pair_abs.append(vals)
        pair_lhs.append(lhs_bounds(lo, hi, e))
        start = stop
    return NodeGraph(
        sign=graph.sign,
        alpha=graph.alpha,
        range=graph.range,
        displacement=graph.displacement,
        candidate=graph.candidate,
        samples=graph.samples,
        amplitude=graph.amplitude,
        lower=graph.lower,
        upper=graph.upper,
        node_lhs=graph.node_lhs,
        src=np.concatenate([graph.src, i]),
        dst=np.concatenate([graph.dst, k]),
        kind=np.concatenate([graph.kind, np.full(i.size, PREDICTED, dtype=np.int8)]),
        pair_count=np.concatenate([graph.pair_count, counts]),
        pair_abs=np.concatenate([graph.pair_abs, *pair_abs]),
        pair_lhs=np.concatenate([graph.pair_lhs, *pair_lhs]),
        blend_rows=graph.blend_rows,
    )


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
    statistics: str = "inflated",
    durations: Sequence[float] | None = None,
    max_amplitude: float | None = None,
    amplitude_step: float | None = None,
    between: str = "linear",
    sample_period: float | None = None,
    repeats: int = 10,
    blend_tolerance: float = BLEND_TOLERANCE,
) -> Plan:
    """The blended two-level pulses whose measurement would allow fewer nodes or a smaller deadzone.

    Parameters
    ----------
    response : path, DataFrame or pyarrow Table
        The response table.
    alpha, range, deadzone, statistics, durations, max_amplitude, amplitude_step, between,
    sample_period, blend_tolerance
        As in :func:`toolkit.design.design` (range and deadzone in counts).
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
    pulses = _PulseSet()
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
        "toolkit_version": toolkit.__version__,
        "options": {
            "deadzone": "auto" if dz_req is None else dz_req,
            "statistics": model.statistics,
            "between": model.between,
            "durations": None if durations is None else [float(t) for t in durations],
            "max_amplitude": model.max_amplitude,
            "amplitude_step": model.amplitude_step,
            "blend_tolerance": model.blend_tolerance,
            "prediction": "the farther of the first level alone and the equal-impulse rectangle",
        },
    }
    return Plan(_frame(torques, model.period, reps), meta, segments)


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
    return _strip(out.astype(np.float32))
