"""The response model of the design: displacement bounds of any pulse the runtime can emit.

Blending two rectangular nodes of the same duration (or a node with the zero pulse) emits a
rectangular pulse of the interpolated amplitude, computed in float32 exactly as the runtime does.
Its bounds are the linear interpolation of the bounds of the two neighbouring measured amplitudes
(``between="linear"``), or, conservatively, their hull (``between="hull"``: by monotonicity of
displacement in amplitude the displacement lies within [min(lower), max(upper)] of the
neighbours). A measured amplitude is used as measured. A two-level pulse is known only when a
measured general pulse matches it within ``blend_tolerance`` on every sample. The bounds are the
``inflated`` ones of the response table by default, the ``raw`` extremes, or the ``fitted``
envelopes. :class:`ResponseModel` also lists the candidate nodes: every measured rectangular shape
(and with fitted statistics amplitudes between them on a stated step).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from toolkit._checks import MAX_PULSE_SAMPLES, check_choice, check_positive
from toolkit.condition import round_half_away
from toolkit.controller import MAX_TORQUE, strip_trailing_zeros
from toolkit.errors import DataError, InfeasibleDesign, UsageError
from toolkit.response import Response, as_response

__all__ = [
    "BETWEEN",
    "BLEND_TOLERANCE",
    "BOUND_COLUMNS",
    "SNAP",
    "STATISTICS",
    "PulseBounds",
    "ResponseModel",
    "response_model",
]

STATISTICS = ("inflated", "raw", "fitted")
"""Which displacement bounds the design uses."""
BOUND_COLUMNS = {
    "inflated": ("lower", "upper"),
    "raw": ("min", "max"),
    "fitted": ("fit_lower", "fit_upper"),
}
"""The response columns of each choice of bounds: (lower, upper)."""
BETWEEN = ("linear", "hull")
"""Rules for the bounds of a rectangular pulse between measured amplitudes."""
BLEND_TOLERANCE = 1e-4
"""Largest per-sample difference between an emitted and a measured general pulse [N·m]."""
SNAP = 1e-6
"""Relative tolerance at which an emitted float32 amplitude is a measured amplitude."""

_f32 = np.float32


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


MAX_STEP_CANDIDATES = 1000
"""Most candidate amplitudes one duration may have with ``amplitude_step`` [-].

The node graph's segments grow with the square of the candidates, and the design's time with
them: on the paper's grid a step of 0.05 N·m (800 a duration, 700,000 segments) takes 4 s and
190 MiB (1.2 GiB before the graph evaluated condition (10) in chunks), 0.025 N·m (1,600) four
times the segments; past this many the design is refused before anything is built.
"""


class ResponseModel:
    """Displacement bounds of rectangular and measured general pulses, and the candidate nodes.

    Parameters
    ----------
    data : Response
        The response table (:func:`toolkit.response.as_response`).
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
    exclude_nodes : sequence of str
        Shapes (``shape_id``) that may not be nodes; they stay evidence for the bounds of the
        pulses between measured amplitudes (a pulse on the breakaway knee, which moves one time
        and stands still the next, is no node, but it is what a blend near it does).
    """

    def __init__(
        self,
        data: Response,
        *,
        statistics: str = "inflated",
        between: str = "linear",
        sample_period: float | None = None,
        durations: Sequence[float] | None = None,
        max_amplitude: float | None = None,
        amplitude_step: float | None = None,
        blend_tolerance: float = BLEND_TOLERANCE,
        exclude_nodes: Sequence[str] = (),
    ) -> None:
        self.data = data
        self.exclude_nodes = sorted({str(s) for s in exclude_nodes})
        self.statistics = check_choice(statistics, "statistics", STATISTICS)
        self.between = check_choice(between, "between", BETWEEN)
        self.blend_tolerance = float(blend_tolerance)
        self.max_amplitude = check_positive(max_amplitude, "max_amplitude", "N·m")
        self.amplitude_step = check_positive(amplitude_step, "amplitude_step", "N·m")
        if self.amplitude_step is not None and self.statistics != "fitted":
            raise UsageError(
                "amplitude_step places candidates between measured amplitudes and needs "
                "statistics='fitted'"
            )
        df = data.table
        file = data.file
        lo_col, hi_col = BOUND_COLUMNS[self.statistics]
        self.period = self._sample_period(df, sample_period)
        self.shape_ids: list[str] = [str(s) for s in df["shape_id"]]

        is_rect = (df["kind"] == "rectangular").to_numpy() & df["amplitude"].notna().to_numpy()
        rect = [int(r) for r in np.flatnonzero(is_rect)]
        if not rect:
            raise DataError("no rectangular pulse shapes in the response table", file=file)
        dur = df["duration"].to_numpy(dtype=np.float64)
        with np.errstate(over="ignore", invalid="ignore"):  # 1e308 s at 1 ms: inf periods
            steps = dur / self.period
        self._check_samples(rect, dur, steps, given=sample_period is not None)
        whole = np.isfinite(steps) & (np.abs(steps) < 2.0**62)
        samples = np.rint(np.where(whole, steps, 0.0)).astype(np.int64)
        for r in rect:
            off = abs(samples[r] * self.period - dur[r]) > 1e-6 * self.period
            if not whole[r] or off or dur[r] < 0:
                raise DataError(
                    f"duration {dur[r]} s is not a multiple of the sample period {self.period} s",
                    file=file,
                    column="duration",
                    row=r,
                )
        amplitude = df["amplitude"].to_numpy(dtype=np.float64, na_value=np.nan)
        beyond = [r for r in rect if not abs(amplitude[r]) <= MAX_TORQUE]
        if beyond:
            raise DataError(
                f"amplitude {amplitude[beyond[0]]:g} N·m is beyond what a controller table "
                f"holds (at most 2**126 = {MAX_TORQUE:.4g} N·m, so that no blend overflows)",
                file=file,
                column="amplitude",
                row=beyond[0],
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
                t = check_positive(tau, "durations", "s")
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
    def _check_samples(
        self, rect: list[int], dur: np.ndarray, steps: np.ndarray, *, given: bool
    ) -> None:
        """Refuse, before anything is built, a pulse of more than MAX_PULSE_SAMPLES samples: a
        sample period given in the wrong unit (``--sample-period 1e-9``), or a duration."""
        many = [r for r in rect if steps[r] > MAX_PULSE_SAMPLES]  # inf too, not NaN
        if not many:
            return
        r = max(many, key=lambda k: steps[k])
        if given:
            raise UsageError(
                f"--sample-period {self.period:g} s makes the {dur[r]:g} s pulses "
                f"{steps[r]:.6g} samples long, beyond the {MAX_PULSE_SAMPLES} samples a pulse "
                "may last (MAX_PULSE_SAMPLES): give the control sample period in seconds "
                "(the paper's: 0.001)"
            )
        raise DataError(
            f"duration {dur[r]:g} s is {steps[r]:.6g} sample periods of {self.period:g} s, "
            f"beyond the {MAX_PULSE_SAMPLES} samples a pulse may last (MAX_PULSE_SAMPLES)",
            file=self.data.file,
            column="duration",
            row=r,
        )

    def _sample_period(self, df: pd.DataFrame, given: float | None) -> float:
        given = check_positive(given, "sample_period", "s")
        if given is not None:
            return given
        values = df["sample_period"].dropna().to_numpy(dtype=np.float64)
        if values.size == 0:
            raise UsageError(
                f"{self.data.file}: the response table has no sample_period; give "
                "--sample-period (sample_period=, the control sample period [s])"
            )
        positive = values > 0
        if not positive.all():
            row = int(df.index[df["sample_period"].notna()][np.flatnonzero(~positive)[0]])
            raise DataError(
                f"sample_period {values[~positive][0]} s must be positive",
                file=self.data.file,
                column="sample_period",
                row=row,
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
            cand = (
                set(float(_f32(x)) for x in measured)
                if self.amplitude_step is None
                else _stepped(measured, self.amplitude_step)
            )
            if cand is None:
                assert self.amplitude_step is not None
                fits = max(
                    _fitting_step(m.amplitude[m.shape >= 0], self.amplitude_step)
                    for m in (self.grids[k] for k in self.allowed_samples)
                )
                raise UsageError(
                    f"amplitude_step {self.amplitude_step:g} N·m places more candidates "
                    f"between {measured.min():g} and {measured.max():g} N·m at "
                    f"{n * self.period:g} s than the {MAX_STEP_CANDIDATES} a duration may "
                    "have (MAX_STEP_CANDIDATES: the node graph grows with their square); a "
                    f"step of at least {fits:g} N·m fits every duration"
                )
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
        # NaN: no bounds at that amplitude; a centre beyond int64 counts (an inflated bound of
        # 1e306 in an edited table) can serve no error either, and has no whole count
        with np.errstate(over="ignore", invalid="ignore"):
            mid = (lo + hi) / 2
            known = np.isfinite(lo) & np.isfinite(hi) & (np.abs(mid) < 2.0**62)
        disp = np.zeros(amp32.size, dtype=np.int64)
        disp[known] = round_half_away(mid[known])
        keep = (disp != 0) & known
        if self.exclude_nodes:
            ids = np.asarray([*self.shape_ids, ""], dtype=object)  # shape -1: the zero pulse
            keep &= ~np.isin(ids[shape], self.exclude_nodes)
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
            t = strip_trailing_zeros(np.asarray(t, dtype=np.float64))
            if t.size == 0:
                continue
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
        """Longest settling time of the rectangular shapes in use and given general rows [s].

        Parameters
        ----------
        general_rows : sequence of int
            Rows of the response table of measured general pulses (blends) the design emits,
            beside the rectangular shapes of the allowed durations and amplitudes.

        Returns
        -------
        float or None
            The longest finite settling time [s]; None when no shape has one.
        """
        values = np.concatenate([self._settling_rect, self._settling[list(general_rows)]])
        values = values[np.isfinite(values)]
        return float(values.max()) if values.size else None

    def rect_bounds(
        self, samples: int, amplitude: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bounds of rectangular pulses of ``samples`` samples at float32 amplitudes [N·m].

        A measured amplitude is used as measured; between measured amplitudes the bounds follow
        the ``between`` rule.

        Parameters
        ----------
        samples : int
            Pulse duration in control samples [-].
        amplitude : ndarray of float32
            Pulse amplitudes [N·m].

        Returns
        -------
        lower, upper : ndarray
            Displacement bounds [counts]; NaN outside the measured amplitudes, or for a duration
            that was not measured.
        shape : ndarray of int
            Response row (index into ``shape_ids``) of a measured amplitude, -1 otherwise.
        """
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

        Parameters
        ----------
        torque : ndarray of float32
            The emitted pulse, one torque sample per sample period [N·m].

        Returns
        -------
        PulseBounds or None
            Its displacement bounds [counts], amplitude, duration and evidence; None when the
            response table does not know the pulse.
        """
        t = strip_trailing_zeros(np.asarray(torque, dtype=np.float64))
        if t.size == 0:
            return PulseBounds(0.0, 0.0, 0.0, 0.0, None)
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


def _stepped(measured: np.ndarray, step: float) -> set[float] | None:
    """The candidate amplitudes of one duration with ``amplitude_step`` ``step`` [N·m]: the
    measured ones and the multiples of ``step`` between the weakest and strongest measured in
    each direction, as float32; None when they would be more than :data:`MAX_STEP_CANDIDATES`."""
    cand = set(float(_f32(x)) for x in measured)
    for sign in (1.0, -1.0):
        side = np.abs(measured[np.sign(measured) == sign])
        if side.size == 0:
            continue
        first = math.ceil(float(side.min()) / step - 1e-9)
        last = math.floor(float(side.max()) / step + 1e-9)
        if last - first + 1 + len(cand) > MAX_STEP_CANDIDATES:
            return None
        cand.update(float(_f32(sign * k * step)) for k in range(first, last + 1))
    return cand if len(cand) <= MAX_STEP_CANDIDATES else None


def _fitting_step(measured: np.ndarray, step: float) -> float:
    """The smallest step of three significant digits that :func:`_stepped` accepts, at least
    ``step`` [N·m] (bisected between ``step`` and the first doubling of it that fits)."""
    high = step
    while _stepped(measured, high) is None:
        high *= 2.0
    low = high / 2.0 if high > step else high
    for _ in range(40):
        mid = 0.5 * (low + high)
        low, high = (low, mid) if _stepped(measured, mid) is not None else (mid, high)
    digits = 10.0 ** (math.floor(math.log10(high)) - 2)
    shown = math.ceil(high / digits) * digits
    while _stepped(measured, float(f"{shown:.3g}")) is None:  # the figure printed must fit
        shown += digits
    return float(f"{shown:.3g}")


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
    exclude_nodes: Sequence[str] = (),
) -> ResponseModel:
    """The candidate pulses of a response table, checked to reach the range both ways.

    Parameters
    ----------
    response : path, DataFrame, pyarrow Table or Response
        The response table (:func:`toolkit.response.as_response`).
    range : int
        Θ*, the largest error the guarantee covers [counts].
    statistics, between, sample_period, durations, max_amplitude, amplitude_step, blend_tolerance
        As in :class:`ResponseModel` (sample period [s], durations [s], amplitudes [N·m],
        tolerance [N·m]).
    exclude_nodes : sequence of str
        As in :class:`ResponseModel`.

    Returns
    -------
    ResponseModel

    Raises
    ------
    InfeasibleDesign
        When no measured pulse reaches the range in one direction (exit 1: the rig does not
        reach it, whatever the options).
    """
    model = ResponseModel(
        as_response(response),
        statistics=statistics,
        between=between,
        sample_period=sample_period,
        durations=durations,
        max_amplitude=max_amplitude,
        amplitude_step=amplitude_step,
        blend_tolerance=blend_tolerance,
        exclude_nodes=exclude_nodes,
    )
    for sign, word in ((1, "positive"), (-1, "negative")):
        if model.reach[sign] < range:  # the rig, not the request: no design (exit 1)
            raise InfeasibleDesign(
                f"range {range} is beyond what any measured pulse reaches in the {word} direction "
                f"(largest measured displacement {model.reach[sign]:g} counts; "
                f"{model.reach[1]:g} positive, {model.reach[-1]:g} negative); what would help: "
                f"a range of at most {min(model.reach.values()):g} counts, or longer or stronger "
                f"pulses in the {word} direction measured"
            )
    return model
