"""The out-of-sample certificate: condition (10) recomputed on a fresh validation log alone.

An exact search over thousands of candidate segments, each estimated from about ten repeats,
favours the cells whose repeats happened to scatter little (the winner's curse). A certificate is
only worth what it predicts on new data: ``toolkit plan --validate`` lists the pulse the controller
emits for every integer d in range, the rig measures each again, and :func:`certify` recomputes the
left-hand side of (10) for every d from those fresh measurements only, with no interpolation
(the log's shapes are exactly the emitted pulses). The fresh log played no part in the selection,
so its raw extremes are an unbiased check (``statistics="raw"``, the default); the inflated bounds
of an ingested log are available too. Where the fresh data breaks (10) there are two choices
(``keep``): raise the deadzone to cover the breaks over the whole range (``"deadzone"``), or keep
the design deadzone and shrink the range below the smallest |d| that breaks (``"range"``, the
choice when only the range ends break); ``max_pulses`` is recomputed either way (Corollary 2.1).
Both are reported; when the one asked for is infeasible (a deadzone beyond ``max_deadzone`` or not
below the range) the certificate fails with the displacements that break it, naming the other
choice when that one is feasible.

:func:`plan_validation` writes the validation plan; :func:`certify` reads its log.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from toolkit import brackets
from toolkit._checks import check_choice, check_count
from toolkit._stage import callable_as
from toolkit._version import __version__
from toolkit.artefacts import wrong_stage
from toolkit.condition import lhs_bounds, max_pulses, worst
from toolkit.controller import (
    ControllerTable,
    TableDocument,
    as_controller,
    strip_trailing_zeros,
    table_sha256,
)
from toolkit.design.model import BLEND_TOLERANCE
from toolkit.errors import DataError, InfeasibleDesign, UsageError
from toolkit.evidence import nodes_sha256
from toolkit.ingest.bags import BagOptions, is_bag, read_bag
from toolkit.ingest.experiments import read_experiments
from toolkit.ingest.log import Experiments
from toolkit.io import read_parquet_hashed
from toolkit.plans import Plan, PulseSet, plan_frame
from toolkit.response import as_response, from_arrow
from toolkit.schemas import PLAN_VERSION

__all__ = [
    "CERTIFY_KEEPS",
    "CERTIFY_STATISTICS",
    "Certified",
    "FieldCheck",
    "FreshBounds",
    "certify",
    "field_check",
    "fresh_bounds",
    "load_validation",
    "plan_validation",
]

CERTIFY_STATISTICS = ("raw", "inflated")
"""Bounds of the fresh data: the raw extremes, or the inflated bounds of an ingested log."""

CERTIFY_KEEPS = ("deadzone", "range")
"""What gives way where the fresh data breaks (10): the deadzone grows, or the range shrinks."""


def plan_validation(
    controller: ControllerTable | str | os.PathLike[str],
    *,
    repeats: int = 20,
    only: list[int] | None = None,
) -> Plan:
    """The pulses a controller emits for every integer d in range, as a plan.

    Parameters
    ----------
    controller : ControllerTable or path
        The table to validate.
    repeats : int
        Experiments per pulse shape [-].
    only : list of int, optional
        Plan the pulses of these d alone [counts] (e.g. the gaps of a :func:`field_check`).

    Returns
    -------
    Plan
        One row per distinct emitted pulse (trailing zeros removed), as float32 torque samples
        [N·m]; ``metadata["desired"]`` lists the d each row serves [counts], both directions,
        deadzone < |d| <= range.
    """
    table = as_controller(controller)
    reps = check_count(repeats, "repeats", minimum=1)
    wanted = None if only is None else {int(d) for d in only}
    pulses = PulseSet()
    for d in range(-table.range, table.range + 1):
        if abs(d) > table.deadzone and (wanted is None or d in wanted):
            pulses.add(strip_trailing_zeros(table.pulse(d)), d)
    torques, desired = pulses.torques, pulses.desired
    meta = {
        "schema_version": PLAN_VERSION,
        "kind": "validation",
        "repeats": reps,
        "range": table.range,
        "deadzone": table.deadzone,
        "desired": desired,
        "controller_sha256": table_sha256(table),
        "toolkit_version": __version__,
    }
    return Plan(plan_frame(torques, table.sample_period, reps), meta)


@dataclass
class _Shapes:
    """Measured pulse shapes as sample vectors, grouped by length, with their statistics."""

    vectors: dict[int, np.ndarray]  # length -> (rows, length) float64
    rows: dict[int, np.ndarray]  # length -> row indices
    lower: np.ndarray
    upper: np.ndarray
    n: np.ndarray
    label: list[str]
    pooled: bool  # experiments: every match enters the statistics; response rows: the nearest

    def match(self, pulse: np.ndarray, tol: float) -> np.ndarray:
        """Rows measured as this pulse (within tol on every sample)."""
        p = strip_trailing_zeros(np.asarray(pulse, dtype=np.float64))
        mat = self.vectors.get(len(p))
        if mat is None or mat.shape[0] == 0:
            return np.zeros(0, dtype=np.int64)
        err = np.max(np.abs(mat - p[None, :]), axis=1) if len(p) else np.zeros(mat.shape[0])
        ok = np.flatnonzero(err <= tol)
        if self.pooled or ok.size == 0:
            return self.rows[len(p)][ok]
        best = ok[np.argmin(err[ok])]
        return self.rows[len(p)][[best]]


def _group(vectors: list[np.ndarray]) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    by_len: dict[int, list[int]] = {}
    for i, v in enumerate(vectors):
        by_len.setdefault(len(v), []).append(i)
    mats = {
        n: np.vstack([vectors[i] for i in idx]) if n else np.zeros((len(idx), 0))
        for n, idx in by_len.items()
    }
    return mats, {n: np.asarray(idx, dtype=np.int64) for n, idx in by_len.items()}


def _response_shapes(frame: pd.DataFrame, period: float, statistics: str, file: str) -> _Shapes:
    lo_col, hi_col = ("min", "max") if statistics == "raw" else ("lower", "upper")
    lo = frame[lo_col].to_numpy(dtype=np.float64, na_value=np.nan)
    hi = frame[hi_col].to_numpy(dtype=np.float64, na_value=np.nan)
    vectors = []
    for i in range(len(frame)):
        if frame.at[i, "kind"] == "general" and frame.at[i, "torque"] is not None:
            v = strip_trailing_zeros(np.asarray(frame.at[i, "torque"], dtype=np.float64))
        else:
            n = round(float(frame.at[i, "duration"]) / period)
            amp = frame.at[i, "amplitude"]
            v = strip_trailing_zeros(np.full(n, 0.0 if pd.isna(amp) else float(amp)))
        vectors.append(v)
    mats, rows = _group(vectors)
    return _Shapes(
        mats,
        rows,
        lo,
        hi,
        frame["n"].to_numpy(dtype=np.int64),
        [str(s) for s in frame["shape_id"]],
        pooled=False,
    )


def _experiment_shapes(exp: Experiments, period: float) -> _Shapes:
    """The experiments of a log read by :func:`toolkit.ingest.read_experiments`, each as the
    sample vector of its pulse at the controller's sample period [s], with its steady-state
    displacement; the experiments not at rest by the end of their position record are left out,
    as ``ingest`` leaves them out of the statistics.

    Torque samples logged at another sample period than the controller's (by more than 1e-9 of
    it) are refused, naming the file and the row.
    """
    t = exp.table
    torque = t.column("torque").to_pylist()
    sample_period = t.column("sample_period").to_pylist()
    amplitude = t.column("amplitude").to_pylist()
    duration = t.column("duration").to_pylist()
    vectors = []
    for i, samples in enumerate(torque):
        if samples is not None:
            sp = sample_period[i]
            if sp is not None and abs(float(sp) - period) > 1e-9 * period:
                file, row = exp.where(i)
                raise DataError(
                    f"sample period {sp} s differs from the controller's {period} s",
                    file=file,
                    column="sample_period",
                    row=row,
                )
            vectors.append(strip_trailing_zeros(np.asarray(samples, dtype=np.float64)))
        else:
            n = round(float(duration[i]) / period)
            vectors.append(strip_trailing_zeros(np.full(n, float(amplitude[i]))))
    kept = np.flatnonzero(exp.settled)
    disp = exp.displacement[kept].astype(np.float64)
    ids = t.column("experiment_id").take(pa.array(kept)).to_pylist()
    mats, rows = _group([vectors[i] for i in kept])
    return _Shapes(
        mats,
        rows,
        disp,
        disp,
        np.ones(len(kept), dtype=np.int64),
        [str(s) for s in ids],
        pooled=True,
    )


@dataclass
class FreshBounds:
    """Per d of the range, the fresh bounds of the pulse emitted for d and (10)'s left side.

    Attributes
    ----------
    d : ndarray of int
        -range..range [counts].
    lhs : ndarray
        Left-hand side of (10); NaN inside the deadzone and where d has no bounds [-].
    lower, upper, median : ndarray
        Fresh bounds and median of the emitted pulse, NaN where unmeasured [counts].
    n : ndarray of int
        Experiments of d's pulse (0 where the log has none, and inside the deadzone); of a
        bracketed d, the fewer of its two anchors' [-].
    label : list
        The response shape measured as d's pulse (None for experiments logs).
    bracketed : ndarray of bool
        The d whose bounds come from a bracket (:mod:`toolkit.brackets`).
    weak, strong : ndarray of int
        Of a bracketed d, the measured d its lower and upper bounds come from, in the direction
        of motion (0 elsewhere) [counts].
    """

    d: np.ndarray
    lhs: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    median: np.ndarray
    n: np.ndarray
    label: list[str | None]
    bracketed: np.ndarray
    weak: np.ndarray
    strong: np.ndarray

    @classmethod
    def unmeasured(cls, d: np.ndarray) -> FreshBounds:
        """No fresh data yet for the d given [counts]."""
        nan = np.full(d.size, np.nan)
        zero = np.zeros(d.size, dtype=np.int64)
        return cls(d, nan, nan, nan, nan, zero, [None] * d.size, zero.astype(bool), zero, zero)


def fresh_bounds(
    table: ControllerTable,
    shapes: _Shapes,
    tolerance: float = BLEND_TOLERANCE,
    *,
    bracket: bool = False,
) -> FreshBounds:
    """The fresh bounds of every d's emitted pulse, bracketed where ``bracket`` allows.

    Parameters
    ----------
    table : ControllerTable
        The table validated.
    shapes : _Shapes
        The measured pulses (of :func:`validation_shapes`).
    tolerance : float
        Per-sample tolerance matching emitted and logged pulses [N·m].
    bracket : bool
        Bracket the unmeasured d between measured ones (experiments logs only).

    Returns
    -------
    FreshBounds
    """
    d_all = np.arange(-table.range, table.range + 1)
    lhs = np.full(d_all.size, np.nan)
    lo = np.full(d_all.size, np.nan)
    hi = np.full(d_all.size, np.nan)
    med = np.full(d_all.size, np.nan)
    n = np.zeros(d_all.size, dtype=np.int64)
    label: list[str | None] = [None] * d_all.size
    for j, d in enumerate(d_all):
        d = int(d)
        if abs(d) <= table.deadzone:
            continue
        rows = shapes.match(table.pulse(d), tolerance)
        if rows.size == 0:
            continue
        lo[j] = float(np.min(shapes.lower[rows]))
        hi[j] = float(np.max(shapes.upper[rows]))
        med[j] = float(np.median(shapes.lower[rows])) if shapes.pooled else np.nan
        n[j] = int(shapes.n[rows].sum())
        label[j] = shapes.label[int(rows[0])] if not shapes.pooled else None
    marked = np.zeros(d_all.size, dtype=bool)
    weak = strong = np.zeros(d_all.size, dtype=np.int64)
    if bracket:
        if not shapes.pooled:
            raise UsageError("brackets need the validation experiments, not a response table")
        b = brackets.bracket(table, d_all, lo, hi, med)
        index = {int(x): i for i, x in enumerate(d_all)}
        for j in np.flatnonzero(b.bracketed):
            n[j] = min(n[index[int(b.weak[j])]], n[index[int(b.strong[j])]])
        lo, hi, marked, weak, strong = b.lower, b.upper, b.bracketed, b.weak, b.strong
    known = ~np.isnan(lo)
    lhs[known] = lhs_bounds(lo[known], hi[known], d_all[known])
    return FreshBounds(d_all, lhs, lo, hi, med, n, label, marked, weak, strong)


#: The name of a validation log given in memory (a table, a DataFrame, a bag's), in messages.
_IN_MEMORY = "<validation log>"


def _parquet_names(path: Path) -> set[str]:
    """The column names of a Parquet file, from its footer; a file that has none to read is
    read whole, for the error of :func:`toolkit.io.read_parquet_hashed`."""
    try:
        return set(pq.read_schema(path).names)
    except (pa.ArrowException, OSError, UnicodeDecodeError):
        return set(read_parquet_hashed(path)[0].column_names)


def load_validation(
    log: Any, period: float, statistics: str, bag: BagOptions | None = None
) -> tuple[_Shapes, str]:
    """A validation log (experiments, or a ROS bag of them) or its ingested response table,
    and its SHA-256.

    An experiments log is read by the one reader of experiment logs,
    :func:`toolkit.ingest.read_experiments`, with its validation, its messages and its hash of
    the file's content (:func:`toolkit.io.data_sha256`; of a table's content in memory).

    Parameters
    ----------
    log : path, table or list of paths
        The validation log (Parquet path, table, DataFrame or bag), or several experiments
        logs pooled (raw statistics only; their SHA-256 is that of their hashes in order).
    period : float
        The controller's sample period [s].
    statistics : {"raw", "inflated"}
        Bounds of the fresh data.
    bag : BagOptions, optional
        Topics, joint and counts per revolution [counts/rev] when the log is a ROS bag.

    Returns
    -------
    tuple
        The measured shapes and the log's SHA-256.
    """
    if isinstance(log, list | tuple):  # several experiments logs, pooled
        if statistics != "raw" or not log:
            raise UsageError("several validation logs are pooled as experiments, with raw bounds")
        exp = read_experiments([Path(p) for p in log])
        digest = hashlib.sha256("".join(f.sha256 for f in exp.files).encode("ascii"))
        sha = exp.files[0].sha256 if len(exp.files) == 1 else digest.hexdigest()
        return _experiment_shapes(exp, period), sha
    if isinstance(log, str | os.PathLike) and bag is not None and is_bag(log):
        log = read_bag(log, bag).table
    path: Path | None = None
    if isinstance(log, str | os.PathLike):
        path = Path(log)
        if is_bag(path):
            raise UsageError(
                f"{path}: a ROS bag needs the encoder's resolution to convert joint positions: "
                "give --counts-per-rev"
            )
        wrong = wrong_stage(path, None, ("experiments", "response"))
        if wrong is not None:  # e.g. the controller given twice
            raise wrong
        names, file = _parquet_names(path), str(path)
    elif isinstance(log, pd.DataFrame):
        names, file = {str(c) for c in log.columns}, _IN_MEMORY
    elif isinstance(log, pa.Table):
        names, file = set(log.column_names), _IN_MEMORY
    elif callable(getattr(log, "to_arrow", None)):
        log = log.to_arrow()
        names, file = set(log.column_names), _IN_MEMORY
    else:
        raise UsageError(f"a validation log is a Parquet path or a table, not {type(log).__name__}")
    if "shape_id" in names and "centre" in names:
        sha = ""
        if path is not None:  # a file: checked as read_response checks it, read once
            table, sha = read_parquet_hashed(path)
            data = from_arrow(table, file=file, sha256=sha, source=path.name)
        elif isinstance(log, pd.DataFrame):
            data = as_response(pa.Table.from_pandas(log, preserve_index=False))
        else:
            data = as_response(log)
        shapes = _response_shapes(data.table.reset_index(drop=True), period, statistics, file)
        return shapes, sha or data.sha256
    if "experiment_id" in names:
        if statistics != "raw":
            raise UsageError(
                "inflated bounds need an ingested log: run `toolkit ingest` on the validation "
                "log, or certify with statistics='raw'"
            )
        exp = read_experiments(log if path is None else path, table_name=_IN_MEMORY)
        return _experiment_shapes(exp, period), exp.files[0].sha256
    if path is not None:
        read_parquet_hashed(path)  # a file that does not read says so first
    raise DataError(
        "neither a response table (shape_id, centre, ...) nor an experiments log "
        "(experiment_id, ...)",
        file=file,
    )


class Certified(TableDocument):
    """A controller table with its out-of-sample certificate.

    Attributes
    ----------
    table : ControllerTable
        The certified table: deadzone raised, or range shrunk, where the fresh data needs it
        (``max_pulses`` recomputed), ``out_of_sample`` beside the design-time ``certificate``.
    certificate : pandas.DataFrame
        One row per d of the design range, beyond a shrunk range too: displacement d [counts],
        lhs_design (design-time left-hand side of (10)), lhs (fresh data), lower, upper [counts],
        n (fresh repeats), shape_id.
    design_deadzone : int
        The deadzone of the design [counts].
    broken : list of int
        Displacements outside the design deadzone where the fresh data breaks (10) [counts].
    design_range : int
        Θ* of the design [counts]; by default the certified table's range.
    choices : list of dict
        The tables the fresh data allows, as in ``out_of_sample["choices"]``: keep
        (``"deadzone"`` or ``"range"``), deadzone [counts], range [counts], max_pulses (None when
        infeasible), feasible. When (10) broke, the deadzone choice then the range choice; when
        nothing broke, the one table kept.
    kept : {"deadzone", "range"}
        The choice written.
    range : int
        Θ*, the largest error covered [counts]: the design range, or below the smallest |d| that
        broke (10) when the range was kept short.
    """

    def __init__(
        self,
        table: ControllerTable,
        certificate: pd.DataFrame,
        design_deadzone: int,
        broken: list[int],
        design_range: int | None = None,
        choices: list[dict[str, Any]] | None = None,
        kept: str = "deadzone",
    ) -> None:
        self.table = table
        self.certificate = certificate
        self.design_deadzone = design_deadzone
        self.broken = broken
        self.design_range = table.range if design_range is None else int(design_range)
        self.choices = [] if choices is None else choices
        self.kept = kept

    deadzone = property(lambda self: self.table.deadzone, doc="Certified deadzone [counts].")
    range = property(lambda self: self.table.range, doc="Certified range Θ* [counts].")
    max_pulses = property(lambda self: self.table.max_pulses, doc="n_o of Corollary 2.1.")

    @property
    def worst(self) -> float:
        """Largest fresh left-hand side of (10) outside the certified deadzone, within range."""
        c = self.certificate
        mag = c["displacement"].abs()
        out = c.loc[(mag > self.deadzone) & (mag <= self.range), "lhs"].to_numpy(np.float64)
        return float(np.max(out)) if out.size else float("nan")

    def summary(self) -> str:
        """One paragraph for the terminal.

        Returns
        -------
        str
            The worst fresh and design-time left-hand sides, the deadzone (and range, when it
            shrank) before and after, ``max_pulses``; when the fresh data broke (10), the
            displacements, both choices and the one kept, e.g. ``fresh data broke (10) at d =
            ...; choices: deadzone 9 over range 128 (max_pulses 7), or range 101 with deadzone 2
            (max_pulses 8); kept: deadzone``.
        """
        c = self.certificate
        design_out = c.loc[c["displacement"].abs() > self.design_deadzone, "lhs_design"]
        text = (
            f"out-of-sample certificate: worst left-hand side of (10) {self.worst:.4f} on fresh "
            f"data (design-time {float(design_out.max()):.4f}) at alpha {self.table.alpha:g}; "
            f"deadzone {self.design_deadzone} -> {self.deadzone} counts"
        )
        if self.range != self.design_range:
            text += f", range {self.design_range} -> {self.range} counts"
        text += f", max_pulses {self.max_pulses}"
        if self.broken:
            text += f"; fresh data broke (10) at d = {', '.join(map(str, self.broken))}"
            if self.choices:
                shown = ", or ".join(_choice_text(choice) for choice in self.choices)
                text += f"; choices: {shown}; kept: {self.kept}"
        return text

    def __repr__(self) -> str:
        return f"Certified({self.summary()})"


def _choice_text(choice: dict[str, Any]) -> str:
    """``deadzone 9 over range 128 (max_pulses 7)`` or ``range 101 with deadzone 2 (...)``."""
    dz, rng = choice["deadzone"], choice["range"]
    text = (
        f"deadzone {dz} over range {rng}"
        if choice["keep"] == "deadzone"
        else f"range {rng} with deadzone {dz}"
    )
    if not choice["feasible"]:
        return text + " (infeasible)"
    return text + f" (max_pulses {choice['max_pulses']})"


def _why_not(choice: dict[str, Any], max_deadzone: int | None) -> str:
    """Why a choice is infeasible, for the message of InfeasibleDesign."""
    dz, rng = choice["deadzone"], choice["range"]
    if choice["keep"] == "deadzone":
        limit = rng - 1 if max_deadzone is None else min(max_deadzone, rng - 1)
        return (
            f"covering them needs a deadzone of {dz} counts, beyond the largest allowed ({limit})"
        )
    if dz >= rng:
        return (
            f"shrinking the range below them leaves range {rng}, not above the design deadzone {dz}"
        )
    return (
        f"shrinking the range below them (range {rng}) keeps the design deadzone {dz}, beyond the "
        f"largest allowed ({max_deadzone})"
    )


def _cut_certificate(cert: dict[str, Any], rng: int) -> dict[str, Any]:
    """The design-time certificate over |d| <= rng, its worst recomputed as the design does."""
    keep = [abs(int(d)) <= rng for d in cert["displacement"]]
    out = dict(cert)
    for key in ("displacement", "lhs", "lower", "upper", "amplitude", "duration", "evidence"):
        out[key] = [v for v, k in zip(cert[key], keep, strict=True) if k]
    out["worst"], worst_d = worst(out["lhs"], out["displacement"])
    out["worst_displacement"] = None if worst_d is None else int(worst_d)
    return out


def certify(
    controller: ControllerTable | str | os.PathLike[str],
    experiments_response: Any,
    *,
    statistics: str = "raw",
    max_deadzone: int | None = None,
    tolerance: float = BLEND_TOLERANCE,
    keep: str = "deadzone",
    bag: BagOptions | None = None,
    bracket: bool = False,
) -> Certified:
    """Recompute condition (10) for every d on a fresh validation log of the emitted pulses.

    Parameters
    ----------
    controller : ControllerTable or path
        The designed table (``controller.json``).
    experiments_response : path or table
        The validation log: the experiments of ``toolkit plan --validate`` (a Parquet file, a
        table or a ROS bag, read and validated by :func:`toolkit.ingest.read_experiments`, as
        ``ingest`` reads it; their raw steady-state displacements, final − initial), or their
        response table after ``toolkit ingest``.
    statistics : {"raw", "inflated"}
        Bounds of the fresh data: the raw extremes, or the inflated bounds (ingested log only).
    max_deadzone : int, optional
        Largest deadzone the certificate may raise to, or keep with ``keep="range"`` [counts];
        by default below the range.
    tolerance : float
        Per-sample tolerance matching emitted and logged pulses [N·m].
    keep : {"deadzone", "range"}
        Where the fresh data breaks (10) outside the design deadzone: ``"deadzone"`` raises the
        deadzone to the largest |d| that breaks, over the design range; ``"range"`` keeps the
        design deadzone and shrinks the range to the smallest |d| that breaks, minus one (every d
        between holds on the fresh data). A choice is feasible when its deadzone is at most
        ``max_deadzone`` and below its range. With ``"range"`` the table's design-time
        ``certificate`` and its ``out_of_sample`` arrays list only |d| <= the new range (their
        ``worst`` recomputed there); the nodes stay as designed, so the runtime emits the same
        pulse for every error as before (see :func:`toolkit.controller.pulse`: errors beyond the
        outermost node get its pulse), only errors beyond the new range lose the guarantee of
        (10) and Corollary 2.1. Both choices are reported (``choices``, ``kept``) either way.
    bag : BagOptions, optional
        Topics, joint and counts per revolution [counts/rev] when the log is a ROS bag.
    bracket : bool
        Bound the pulses the log lacks by measured ones on either side where the log shows the
        response monotone (:mod:`toolkit.brackets`; raw statistics of an experiments log);
        the certificate lists them (``bracketed``), and only the d the kept table covers need
        bounds.

    Returns
    -------
    Certified

    Raises
    ------
    DataError
        The log breaks the experiments contract (see :func:`toolkit.ingest.read_experiments`:
        the message names the file, the column and the row), logs torque samples at another
        sample period than the controller's, or lacks the pulse emitted for some d (the message
        lists them).
    InfeasibleDesign
        The choice asked for is infeasible: the message lists the d that break (10) and, when
        the other choice is feasible, names it (``--keep range (keep='range') gives range 101
        with deadzone 2 (max_pulses 8)``).
    UsageError
        ``statistics``, ``max_deadzone`` or ``keep`` is not one of the values allowed.
    """
    table = as_controller(controller)
    if statistics not in CERTIFY_STATISTICS:
        raise UsageError(f"statistics must be raw or inflated, got {statistics!r}")
    keep = check_choice(keep, "keep", CERTIFY_KEEPS)
    if max_deadzone is not None:
        if isinstance(max_deadzone, bool) or not isinstance(max_deadzone, int | np.integer):
            raise UsageError(f"max_deadzone must be an integer number of counts: {max_deadzone!r}")
        if max_deadzone < 0:
            raise UsageError(f"max_deadzone must not be negative: {max_deadzone}")
    shapes, sha = load_validation(experiments_response, table.sample_period, statistics, bag)
    rng, dz0, alpha = table.range, table.deadzone, table.alpha
    fresh = fresh_bounds(table, shapes, tolerance, bracket=bracket)
    d_all, lhs, lo, hi, n, label = (
        fresh.d,
        fresh.lhs,
        fresh.lower,
        fresh.upper,
        fresh.n,
        fresh.label,
    )
    broken = [int(d) for d, v in zip(d_all, lhs, strict=True) if not math.isnan(v) and v >= alpha]
    # without brackets every d must be measured; with them, every d the table kept
    missing = [int(d) for d, v in zip(d_all, lhs, strict=True) if abs(d) > dz0 and math.isnan(v)]
    if missing and bracket and keep == "deadzone":
        top = max([dz0] + [abs(d) for d in broken])
        missing = [d for d in missing if abs(d) > top]
    elif missing and bracket:
        low = min([rng + 1] + [abs(d) for d in broken])
        missing = [d for d in missing if abs(d) < low]
    if missing:
        shown = ", ".join(map(str, missing[:12])) + (" ..." if len(missing) > 12 else "")
        raise DataError(
            f"the validation log has no experiments of the pulse emitted for {len(missing)} "
            f"displacement(s): d = {shown}"
            + (", nor a bracket of them" if bracket else "")
            + "; measure `toolkit plan --validate` first"
        )
    cap = None if max_deadzone is None else int(max_deadzone)

    def choice(kind: str, dz: int, r: int) -> dict[str, Any]:
        ok = dz <= (r - 1 if cap is None else min(cap, r - 1))
        mp = max_pulses(alpha, dz, r) if ok else None
        return {"keep": kind, "deadzone": dz, "range": r, "max_pulses": mp, "feasible": ok}

    if broken:
        choices = [
            choice("deadzone", max([dz0] + [abs(d) for d in broken]), rng),
            choice("range", dz0, min(abs(d) for d in broken) - 1),
        ]
    else:
        choices = [choice(keep, dz0, rng)]
    chosen = next(c for c in choices if c["keep"] == keep)
    if not chosen["feasible"]:
        shown = ", ".join(map(str, broken[:24])) + (" ..." if len(broken) > 24 else "")
        head = (
            f"the fresh data breaks condition (10) at alpha {alpha:g} for {len(broken)} "
            f"displacement(s), d = {shown}; {_why_not(chosen, cap)}"
        )
        other = next((c for c in choices if c["keep"] != keep), None)
        if other is not None and other["feasible"]:
            raise InfeasibleDesign(
                f"{head}; --keep {other['keep']} (keep={other['keep']!r}) gives "
                f"{_choice_text(other)}"
            )
        also = f", and {_why_not(other, cap)}" if other is not None else ""
        raise InfeasibleDesign(
            f"{head}{also}; redesign with more repeats per shape (wider inflated bounds), a node "
            "budget for more margin (max_nodes), or a larger alpha"
        )
    new_dz, new_rng = int(chosen["deadzone"]), int(chosen["range"])
    cut = np.abs(d_all) <= new_rng
    d_kept, lhs_kept = d_all[cut], lhs[cut]
    out = np.abs(d_kept) > new_dz
    if np.any(~(lhs_kept[out] < alpha)):  # by construction; never write a failing certificate
        raise InfeasibleDesign(f"internal: the kept table breaks (10) on the fresh data ({keep})")
    worst = float(np.max(lhs_kept[out])) if out.any() else None
    worst_d = int(d_kept[out][np.argmax(lhs_kept[out])]) if out.any() else None

    def listed(a: np.ndarray) -> list[float | None]:
        return [None if math.isnan(v) else float(v) for v in a]

    oos = {
        "statistics": statistics,
        "design_deadzone": dz0,
        "deadzone": new_dz,
        "displacement": [int(d) for d in d_kept],
        "lhs": listed(lhs_kept),
        "lower": listed(lo[cut]),
        "upper": listed(hi[cut]),
        "n": [None if abs(int(d)) <= dz0 else int(k) for d, k in zip(d_kept, n[cut], strict=True)],
        "shape_id": [s for s, k in zip(label, cut, strict=True) if k],
        "worst": worst,
        "worst_displacement": worst_d,
        "broken": broken,
        **(
            {"bracketed": [int(d) for d, m in zip(d_kept, fresh.bracketed[cut], strict=True) if m]}
            if bracket
            else {}
        ),
        "choices": choices,
        "kept": keep,
        "input_sha256": sha,
    }
    doc = table.to_dict()
    oos["nodes_sha256"] = nodes_sha256(doc["nodes"])
    doc["deadzone"] = new_dz
    doc["range"] = new_rng
    doc["max_pulses"] = chosen["max_pulses"]
    if new_rng < rng:
        doc["certificate"] = _cut_certificate(doc["certificate"], new_rng)
    doc["out_of_sample"] = oos
    doc["provenance"]["validation_sha256"] = sha
    certified = ControllerTable(doc)
    design_lhs = [np.nan if v is None else v for v in table.certificate["lhs"]]
    frame = pd.DataFrame(
        {
            "displacement": d_all,
            "lhs_design": np.asarray(design_lhs, dtype=np.float64),
            "lhs": lhs,
            "lower": lo,
            "upper": hi,
            "n": n,
            "shape_id": label,
        }
    )
    return Certified(certified, frame, dz0, broken, rng, choices, keep)


callable_as(__name__, certify)  # toolkit.certify(...) is toolkit.certify.certify(...)


class FieldCheck:
    """Does a table still hold on the rig as it is today: condition (10) from operation logs.

    Attributes
    ----------
    table : ControllerTable
        The table checked.
    frame : pandas.DataFrame
        One row per d outside the deadzone within the range: displacement d [counts], n (field
        experiments of the pulse emitted for d; 0 where operation never emitted it), lower and
        upper (their raw extremes) [counts], lhs (the left-hand side of (10) on them, NaN where
        n is 0), lhs_table (the table's own out-of-sample left-hand side, or its design-time one
        when it carries no out-of-sample certificate), holds (lhs < alpha; None where n is 0),
        holds_table.
    broken : list of int
        Exercised displacements where the field data breaks (10) [counts].
    gaps : list of int
        Displacements operation never exercised: nothing is known of them from this log
        [counts].
    disagree : list of int
        Exercised displacements where the field verdict differs from the table's [counts].
    sha256 : str
        SHA-256 of the operation log's content (:func:`toolkit.io.content_sha256`).
    """

    def __init__(self, table: ControllerTable, frame: pd.DataFrame, sha256: str) -> None:
        self.table = table
        self.frame = frame
        self.sha256 = sha256
        seen = frame["n"] > 0
        self.broken = [int(d) for d in frame.loc[seen & ~frame["lhs"].lt(table.alpha), "d"]]
        self.gaps = [int(d) for d in frame.loc[~seen, "d"]]
        verdict = frame["lhs"].lt(table.alpha)
        own = frame["lhs_table"].lt(table.alpha)
        self.disagree = [int(d) for d in frame.loc[seen & (verdict != own), "d"]]

    @property
    def holds(self) -> bool:
        """True when (10) holds at every exercised d."""
        return not self.broken

    def gap_plan(self, repeats: int = 20) -> Plan:
        """The validation plan that closes the gaps: the pulses of the d never exercised.

        Parameters
        ----------
        repeats : int
            Experiments per pulse shape [-].
        """
        return plan_validation(self.table, repeats=repeats, only=self.gaps)

    def summary(self) -> str:
        """One paragraph: the verdict, the evidence and the gaps."""
        f = self.frame
        seen = f[f["n"] > 0]
        total = len(f)
        text = (
            f"field check at alpha {self.table.alpha:g}, deadzone {self.table.deadzone}, range "
            f"{self.table.range}: {len(seen)} of {total} displacements exercised "
            f"({int(seen['n'].sum())} pulses, {int(seen['n'].min()) if len(seen) else 0}.."
            f"{int(seen['n'].max()) if len(seen) else 0} per d)"
        )
        if len(seen):
            worst = seen.loc[seen["lhs"].idxmax()]
            text += (
                f"; worst left-hand side of (10) {float(worst['lhs']):.4f} at d = {int(worst['d'])}"
            )
        if self.broken:
            text += f"; (10) BROKEN at d = {', '.join(map(str, self.broken))}"
        else:
            text += "; (10) holds at every exercised d"
        if self.disagree:
            text += (
                "; differs from the table's own certificate at d = "
                f"{', '.join(map(str, self.disagree))}"
            )
        if self.gaps:
            text += (
                f"; {len(self.gaps)} displacements never exercised: measure them with the gap plan"
            )
        return text

    def __repr__(self) -> str:
        return f"FieldCheck({self.summary()})"


def field_check(
    controller: ControllerTable | str | os.PathLike[str],
    log: Any,
    *,
    tolerance: float = BLEND_TOLERANCE,
    bag: BagOptions | None = None,
) -> FieldCheck:
    """Condition (10) recomputed from operation logs: the pulses the controller applied at work.

    Every pulse the exported controller applies is an experiment from rest (its error is the d
    whose pulse it is), so an operation log is a validation log of the d that operation
    exercised. Unlike :func:`certify` it need not cover every d: the displacements it lacks are
    reported as gaps (:meth:`FieldCheck.gap_plan` plans them), and no table is written.

    Parameters
    ----------
    controller : ControllerTable or path
        The table in operation (``certified.json``).
    log : path or table
        Experiments of operation: a Parquet log, a table, or a ROS bag (with ``bag``), read as
        :func:`certify` reads a validation log.
    tolerance : float
        Per-sample tolerance matching emitted and logged pulses [N·m].
    bag : BagOptions, optional
        Topics, joint and counts per revolution [counts/rev] when ``log`` is a ROS bag.

    Returns
    -------
    FieldCheck
        The verdict per exercised d, the breaks, the gaps and where the field verdict differs
        from the table's own certificate.
    """
    table = as_controller(controller)
    shapes, sha = load_validation(log, table.sample_period, "raw", bag)
    fresh = fresh_bounds(table, shapes, tolerance)
    d_all, lhs, lo, hi, n = fresh.d, fresh.lhs, fresh.lower, fresh.upper, fresh.n
    own = table.out_of_sample or table.certificate
    own_lhs = dict(zip(own["displacement"], own["lhs"], strict=True))
    out = np.abs(d_all) > table.deadzone
    frame = pd.DataFrame(
        {
            "d": d_all[out],
            "n": n[out],
            "lower": lo[out],
            "upper": hi[out],
            "lhs": lhs[out],
            "lhs_table": [
                np.nan if own_lhs.get(int(d)) is None else float(own_lhs[int(d)])
                for d in d_all[out]
            ],
        }
    )
    frame["holds"] = [
        None if k == 0 else bool(v < table.alpha)
        for k, v in zip(frame["n"], frame["lhs"], strict=True)
    ]
    frame["holds_table"] = frame["lhs_table"].lt(table.alpha)
    return FieldCheck(table, frame, sha)
