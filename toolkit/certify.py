"""The out-of-sample certificate: condition (10) recomputed on a fresh validation log alone.

An exact search over thousands of candidate segments, each estimated from about ten repeats,
favours the cells whose repeats happened to scatter little (the winner's curse). A certificate is
only worth what it predicts on new data: ``toolkit plan --validate`` lists the pulse the controller
emits for every integer d in range, the rig measures each again, and :func:`certify` recomputes the
left-hand side of (10) for every d from those fresh measurements only, with no interpolation
(the log's shapes are exactly the emitted pulses). The fresh log played no part in the selection,
so its raw extremes are an unbiased check (``statistics="raw"``, the default); the inflated bounds
of an ingested log are available too. Where the fresh data breaks (10) the deadzone is raised to
cover the breaks (and ``max_pulses`` recomputed, Corollary 2.1), or, when that would exceed
``max_deadzone``, the certificate fails with the displacements that break it.

:func:`plan_validation` writes the validation plan; :func:`certify` reads its log.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from toolkit._checks import check_count
from toolkit._stage import callable_as
from toolkit._version import __version__
from toolkit.condition import lhs_bounds, max_pulses
from toolkit.controller import (
    ControllerTable,
    TableDocument,
    as_controller,
    strip_trailing_zeros,
    table_sha256,
)
from toolkit.design.model import BLEND_TOLERANCE
from toolkit.errors import DataError, InfeasibleDesign, UsageError
from toolkit.io import ipc_sha256, read_parquet_hashed
from toolkit.plans import Plan, PulseSet, plan_frame
from toolkit.response import as_response, from_arrow
from toolkit.schemas import EXPERIMENTS_COLUMNS, PLAN_VERSION, conform

__all__ = ["CERTIFY_STATISTICS", "Certified", "certify", "plan_validation"]

CERTIFY_STATISTICS = ("raw", "inflated")
"""Bounds of the fresh data: the raw extremes, or the inflated bounds of an ingested log."""


def plan_validation(
    controller: ControllerTable | str | os.PathLike[str], *, repeats: int = 20
) -> Plan:
    """The pulses a controller emits for every integer d in range, as a plan.

    Parameters
    ----------
    controller : ControllerTable or path
        The table to validate.
    repeats : int
        Experiments per pulse shape [-].

    Returns
    -------
    Plan
        One row per distinct emitted pulse (trailing zeros removed), as float32 torque samples
        [N·m]; ``metadata["desired"]`` lists the d each row serves [counts], both directions,
        deadzone < |d| <= range.
    """
    table = as_controller(controller)
    reps = check_count(repeats, "repeats", minimum=1)
    pulses = PulseSet()
    for d in range(-table.range, table.range + 1):
        if abs(d) > table.deadzone:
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


def _experiment_shapes(table: pa.Table, period: float, file: str) -> _Shapes:
    table = conform(table, EXPERIMENTS_COLUMNS, file)
    f = table.to_pandas()
    if f["final_position"].isna().any():
        row = int(np.flatnonzero(f["final_position"].isna().to_numpy())[0])
        raise UsageError(
            f"{file}: row {row} has no final_position (only a trajectory); run `toolkit ingest` "
            "on the validation log and certify with the response table"
        )
    disp = (f["final_position"].to_numpy(dtype=np.int64) - f["initial_position"].to_numpy()).astype(
        np.float64
    )
    vectors = []
    for i in range(len(f)):
        t = f.at[i, "torque"]
        if t is not None:
            sp = f.at[i, "sample_period"]
            if pd.notna(sp) and abs(float(sp) - period) > 1e-9 * period:
                raise DataError(
                    f"sample period {sp} s differs from the controller's {period} s",
                    file=file,
                    column="sample_period",
                    row=i,
                )
            vectors.append(strip_trailing_zeros(np.asarray(t, dtype=np.float64)))
        else:
            n = round(float(f.at[i, "duration"]) / period)
            vectors.append(strip_trailing_zeros(np.full(n, float(f.at[i, "amplitude"]))))
    mats, rows = _group(vectors)
    return _Shapes(
        mats,
        rows,
        disp,
        disp,
        np.ones(len(f), dtype=np.int64),
        [str(s) for s in f["experiment_id"]],
        pooled=True,
    )


def _load_validation(log: Any, period: float, statistics: str) -> tuple[_Shapes, str]:
    """A validation log (experiments) or its ingested response table, and its SHA-256."""
    if isinstance(log, str | os.PathLike):
        path = Path(log)
        table, sha = read_parquet_hashed(path)
        file = str(path)
    elif isinstance(log, pd.DataFrame):
        table = pa.Table.from_pandas(log, preserve_index=False)
        file, sha = "<validation log>", ""
    elif isinstance(log, pa.Table):
        table, file, sha = log, "<validation log>", ""
    elif callable(getattr(log, "to_arrow", None)):
        table, file, sha = log.to_arrow(), "<validation log>", ""
    else:
        raise UsageError(f"a validation log is a Parquet path or a table, not {type(log).__name__}")
    names = set(table.column_names)
    if "shape_id" in names and "centre" in names:
        if sha:  # a file: checked as read_response checks it, without reading it again
            data = from_arrow(table, file=file, sha256=sha, source=Path(file).name)
        else:
            data = as_response(table)
        shapes = _response_shapes(data.table.reset_index(drop=True), period, statistics, file)
        return shapes, sha or data.sha256
    if "experiment_id" in names:
        if statistics != "raw":
            raise UsageError(
                "inflated bounds need an ingested log: run `toolkit ingest` on the validation "
                "log, or certify with statistics='raw'"
            )
        shapes = _experiment_shapes(table, period, file)
        return shapes, sha or ipc_sha256(table)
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
        The certified table: deadzone and ``max_pulses`` raised where the fresh data needs it,
        ``out_of_sample`` beside the design-time ``certificate``.
    certificate : pandas.DataFrame
        displacement d [counts], lhs_design (design-time left-hand side of (10)), lhs (fresh
        data), lower, upper [counts], n (fresh repeats), shape_id.
    design_deadzone : int
        The deadzone of the design [counts].
    broken : list of int
        Displacements outside the design deadzone where the fresh data breaks (10).
    """

    def __init__(
        self,
        table: ControllerTable,
        certificate: pd.DataFrame,
        design_deadzone: int,
        broken: list[int],
    ) -> None:
        self.table = table
        self.certificate = certificate
        self.design_deadzone = design_deadzone
        self.broken = broken

    deadzone = property(lambda self: self.table.deadzone, doc="Certified deadzone [counts].")
    max_pulses = property(lambda self: self.table.max_pulses, doc="n_o of Corollary 2.1.")

    @property
    def worst(self) -> float:
        """Largest fresh left-hand side of (10) outside the certified deadzone."""
        c = self.certificate
        out = c.loc[c["displacement"].abs() > self.deadzone, "lhs"].to_numpy(dtype=np.float64)
        return float(np.max(out)) if out.size else float("nan")

    def summary(self) -> str:
        """One paragraph for the terminal."""
        c = self.certificate
        design_out = c.loc[c["displacement"].abs() > self.design_deadzone, "lhs_design"]
        text = (
            f"out-of-sample certificate: worst left-hand side of (10) {self.worst:.4f} on fresh "
            f"data (design-time {float(design_out.max()):.4f}) at alpha {self.table.alpha:g}; "
            f"deadzone {self.design_deadzone} -> {self.deadzone} counts, max_pulses "
            f"{self.max_pulses}"
        )
        if self.broken:
            text += f"; fresh data broke (10) at d = {', '.join(map(str, self.broken))}"
        return text

    def __repr__(self) -> str:
        return f"Certified({self.summary()})"


def certify(
    controller: ControllerTable | str | os.PathLike[str],
    experiments_response: Any,
    *,
    statistics: str = "raw",
    max_deadzone: int | None = None,
    tolerance: float = BLEND_TOLERANCE,
) -> Certified:
    """Recompute condition (10) for every d on a fresh validation log of the emitted pulses.

    Parameters
    ----------
    controller : ControllerTable or path
        The designed table (``controller.json``).
    experiments_response : path or table
        The validation log: the experiments of ``toolkit plan --validate`` (raw displacements
        final − initial), or their response table after ``toolkit ingest``.
    statistics : {"raw", "inflated"}
        Bounds of the fresh data: the raw extremes, or the inflated bounds (ingested log only).
    max_deadzone : int, optional
        Largest deadzone the certificate may raise to [counts]; by default below the range.
    tolerance : float
        Per-sample tolerance matching emitted and logged pulses [N·m].

    Returns
    -------
    Certified

    Raises
    ------
    DataError
        The log lacks the pulse emitted for some d (the message lists them).
    InfeasibleDesign
        The fresh data breaks (10) beyond ``max_deadzone``: the message lists the d.
    """
    table = as_controller(controller)
    if statistics not in CERTIFY_STATISTICS:
        raise UsageError(f"statistics must be raw or inflated, got {statistics!r}")
    if max_deadzone is not None:
        if isinstance(max_deadzone, bool) or not isinstance(max_deadzone, int | np.integer):
            raise UsageError(f"max_deadzone must be an integer number of counts: {max_deadzone!r}")
        if max_deadzone < 0:
            raise UsageError(f"max_deadzone must not be negative: {max_deadzone}")
    shapes, sha = _load_validation(experiments_response, table.sample_period, statistics)
    rng, dz0, alpha = table.range, table.deadzone, table.alpha
    d_all = np.arange(-rng, rng + 1)
    lhs = np.full(d_all.size, np.nan)
    lo = np.full(d_all.size, np.nan)
    hi = np.full(d_all.size, np.nan)
    n = np.zeros(d_all.size, dtype=np.int64)
    label: list[str | None] = [None] * d_all.size
    missing: list[int] = []
    for j, d in enumerate(d_all):
        d = int(d)
        if abs(d) <= dz0:
            continue
        rows = shapes.match(table.pulse(d), tolerance)
        if rows.size == 0:
            missing.append(d)
            continue
        lo[j] = float(np.min(shapes.lower[rows]))
        hi[j] = float(np.max(shapes.upper[rows]))
        n[j] = int(shapes.n[rows].sum())
        label[j] = shapes.label[int(rows[0])] if not shapes.pooled else None
        lhs[j] = float(lhs_bounds(lo[j], hi[j], d))
    if missing:
        shown = ", ".join(map(str, missing[:12])) + (" ..." if len(missing) > 12 else "")
        raise DataError(
            f"the validation log has no experiments of the pulse emitted for {len(missing)} "
            f"displacement(s): d = {shown}; measure `toolkit plan --validate` first"
        )
    broken = [int(d) for d, v in zip(d_all, lhs, strict=True) if not math.isnan(v) and v >= alpha]
    new_dz = max([dz0] + [abs(d) for d in broken])
    limit = rng - 1 if max_deadzone is None else min(int(max_deadzone), rng - 1)
    if new_dz > limit:
        shown = ", ".join(map(str, broken[:24])) + (" ..." if len(broken) > 24 else "")
        raise InfeasibleDesign(
            f"the fresh data breaks condition (10) at alpha {alpha:g} for {len(broken)} "
            f"displacement(s), d = {shown}; covering them needs a deadzone of {new_dz} counts, "
            f"beyond the largest allowed ({limit}); redesign with more repeats per shape (wider "
            "inflated bounds), a node budget for more margin (max_nodes), or a larger alpha"
        )
    out = np.abs(d_all) > new_dz
    worst = float(np.max(lhs[out])) if out.any() else None
    worst_d = int(d_all[out][np.argmax(lhs[out])]) if out.any() else None

    def listed(a: np.ndarray) -> list[float | None]:
        return [None if math.isnan(v) else float(v) for v in a]

    oos = {
        "statistics": statistics,
        "design_deadzone": dz0,
        "deadzone": new_dz,
        "displacement": [int(d) for d in d_all],
        "lhs": listed(lhs),
        "lower": listed(lo),
        "upper": listed(hi),
        "n": [None if abs(int(d)) <= dz0 else int(k) for d, k in zip(d_all, n, strict=True)],
        "shape_id": label,
        "worst": worst,
        "worst_displacement": worst_d,
        "broken": broken,
        "input_sha256": sha,
    }
    doc = table.to_dict()
    doc["deadzone"] = new_dz
    doc["max_pulses"] = max_pulses(alpha, new_dz, rng)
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
    return Certified(certified, frame, dz0, broken)


callable_as(__name__, certify)  # toolkit.certify(...) is toolkit.certify.certify(...)
