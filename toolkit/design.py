"""Condition (10), the node graph, the minimal node set, the deadzone and Corollary 2.1.

The paper (section 3) picks the interpolation nodes of the fuzzy-logic controller by hand and checks
the stability margin by eye (Fig. 7b). Here the node set is computed, and proved:

* **Condition (10).** For a desired displacement d the controller emits the weighted sum of the two
  bracketing nodes' pulses (eq. 13). With displacement bounds [lower, upper] of that emitted pulse
  and the midrange centre, the left-hand side of (10) is
  ``(scatter + |centre − d|)/|d| = max(upper − d, d − lower)/|d|``; (10) holds where it is below α.
  The bounds are the ``inflated`` ones of the response table by default (they account for the
  number of repeats), the ``raw`` extremes, or the ``fitted`` envelopes.
* **Pulses between measured amplitudes.** Blending two rectangular nodes of the same duration (or a
  node with the zero pulse) emits a rectangular pulse of the interpolated amplitude, computed in
  float32 exactly as the runtime does. Its bounds are the linear interpolation of the bounds of the
  two neighbouring measured amplitudes (``between="linear"``), or, conservatively, their hull
  (``between="hull"``: by monotonicity of displacement in amplitude the displacement lies within
  [min(lower), max(upper)] of the neighbours). A measured amplitude is used as measured.
* **Blends across durations** emit a two-level pulse never measured in a rectangular campaign. Such
  a segment is accepted only with evidence: a ``general`` row of the response table whose torque
  samples match the emitted pulse within ``blend_tolerance`` for every integer d it serves outside
  the deadzone. ``toolkit plan`` writes the blends worth measuring.
* **The node graph.** Candidate nodes (every measured rectangular shape, and with fitted statistics
  amplitudes between them on a stated step; the zero pulse as a node of every duration) have the
  rounded centre of their pulse as displacement (integer counts, as in the runtime). Per direction,
  sorted by |displacement|, a segment i -> k is valid when (10) holds for every integer d it serves
  with deadzone < |d| <= range: the blends strictly between the nodes and node k's own pulse at d_k.
  A terminal edge k -> sink checks node k's pulse alone for d beyond it up to the range (the
  paper's μ_1 = μ_J = 1 outside the nodes). A minimal node set is a shortest path from the zero node
  to the sink: an exact dynamic programme. Among minimal sets the largest worst-case margin
  (lexicographic: node count, then the bottleneck max of the left-hand side, then its sum).
* **Deadzone.** No pulse for ``|e| <= deadzone``; (10) is checked for ``|d| > deadzone``.
  ``deadzone="auto"`` is the smallest deadzone at which a design exists at α (a minimax path).
* **Corollary 2.1.** ``max_pulses = Integer[(ln Δo − ln Θ*)/ln α] + 1`` (floor), with
  Δo = max(deadzone, 1): errors are integers, so |e| < 1 means e = 0.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

import toolkit
from toolkit._stage import callable_as
from toolkit.controller import SCHEMA_VERSION, ControllerTable, TableDocument, float32_list
from toolkit.errors import DataError, InfeasibleDesign, UsageError
from toolkit.io import read_parquet_hashed
from toolkit.schemas import RESPONSE_COLUMNS, conform

STATISTICS = ("inflated", "raw", "fitted")
"""Which displacement bounds the design uses."""
BOUND_COLUMNS = {
    "inflated": ("lower", "upper"),
    "raw": ("min", "max"),
    "fitted": ("fit_lower", "fit_upper"),
}
BETWEEN = ("linear", "hull")
TIE_BREAKS = ("margin", "none")
PULSE_PERIOD_STEP = 0.01
"""Rounding step of the pulse period derived from the settling times [s]."""
BLEND_TOLERANCE = 1e-4
"""Largest per-sample difference between an emitted and a measured general pulse [N·m]."""
SNAP = 1e-6
"""Relative tolerance at which an emitted float32 amplitude is a measured amplitude."""

_f32 = np.float32


# --------------------------------------------------------------------------------------------
# Condition (10) and Corollary 2.1
# --------------------------------------------------------------------------------------------
def margin(scatter: np.ndarray, centre: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """Left-hand side of condition (10) for each desired displacement.

    Parameters
    ----------
    scatter : ndarray
        Bound on the random displacement |Δθmax − Δθctr| [counts].
    centre : ndarray
        Centre displacement of the emitted pulse [counts].
    desired : ndarray
        Desired displacement Δθd, non-zero integers [counts].

    Returns
    -------
    ndarray
        (scatter + |centre − desired|) / |desired|; below alpha where (10) holds.
    """
    desired = np.asarray(desired, dtype=np.float64)
    return (np.asarray(scatter) + np.abs(np.asarray(centre) - desired)) / np.abs(desired)


def lhs_bounds(lower: np.ndarray, upper: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """Left-hand side of (10) from displacement bounds, with the midrange centre.

    Parameters
    ----------
    lower, upper : ndarray
        Bounds of the displacement of the emitted pulse [counts].
    desired : ndarray
        Desired displacement d, non-zero [counts].

    Returns
    -------
    ndarray
        max(upper − d, d − lower)/|d|, equal to (10) with centre (lower + upper)/2 and scatter
        (upper − lower)/2. NaN bounds give +inf.
    """
    d = np.asarray(desired, dtype=np.float64)
    out = np.maximum(np.asarray(upper) - d, d - np.asarray(lower)) / np.abs(d)
    return np.where(np.isnan(out), np.inf, out)


def max_pulses(alpha: float, deadzone: int, range: int) -> int:
    """Corollary 2.1: the number of pulses after which the error is within the deadzone.

    Parameters
    ----------
    alpha : float
        Convergence rate of condition (10), 0 < alpha < 1.
    deadzone : int
        Δo [counts]; 0 is read as 1 (errors are integers, so |e| < 1 means e = 0).
    range : int
        Θ*, the largest initial error [counts].

    Returns
    -------
    int
        n_o = Integer[(ln Δo − ln Θ*)/ln α] + 1, the smallest n with α**n · Θ* < Δo, computed
        exactly in rational arithmetic on the binary value of alpha (α = 0.5, Θ* = 128, Δo = 4
        gives 6, as in the paper).
    """
    dz = max(int(deadzone), 1)
    a = Fraction(float(alpha))
    x = (math.log(dz) - math.log(range)) / math.log(alpha)
    n = max(math.floor(x) + 1, 1)
    # exact correction of floating-point rounding in x: n is the least n >= 1 with a**n * Θ* < Δo
    while n > 1 and a ** (n - 1) * range < dz:
        n -= 1
    while not a**n * range < dz:
        n += 1
    return n


def _round_half_away(x: np.ndarray) -> np.ndarray:
    """Round to the nearest integer, halves away from zero (sign-symmetric)."""
    x = np.asarray(x, dtype=np.float64)
    return np.where(x >= 0, np.floor(x + 0.5), -np.floor(-x + 0.5)).astype(np.int64)


# --------------------------------------------------------------------------------------------
# Options
# --------------------------------------------------------------------------------------------
def check_alpha(alpha: Any) -> float:
    """Alpha as a float in (0, 1), or UsageError."""
    if isinstance(alpha, bool) or not isinstance(alpha, int | float | np.floating | np.integer):
        raise UsageError(f"alpha must be a number in (0, 1), not {alpha!r}")
    a = float(alpha)
    if not (math.isfinite(a) and 0.0 < a < 1.0):
        raise UsageError(f"alpha must lie in (0, 1), got {alpha!r}")
    return a


def check_count(value: Any, name: str, *, minimum: int = 0) -> int:
    """A non-negative integer count (integral floats accepted), or UsageError."""
    if isinstance(value, bool):
        raise UsageError(f"{name} must be an integer number of counts, not {value!r}")
    if isinstance(value, int | np.integer):
        v = int(value)
    elif isinstance(value, float | np.floating) and math.isfinite(value) and value == int(value):
        v = int(value)
    else:
        raise UsageError(f"{name} must be an integer number of counts, not {value!r}")
    if v < minimum:
        raise UsageError(f"{name} must be at least {minimum} counts, got {v}")
    if v > 2**23:
        raise UsageError(f"{name} must be at most 2**23 counts, got {v}")
    return v


def check_deadzone(deadzone: Any, range: int) -> int | None:
    """A deadzone option: "auto" (None), or an integer count below the range (also as text)."""
    if isinstance(deadzone, str):
        if deadzone.strip().lower() == "auto":
            return None
        try:
            deadzone = int(deadzone.strip())
        except ValueError:
            raise UsageError(
                f"deadzone must be 'auto' or an integer number of counts, not {deadzone!r}"
            ) from None
    dz = check_count(deadzone, "deadzone", minimum=0)
    if dz >= range:
        raise UsageError(f"deadzone {dz} must be below the range {range}")
    return dz


def _check_positive(value: Any, name: str, unit: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise UsageError(f"{name} must be a positive number [{unit}], not {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise UsageError(f"{name} must be a positive number [{unit}], got {value!r}")
    return v


def _check_choice(value: Any, name: str, choices: Sequence[str]) -> str:
    if value not in choices:
        raise UsageError(f"{name} must be one of {', '.join(choices)}; got {value!r}")
    return str(value)


# --------------------------------------------------------------------------------------------
# The response table
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ResponseData:
    """A response table, conformed to its schema, with its hash and metadata.

    Attributes
    ----------
    frame : pandas.DataFrame
        The rows (RESPONSE columns).
    sha256 : str
        SHA-256 of the file, or of the conformed table's Arrow IPC stream when given in memory.
    source : str or None
        Base name of the file.
    metadata : dict or None
        The ``toolkit.response`` metadata (coverage and confidence of the inflated bounds, ...).
    file : str
        Name for error messages.
    """

    frame: pd.DataFrame
    sha256: str
    source: str | None
    metadata: dict[str, Any] | None
    file: str


def _ipc_sha256(table: pa.Table) -> str:
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, table.schema) as writer:
        writer.write_table(table)
    return hashlib.sha256(sink.getvalue().to_pybytes()).hexdigest()


def _metadata(schema: pa.Schema) -> dict[str, Any] | None:
    raw = (schema.metadata or {}).get(b"toolkit.response")
    if raw is None:
        return None
    try:
        meta = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None
    return meta if isinstance(meta, dict) else None


def load_response(response: Any) -> ResponseData:
    """Read a response table: a Parquet path, a pandas DataFrame, a pyarrow Table.

    Objects with a ``table`` (pyarrow) attribute or a ``to_arrow()`` method are accepted too.

    Raises
    ------
    DataError
        Not Parquet, or a row or column that breaks the response schema.
    """
    if isinstance(response, ResponseData):
        return response
    if isinstance(response, str | os.PathLike):
        path = Path(response)
        table, sha = read_parquet_hashed(path)
        meta = _metadata(table.schema)
        table = conform(table, RESPONSE_COLUMNS, str(path))
        source: str | None = path.name
        file = str(path)
    else:
        meta = None
        if isinstance(response, pd.DataFrame):
            meta = response.attrs.get("toolkit.response")
            table = pa.Table.from_pandas(response, preserve_index=False)
        elif isinstance(response, pa.Table):
            table = response
        elif isinstance(getattr(response, "table", None), pa.Table):
            table = response.table
        elif callable(getattr(response, "to_arrow", None)):
            table = response.to_arrow()
        else:
            raise UsageError(
                f"a response table is a Parquet path, a DataFrame or a pyarrow Table, "
                f"not {type(response).__name__}"
            )
        if meta is None:
            meta = _metadata(table.schema)
        file = "<response table>"
        table = conform(table, RESPONSE_COLUMNS, file)
        sha = _ipc_sha256(table)
        source = None
    frame = table.to_pandas()
    for i, kind in enumerate(frame["kind"]):
        if kind not in ("rectangular", "general"):
            raise DataError(f"unknown kind {kind!r}", file=file, column="kind", row=i)
    return ResponseData(frame=frame, sha256=sha, source=source, metadata=meta, file=file)


@dataclass
class _Grid:
    """Bounds of rectangular pulses of one duration against amplitude (sorted)."""

    samples: int
    amplitude: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    shape: np.ndarray  # index into ResponseModel.shape_ids, -1 for the inserted zero pulse

    def lookup(self, q: np.ndarray, between: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bounds at amplitudes ``q`` [N·m]: (lower, upper, shape index or -1); NaN outside."""
        a = self.amplitude
        m = len(a)
        q64 = np.asarray(q, dtype=np.float64)
        tol = SNAP * np.maximum(1.0, np.abs(q64))
        pos = np.searchsorted(a, q64)
        left = np.clip(pos - 1, 0, m - 1)
        right = np.clip(pos, 0, m - 1)
        dl = np.abs(q64 - a[left])
        dr = np.abs(q64 - a[right])
        near = np.where(dl <= dr, left, right)
        snapped = np.minimum(dl, dr) <= tol
        if m == 1:
            lo = np.full(q64.shape, np.nan)
            hi = np.full(q64.shape, np.nan)
        else:
            i = np.clip(np.searchsorted(a, q64, side="right") - 1, 0, m - 2)
            if between == "linear":
                t = np.clip((q64 - a[i]) / (a[i + 1] - a[i]), 0.0, 1.0)
                lo = self.lower[i] + t * (self.lower[i + 1] - self.lower[i])
                hi = self.upper[i] + t * (self.upper[i + 1] - self.upper[i])
            else:
                lo = np.minimum(self.lower[i], self.lower[i + 1])
                hi = np.maximum(self.upper[i], self.upper[i + 1])
        lo = np.where(snapped, self.lower[near], lo)
        hi = np.where(snapped, self.upper[near], hi)
        outside = ((q64 < a[0] - tol) | (q64 > a[-1] + tol)) & ~snapped
        lo = np.where(outside, np.nan, lo)
        hi = np.where(outside, np.nan, hi)
        shape = np.where(snapped, self.shape[near], -1)
        return lo, hi, shape


@dataclass(frozen=True)
class PulseBounds:
    """Statistics of one emitted pulse, looked up in the response table.

    Attributes
    ----------
    lower, upper : float
        Displacement bounds [counts].
    amplitude : float or None
        Amplitude when the pulse is rectangular [N·m].
    duration : float
        Duration (samples times sample period) [s].
    evidence : str or None
        Shape id of the response row measured exactly as this pulse, if any.
    """

    lower: float
    upper: float
    amplitude: float | None
    duration: float
    evidence: str | None


class ResponseModel:
    """Displacement bounds of rectangular and measured general pulses, and the candidate nodes.

    Parameters
    ----------
    data : ResponseData
        The response table.
    statistics : {"inflated", "raw", "fitted"}
        Which bounds: inflated ``lower``/``upper``, raw ``min``/``max``, fitted envelopes
        (measured general pulses have no fits: with ``fitted`` they use their inflated bounds,
        or their raw extremes where those are missing).
    between : {"linear", "hull"}
        Bounds of a rectangular pulse between measured amplitudes.
    sample_period : float, optional
        Control sample period [s]; taken from the table when None.
    durations : sequence of float, optional
        Pulse durations allowed for nodes [s]; all measured when None.
    max_amplitude : float, optional
        Largest node amplitude |A| [N·m].
    amplitude_step : float, optional
        With fitted statistics: candidate amplitudes on this step between measured ones [N·m].
    blend_tolerance : float
        Per-sample tolerance matching emitted and measured general pulses [N·m].
    """

    def __init__(
        self,
        data: ResponseData,
        *,
        statistics: str = "inflated",
        between: str = "linear",
        sample_period: float | None = None,
        durations: Sequence[float] | None = None,
        max_amplitude: float | None = None,
        amplitude_step: float | None = None,
        blend_tolerance: float = BLEND_TOLERANCE,
    ) -> None:
        self.data = data
        self.statistics = _check_choice(statistics, "statistics", STATISTICS)
        self.between = _check_choice(between, "between", BETWEEN)
        self.blend_tolerance = float(blend_tolerance)
        self.max_amplitude = _check_positive(max_amplitude, "max_amplitude", "N·m")
        self.amplitude_step = _check_positive(amplitude_step, "amplitude_step", "N·m")
        if self.amplitude_step is not None and self.statistics != "fitted":
            raise UsageError(
                "amplitude_step places candidates between measured amplitudes and needs "
                "statistics='fitted'"
            )
        df = data.frame
        file = data.file
        lo_col, hi_col = BOUND_COLUMNS[self.statistics]
        self.period = self._sample_period(df, sample_period)
        self.shape_ids: list[str] = [str(s) for s in df["shape_id"]]

        is_rect = (df["kind"] == "rectangular").to_numpy() & df["amplitude"].notna().to_numpy()
        rect = [int(r) for r in np.flatnonzero(is_rect)]
        if not rect:
            raise DataError("no rectangular pulse shapes in the response table", file=file)
        dur = df["duration"].to_numpy(dtype=np.float64)
        samples = np.rint(dur / self.period).astype(np.int64)
        for r in rect:
            if abs(samples[r] * self.period - dur[r]) > 1e-6 * self.period or dur[r] < 0:
                raise DataError(
                    f"duration {dur[r]} s is not a multiple of the sample period {self.period} s",
                    file=file,
                    column="duration",
                    row=r,
                )
        rect = [r for r in rect if samples[r] > 0]
        lo_all = df[lo_col].to_numpy(dtype=np.float64, na_value=np.nan)
        hi_all = df[hi_col].to_numpy(dtype=np.float64, na_value=np.nan)
        for col, values in ((lo_col, lo_all), (hi_col, hi_all)):
            missing = [r for r in rect if np.isnan(values[r])]
            if missing and len(missing) == len(rect):
                hint = {
                    "inflated": "run ingest with inflated bounds, or use statistics='raw'",
                    "fitted": "run ingest with fits, or use statistics='raw' or 'inflated'",
                    "raw": "",
                }[self.statistics]
                raise UsageError(
                    f"{file}: column '{col}' is empty, so statistics='{self.statistics}' is "
                    f"not available; {hint}".rstrip("; ")
                )
            if missing:
                raise DataError(
                    f"value is missing (statistics='{self.statistics}')",
                    file=file,
                    column=col,
                    row=missing[0],
                )
        for r in rect:
            if lo_all[r] > hi_all[r]:
                raise DataError(
                    f"lower bound {lo_all[r]} above upper bound {hi_all[r]}",
                    file=file,
                    column=hi_col,
                    row=r,
                )
        amp_all = df["amplitude"].to_numpy(dtype=np.float64, na_value=np.nan)

        allowed = sorted({int(samples[r]) for r in rect})
        if durations is not None:
            want = []
            for tau in durations:
                t = _check_positive(tau, "durations", "s")
                n = round(t / self.period)
                if abs(n * self.period - t) > 1e-6 * self.period or n not in allowed:
                    measured = ", ".join(f"{k * self.period:g}" for k in allowed)
                    raise UsageError(
                        f"duration {tau} s is not a measured pulse duration (measured: "
                        f"{measured} s)"
                    )
                want.append(n)
            allowed = sorted(set(want))
        self.allowed_samples = allowed

        # grids per duration: every measured amplitude (the interpolation support)
        self.grids: dict[int, _Grid] = {}
        by_n: dict[int, list[int]] = {}
        for r in rect:
            by_n.setdefault(int(samples[r]), []).append(r)
        for n, rows in sorted(by_n.items()):
            rows = sorted(rows, key=lambda r: (amp_all[r], r))
            amps = amp_all[rows]
            dup = np.flatnonzero(np.diff(amps) == 0)
            if dup.size:
                raise DataError(
                    f"two rows for the same rectangular pulse (A={amps[dup[0]]} N·m, "
                    f"duration {n * self.period:g} s)",
                    file=file,
                    column="amplitude",
                    row=rows[dup[0] + 1],
                )
            a = list(amps)
            lo = list(lo_all[rows])
            hi = list(hi_all[rows])
            shp = list(rows)
            if 0.0 not in a:  # the zero pulse moves nothing
                k = int(np.searchsorted(amps, 0.0))
                a.insert(k, 0.0)
                lo.insert(k, 0.0)
                hi.insert(k, 0.0)
                shp.insert(k, -1)
            self.grids[n] = _Grid(
                n,
                np.asarray(a, dtype=np.float64),
                np.asarray(lo, dtype=np.float64),
                np.asarray(hi, dtype=np.float64),
                np.asarray(shp, dtype=np.int64),
            )

        self._build_candidates(rect, samples, amp_all)
        if self.statistics == "fitted":  # fits exist for rectangular shapes only
            gen_lo, gen_hi = (
                df["lower"].to_numpy(dtype=np.float64, na_value=np.nan),
                df["upper"].to_numpy(dtype=np.float64, na_value=np.nan),
            )
            raw_lo = df["min"].to_numpy(dtype=np.float64)
            raw_hi = df["max"].to_numpy(dtype=np.float64)
            gen_lo = np.where(np.isnan(gen_lo), raw_lo, gen_lo)
            gen_hi = np.where(np.isnan(gen_hi), raw_hi, gen_hi)
            self._build_general(df, gen_lo, gen_hi)
        else:
            self._build_general(df, lo_all, hi_all)
        settle = df["settling_time"].to_numpy(dtype=np.float64, na_value=np.nan)
        in_use = [
            r
            for r in rect
            if int(samples[r]) in allowed
            and (self.max_amplitude is None or abs(amp_all[r]) <= self.max_amplitude * (1 + SNAP))
        ]
        self._settling_rect = settle[in_use] if in_use else np.zeros(0)
        self._settling = settle
        raw_min = df["min"].to_numpy(dtype=np.float64)
        raw_max = df["max"].to_numpy(dtype=np.float64)
        # how far any measured pulse reaches (rectangular or general), per direction [counts]
        self.reach = {
            1: float(max(raw_max.max(initial=0.0), 0.0)),
            -1: float(max(-raw_min.min(initial=0.0), 0.0)),
        }
        n_rep = df["n"].to_numpy(dtype=np.int64)
        self.median_repeats = int(np.median(n_rep[rect])) if rect else 0

    # -- construction helpers -----------------------------------------------------------------
    def _sample_period(self, df: pd.DataFrame, given: float | None) -> float:
        given = _check_positive(given, "sample_period", "s")
        if given is not None:
            return given
        values = df["sample_period"].dropna().to_numpy(dtype=np.float64)
        if values.size == 0:
            raise UsageError(
                f"{self.data.file}: the response table has no sample_period; give "
                "sample_period (the control sample period [s])"
            )
        ref = float(values[0])
        bad = np.flatnonzero(np.abs(values - ref) > 1e-9 * ref)
        if bad.size:
            row = int(df.index[df["sample_period"].notna()][bad[0]])
            raise DataError(
                f"sample periods differ ({ref} s and {values[bad[0]]} s); a controller has one",
                file=self.data.file,
                column="sample_period",
                row=row,
            )
        return ref

    def _build_candidates(self, rect: list[int], samples: np.ndarray, amp: np.ndarray) -> None:
        amps: list[np.ndarray] = []
        ns: list[np.ndarray] = []
        for n in self.allowed_samples:
            g = self.grids[n]
            measured = g.amplitude[g.shape >= 0]
            cand = set(float(_f32(x)) for x in measured)
            if self.amplitude_step is not None:
                step = self.amplitude_step
                for sign in (1.0, -1.0):
                    side = measured[np.sign(measured) == sign]
                    if side.size == 0:
                        continue
                    lo_a, hi_a = float(np.min(np.abs(side))), float(np.max(np.abs(side)))
                    k = np.arange(math.ceil(lo_a / step - 1e-9), math.floor(hi_a / step + 1e-9) + 1)
                    cand.update(float(_f32(sign * x * step)) for x in k)
            values = np.array(sorted(c for c in cand if c != 0.0), dtype=np.float64)
            if self.max_amplitude is not None:
                values = values[np.abs(values) <= self.max_amplitude * (1 + SNAP)]
            amps.append(values)
            ns.append(np.full(values.size, n, dtype=np.int64))
        amp32 = np.concatenate(amps).astype(np.float32) if amps else np.zeros(0, np.float32)
        nsamp = np.concatenate(ns) if ns else np.zeros(0, np.int64)
        lo = np.empty(amp32.size)
        hi = np.empty(amp32.size)
        shape = np.empty(amp32.size, dtype=np.int64)
        for n in np.unique(nsamp):
            m = nsamp == n
            lo[m], hi[m], shape[m] = self.grids[int(n)].lookup(amp32[m], self.between)
        disp = _round_half_away((lo + hi) / 2)
        keep = (disp != 0) & np.isfinite(lo) & np.isfinite(hi)
        self.cand_amplitude = amp32[keep]
        self.cand_samples = nsamp[keep]
        self.cand_lower = lo[keep]
        self.cand_upper = hi[keep]
        self.cand_displacement = disp[keep]
        self.cand_shape = shape[keep]

    def _build_general(self, df: pd.DataFrame, lo_all: np.ndarray, hi_all: np.ndarray) -> None:
        tol = self.blend_tolerance
        rows, ms, bigm, l1s, l2s = [], [], [], [], []
        for r in np.flatnonzero((df["kind"] == "general").to_numpy()):
            t = df.at[int(r), "torque"]
            if t is None or (isinstance(t, float) and math.isnan(t)):
                continue
            t = np.asarray(t, dtype=np.float64)
            nz = np.flatnonzero(t != 0.0)
            if nz.size == 0:
                continue
            t = t[: nz[-1] + 1]
            sp = df.at[int(r), "sample_period"]
            if pd.notna(sp) and abs(float(sp) - self.period) > 1e-9 * self.period:
                continue
            if np.isnan(lo_all[r]) or np.isnan(hi_all[r]):
                continue
            off = np.flatnonzero(np.abs(t - t[0]) > tol)
            if off.size == 0:
                continue  # one level: a rectangular pulse stored as general
            m = int(off[0])
            if np.any(np.abs(t[m:] - t[m]) > tol):
                continue  # not a two-level blend of rectangular nodes
            rows.append(int(r))
            ms.append(m)
            bigm.append(len(t))
            l1s.append(t[0])
            l2s.append(t[m])
        self.gen_row = np.asarray(rows, dtype=np.int64)
        self.gen_short = np.asarray(ms, dtype=np.int64)
        self.gen_long = np.asarray(bigm, dtype=np.int64)
        self.gen_level1 = np.asarray(l1s, dtype=np.float64)
        self.gen_level2 = np.asarray(l2s, dtype=np.float64)
        self.gen_lower = lo_all[self.gen_row] if rows else np.zeros(0)
        self.gen_upper = hi_all[self.gen_row] if rows else np.zeros(0)

    # -- queries ------------------------------------------------------------------------------
    @property
    def n_candidates(self) -> int:
        """Number of candidate nodes (both directions, the zero pulse excluded)."""
        return int(self.cand_displacement.size)

    def settling_time(self, general_rows: Sequence[int] = ()) -> float | None:
        """Longest settling time of the rectangular shapes in use and given general rows [s]."""
        values = np.concatenate([self._settling_rect, self._settling[list(general_rows)]])
        values = values[np.isfinite(values)]
        return float(values.max()) if values.size else None

    def rect_bounds(self, samples: int, amplitude: np.ndarray):
        """Bounds of rectangular pulses of ``samples`` samples at float32 amplitudes [N·m]."""
        grid = self.grids.get(int(samples))
        if grid is None:
            nan = np.full(np.shape(amplitude), np.nan)
            return nan, nan.copy(), np.full(np.shape(amplitude), -1)
        return grid.lookup(np.asarray(amplitude), self.between)

    def pulse_bounds(self, torque: np.ndarray) -> PulseBounds | None:
        """Statistics of an emitted pulse given as float32 samples, or None when unknown.

        A constant pulse is rectangular (bounds at its amplitude, interpolated between measured
        amplitudes by the ``between`` rule); a two-level pulse needs a measured general row
        within ``blend_tolerance`` on every sample; anything else is unknown. Trailing zeros
        are ignored; an empty pulse (the zero pulse) moves nothing.
        """
        t = np.asarray(torque, dtype=np.float64)
        nz = np.flatnonzero(t != 0.0)
        if nz.size == 0:
            return PulseBounds(0.0, 0.0, 0.0, 0.0, None)
        t = t[: nz[-1] + 1]
        dur = len(t) * self.period
        if np.all(t == t[0]):
            lo, hi, shp = self.rect_bounds(len(t), np.array([t[0]], dtype=np.float32))
            if not (np.isfinite(lo[0]) and np.isfinite(hi[0])):
                return None
            ev = self.shape_ids[int(shp[0])] if shp[0] >= 0 else None
            return PulseBounds(float(lo[0]), float(hi[0]), float(t[0]), dur, ev)
        best: tuple[float, int] | None = None
        tol = self.blend_tolerance
        for j in np.flatnonzero(self.gen_long == len(t)):
            m = int(self.gen_short[j])
            ref = np.empty(len(t))
            ref[:m] = self.gen_level1[j]
            ref[m:] = self.gen_level2[j]
            err = float(np.max(np.abs(ref - t)))
            if err <= tol and (best is None or err < best[0]):
                best = (err, int(j))
        if best is None:
            return None
        j = best[1]
        return PulseBounds(
            float(self.gen_lower[j]),
            float(self.gen_upper[j]),
            None,
            dur,
            self.shape_ids[int(self.gen_row[j])],
        )


# --------------------------------------------------------------------------------------------
# The node graph
# --------------------------------------------------------------------------------------------
RECT, BLEND, TERMINAL, PREDICTED = 0, 1, 2, 3
EDGE_KINDS = ("rectangular", "measured blend", "terminal", "predicted blend")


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
    displacement : ndarray of int64
        Signed node displacements [counts].
    candidate : ndarray of int64
        Index into the model's candidates (-1 for the zero node).
    node_lhs : ndarray
        Left-hand side of (10) of each node's own pulse at its displacement.
    src, dst, kind : ndarray
        Edges (dst == size for terminal edges) and their kind (RECT, BLEND, TERMINAL, PREDICTED).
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
        return self.size

    @property
    def pair_start(self) -> np.ndarray:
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
        """Largest left-hand side of (10) over each edge's d with |d| > deadzone (0 if none)."""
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

    def edge_index(self) -> dict[tuple[int, int, int], int]:
        """Map (src, dst, kind) -> edge."""
        return {
            (int(s), int(t), int(k)): i
            for i, (s, t, k) in enumerate(zip(self.src, self.dst, self.kind, strict=True))
        }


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


# --------------------------------------------------------------------------------------------
# Shortest paths
# --------------------------------------------------------------------------------------------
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
    """Smallest deadzone at which a chain exists at the graph's alpha (None: none below range)."""
    v = _minimax(graph, graph.required_deadzone().astype(np.float64))
    if not math.isfinite(v):
        return None
    dz = max(int(v), 0)
    return dz if dz < graph.range else None


def smallest_alpha(graph: NodeGraph, deadzone: int) -> float:
    """Infimum of the alphas at which a chain exists at a deadzone: any larger alpha serves."""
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


# --------------------------------------------------------------------------------------------
# Diagnosis of infeasible designs
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Gap:
    """Displacements no valid segment serves at alpha.

    Attributes
    ----------
    first, last : int
        Signed interval of desired displacements [counts].
    alpha_needed : float
        Smallest alpha above which some segment serves every d of the interval.
    """

    first: int
    last: int
    alpha_needed: float


@dataclass
class Diagnosis:
    """Why no design exists, and what would help."""

    alpha: float
    deadzone: int
    gaps: list[Gap]
    alpha_min: dict[int, float]
    deadzone_min: int | None
    hints: list[str]

    def text(self) -> str:
        """The diagnosis as lines for a terminal."""
        lines = [
            f"no node set satisfies condition (10) at alpha {self.alpha:g} with deadzone "
            f"{self.deadzone}:"
        ]
        for g in self.gaps:
            span = f"d = {g.first}" if g.first == g.last else f"d in [{g.first}, {g.last}]"
            need = (
                f"any alpha above {g.alpha_needed:.4g} would serve it"
                if math.isfinite(g.alpha_needed) and g.alpha_needed < 1
                else "no alpha below 1 would serve it"
            )
            lines.append(f"  no segment serves {span}; {need}")
        for sign, a in sorted(self.alpha_min.items(), reverse=True):
            word = "positive" if sign > 0 else "negative"
            if math.isfinite(a) and a < 1:
                lines.append(f"  {word} direction: a design exists for alpha above {a:.4g}")
            else:
                lines.append(f"  {word} direction: no alpha below 1 gives a design")
        if self.hints:
            lines.append("what would help:")
            lines.extend(f"  - {h}" for h in self.hints)
        return "\n".join(lines)


def _gaps(graph: NodeGraph, deadzone: int, alpha: float) -> list[Gap]:
    w = graph.weights(deadzone)
    first, last = graph.served()
    best = np.full(graph.range + 1, np.inf)
    for e in np.argsort(-w, kind="stable"):
        a, b = max(int(first[e]), deadzone + 1), int(last[e])
        if a <= b:
            best[a : b + 1] = w[e]
    gaps: list[Gap] = []
    d = deadzone + 1
    while d <= graph.range:
        if best[d] >= alpha:
            start = d
            while d <= graph.range and best[d] >= alpha:
                d += 1
            seg = best[start:d]
            ends = sorted([graph.sign * start, graph.sign * (d - 1)])
            gaps.append(Gap(ends[0], ends[1], float(seg.max())))
        d += 1
    return gaps


def _diagnose(
    model: ResponseModel,
    graphs: dict[int, NodeGraph],
    deadzone: int,
    alpha: float,
    failing: Sequence[int],
) -> Diagnosis:
    gaps: list[Gap] = []
    alpha_min: dict[int, float] = {}
    dz_min: list[int | None] = []
    hints: list[str] = []
    for sign in failing:
        g = graphs[sign]
        gaps.extend(_gaps(g, deadzone, alpha))
        alpha_min[sign] = smallest_alpha(g, deadzone)
    for sign in (1, -1):
        dz_min.append(smallest_deadzone(graphs[sign]))
    deadzone_min = (
        None if any(v is None for v in dz_min) else max(v for v in dz_min if v is not None)
    )
    if deadzone_min is not None and deadzone_min > deadzone:
        hints.append(
            f"a larger deadzone: a design exists at alpha {alpha:g} with deadzone {deadzone_min} "
            "(deadzone='auto')"
        )
    elif deadzone_min is None:
        hints.append(
            f"no deadzone below the range {graphs[1].range} gives a design at alpha {alpha:g}"
        )
    finite = [a for a in alpha_min.values() if math.isfinite(a) and a < 1]
    if finite and len(finite) == len(alpha_min):
        hints.append(f"a larger alpha: any alpha above {max(finite):.4g} at this deadzone")
    if model.statistics == "inflated":
        raw = ResponseModel(
            model.data,
            statistics="raw",
            between=model.between,
            sample_period=model.period,
            durations=[n * model.period for n in model.allowed_samples],
            max_amplitude=model.max_amplitude,
            blend_tolerance=model.blend_tolerance,
        )
        ok = all(
            shortest_path(build_graph(raw, s, alpha=alpha, range=graphs[s].range), deadzone)
            is not None
            for s in failing
        )
        if ok:
            hints.append(
                f"more repeats: with the raw extremes a design exists, but the inflated bounds of "
                f"{model.median_repeats} repeats per shape are too wide; more repeats tighten them"
            )
        else:
            hints.append(
                "more repeats narrow the inflated bounds, but even the raw extremes give no design "
                "here"
            )
    for gap in gaps:
        sign = 1 if gap.last > 0 else -1
        g = graphs[sign]
        lo_abs, hi_abs = sorted((abs(gap.first), abs(gap.last)))
        dd = np.unique(np.abs(g.displacement))
        below = dd[dd < lo_abs]
        above = dd[dd > hi_abs]
        inside = dd[(dd >= lo_abs) & (dd <= hi_abs)]
        if inside.size == 0 and below.size and above.size:
            hints.append(
                f"finer amplitudes: no candidate pulse has a displacement between "
                f"{sign * int(below.max())} and {sign * int(above.min())} counts"
            )
        scat = (g.upper[1:] - g.lower[1:]) / 2
        near = np.abs(np.abs(g.displacement[1:]) - (lo_abs + hi_abs) / 2) <= max(hi_abs, 2)
        if near.any() and hi_abs <= max(10, g.range // 4):
            rel = float(np.min(scat[near] / np.maximum(np.abs(g.displacement[1:][near]), 1)))
            if rel >= alpha / 2:
                hints.append(
                    f"shorter pulses: near d = {gap.first}..{gap.last} the smallest relative "
                    f"scatter of any candidate is {rel:.2f}; short pulses scatter less at small "
                    "displacements (paper, Fig. 1)"
                )
        far = int(np.abs(g.displacement).max())
        if hi_abs == g.range and far < g.range:
            hints.append(
                f"pulses that reach farther: the largest candidate displacement is {sign * far} "
                f"counts, and beyond its last node the controller emits that node's pulse alone "
                f"up to the range {sign * g.range}"
            )
    hints.append(
        "measured blends: two-level pulses between durations may serve these displacements; "
        "`toolkit plan` writes the ones worth measuring"
    )
    seen: set[str] = set()
    uniq = [h for h in hints if not (h in seen or seen.add(h))]
    return Diagnosis(alpha, deadzone, gaps, alpha_min, deadzone_min, uniq)


# --------------------------------------------------------------------------------------------
# The design
# --------------------------------------------------------------------------------------------
def _pulse_period(model: ResponseModel, given: float | None, rows: Sequence[int]) -> tuple:
    if given is not None:
        return given, {"source": "given", "longest_settling_time": None, "step": None}
    t = model.settling_time(rows)
    if t is None:
        raise UsageError(
            f"{model.data.file}: no settling_time in the response table; give pulse_period "
            "(the time between pulses [s])"
        )
    step = PULSE_PERIOD_STEP
    period = round(math.ceil(t / step - 1e-9) * step, 12)
    if period <= 0:
        period = step
    return period, {"source": "settling_time", "longest_settling_time": t, "step": step}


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


def recheck(table: ControllerTable, model: ResponseModel) -> pd.DataFrame:
    """Condition (10) for every integer d in range, from the emitted pulses of a table.

    Independent of the graph: each pulse comes from the reference runtime
    (:func:`toolkit.controller.pulse`) and is looked up in the response table as a sample vector
    (:meth:`ResponseModel.pulse_bounds`).

    Returns
    -------
    pandas.DataFrame
        displacement, lhs (NaN inside the deadzone, inf when the pulse is unknown), lower, upper,
        amplitude, duration, evidence.
    """
    rows = []
    for d in range(-table.range, table.range + 1):
        if abs(d) <= table.deadzone:
            rows.append((d, np.nan, np.nan, np.nan, np.nan, np.nan, None))
            continue
        pb = model.pulse_bounds(table.pulse(d))
        if pb is None:
            rows.append((d, np.inf, np.nan, np.nan, np.nan, np.nan, None))
            continue
        lhs = float(lhs_bounds(pb.lower, pb.upper, d))
        amp = np.nan if pb.amplitude is None else pb.amplitude
        rows.append((d, lhs, pb.lower, pb.upper, amp, pb.duration, pb.evidence))
    return pd.DataFrame(
        rows,
        columns=["displacement", "lhs", "lower", "upper", "amplitude", "duration", "evidence"],
    )


def _none_if_nan(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


class Design(TableDocument):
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
        f = self.nodes
        cells = [
            ["Node"] + [str(n) for n in f["node"]],
            ["Δθ [counts]"] + [str(int(d)) for d in f["displacement"]],
            ["A [N·m]"] + [f"{a:g}" for a in f["amplitude"]],
            ["τ [ms]"] + [f"{t * 1000:g}" for t in f["duration"]],
        ]
        widths = [max(len(r[i]) for r in cells) for i in range(len(cells[0]))]
        lines = [
            "  ".join(
                c.rjust(w) if i else c.ljust(w)
                for i, (c, w) in enumerate(zip(r, widths, strict=True))
            )
            for r in cells
        ]
        return "\n".join(lines)

    def summary(self) -> str:
        """One paragraph: nodes, deadzone, max_pulses, margins."""
        return (
            f"{len(self.nodes)} nodes at alpha {self.alpha:g}, range {self.range}: deadzone "
            f"{self.deadzone} counts, max_pulses {self.max_pulses}, worst left-hand side of (10) "
            f"{self.worst:.4f} ({self.statistics} statistics, {self.candidates} candidates, "
            f"{self.segments} segments); pulse period {self.table.pulse_period:g} s"
        )

    def plot(self, ax: Any = None) -> Any:
        """The margin curve like the paper's Fig. 7b: (10) against d, the α line, the nodes.

        Parameters
        ----------
        ax : matplotlib Axes, optional
            Where to draw; a new Agg figure when None.

        Returns
        -------
        matplotlib Axes
        """
        from toolkit.plots import margin_curve

        return margin_curve(self.table, ax)

    def save_plot(self, path: str | os.PathLike[str]) -> None:
        """Write the margin curve as PNG, atomically and without a timestamp."""
        from toolkit.plots import save_png

        save_png(self.plot(), path, dpi=120)

    def __repr__(self) -> str:
        return f"Design({self.summary()})"


def response_model(
    response: Any,
    *,
    range: int,
    statistics: str,
    between: str,
    sample_period: float | None,
    durations: Sequence[float] | None,
    max_amplitude: float | None,
    amplitude_step: float | None,
    blend_tolerance: float,
) -> ResponseModel:
    """The candidate pulses of a response table, checked to reach ``range`` [counts] both ways.

    Raises
    ------
    UsageError
        When no measured pulse reaches the range in one direction.
    """
    model = ResponseModel(
        load_response(response),
        statistics=statistics,
        between=between,
        sample_period=sample_period,
        durations=durations,
        max_amplitude=max_amplitude,
        amplitude_step=amplitude_step,
        blend_tolerance=blend_tolerance,
    )
    for sign, word in ((1, "positive"), (-1, "negative")):
        if model.reach[sign] < range:
            raise UsageError(
                f"range {range} is beyond what any measured pulse reaches in the {word} direction "
                f"(largest measured displacement {model.reach[sign]:g} counts; "
                f"{model.reach[1]:g} positive, {model.reach[-1]:g} negative)"
            )
    return model


def design(
    response: Any,
    *,
    alpha: float,
    range: int,
    deadzone: int | str = "auto",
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
    """The minimal node set satisfying condition (10), with its certificate.

    Parameters
    ----------
    response : path, DataFrame or pyarrow Table
        The response table (``toolkit ingest`` output).
    alpha : float
        Convergence rate, 0 < alpha < 1.
    range : int
        Θ*, the largest error the guarantee covers [counts].
    deadzone : int or "auto"
        Δo [counts], or the smallest at which a design exists.
    statistics : {"inflated", "raw", "fitted"}
        Displacement bounds used in (10).
    durations : sequence of float, optional
        Node pulse durations allowed [s].
    max_amplitude : float, optional
        Largest node amplitude |A| [N·m].
    amplitude_step : float, optional
        With fitted statistics, candidate amplitudes on this step [N·m].
    tie_break : {"margin", "none"}
        Among minimal node sets: the largest worst-case margin, or the first.
    pulse_period : float, optional
        Time between pulses [s]; by default the longest settling time rounded up to 0.01 s.
    sample_period : float, optional
        Control sample period [s]; by default from the response table.
    between : {"linear", "hull"}
        Bounds of rectangular pulses between measured amplitudes.
    blend_tolerance : float
        Per-sample tolerance matching blends to measured general pulses [N·m].
    max_nodes : int, optional
        A node budget (the zero node included): instead of the fewest nodes, the largest
        worst-case margin of (10) with at most this many nodes, then the fewest nodes. With
        ``deadzone="auto"``, the smallest deadzone at which the budget suffices.

    Returns
    -------
    Design

    Raises
    ------
    UsageError, DataError
        Bad options or data (exit code 2).
    InfeasibleDesign
        No node set at alpha and the deadzone; ``err.diagnosis`` says why (exit code 1).
    """
    a = check_alpha(alpha)
    rng = check_count(range, "range", minimum=1)
    dz_req = check_deadzone(deadzone, rng)
    tie = _check_choice(tie_break, "tie_break", TIE_BREAKS)
    pp = _check_positive(pulse_period, "pulse_period", "s")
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
    graphs = {s: build_graph(model, s, alpha=a, range=rng) for s in (1, -1)}
    if dz_req is None:
        mins = [smallest_deadzone(graphs[s]) for s in (1, -1)]
        if any(m is None for m in mins):
            failing = [s for s, m in zip((1, -1), mins, strict=True) if m is None]
            diag = _diagnose(model, graphs, rng - 1, a, failing)
            err = InfeasibleDesign(diag.text())
            err.diagnosis = diag  # type: ignore[attr-defined]
            raise err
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
        diag = _diagnose(model, graphs, dz, a, failing)
        err = InfeasibleDesign(diag.text())
        err.diagnosis = diag  # type: ignore[attr-defined]
        raise err
    return _assemble(
        model,
        graphs,
        paths,  # type: ignore[arg-type]
        alpha=a,
        range=rng,
        deadzone=dz,
        pulse_period=pp,
        options={
            "alpha": a,
            "range": rng,
            "deadzone": "auto" if dz_req is None else dz_req,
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


def _metadata_digest(meta: dict[str, Any] | None) -> dict[str, Any] | None:
    """The parts of the response metadata a controller's provenance keeps: the schema version,
    the input files (names, rows, hashes), the centre rule, the bounds' coverage and confidence,
    the matching tolerances and the number of experiments (not the long rule texts, fits,
    checks or exclusion lists)."""
    if meta is None:
        return None
    out: dict[str, Any] = {}
    for key in ("schema_version", "files", "matching", "experiments"):
        if key in meta:
            out[key] = meta[key]
    if isinstance(meta.get("centre"), dict) and "rule" in meta["centre"]:
        out["centre"] = {"rule": meta["centre"]["rule"]}
    if isinstance(meta.get("bounds"), dict):
        b = meta["bounds"]
        out["bounds"] = {
            k: b[k] for k in ("coverage", "confidence", "window", "computed") if k in b
        }
    return out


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
    finite = [(v, d) for v, d in zip(lhs, d_all, strict=True) if v is not None]
    worst, worst_d = max(finite) if finite else (None, None)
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
    pp, rule = _pulse_period(model, pulse_period, general_rows)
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
        "worst": worst,
        "worst_displacement": None if worst_d is None else int(worst_d),
    }
    doc = {
        "schema_version": SCHEMA_VERSION,
        "alpha": alpha,
        "range": range,
        "deadzone": deadzone,
        "max_pulses": max_pulses(alpha, deadzone, range),
        "sample_period": period,
        "pulse_period": pp,
        "pulse_period_rule": rule,
        "statistics": model.statistics,
        "nodes": nodes_doc,
        "certificate": certificate,
        "provenance": {
            "input_sha256": model.data.sha256,
            "input": model.data.source,
            "toolkit_version": toolkit.__version__,
            "options": options,
            "response_metadata": _metadata_digest(model.data.metadata),
        },
    }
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
