"""Pulse shapes for identification campaigns: the paper's grids and Parquet plans of any shape.

A shape is either rectangular (amplitude A for duration tau, the paper's Q(t)) or a general shape
given as torque samples, zero-order held at a sample period. Grids and plans are checked against
the rig before anything is simulated (``check_shapes``): a duration that is not a whole number of
sample periods, or a torque beyond the amplifier's saturation, is refused with a clear error.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from toolkit import plans
from toolkit.errors import DataError, UsageError
from toolkit.sim.rig import Rig

__all__ = [
    "GRIDS",
    "TABLE_1",
    "PulseShape",
    "check_shapes",
    "grid_shapes",
    "read_plan",
    "rectangular",
]

GRIDS = ("paper", "fine")

# Table 1 of the paper: the families of the detailed exploratory experiments, as
# (duration [s], first amplitude [N·m], last amplitude [N·m]).
TABLE_1: tuple[tuple[float, float, float], ...] = (
    (0.005, 7.0, 20.0),
    (0.001, 8.0, 13.0),
    (0.003, -11.0, -8.0),
    (0.009, -20.0, -8.0),
)


@dataclass(frozen=True)
class PulseShape:
    """One pulse shape to apply from rest.

    Parameters
    ----------
    amplitude : float or None
        Amplitude A of a rectangular pulse [N·m]; None for a general shape.
    duration : float or None
        Duration tau of a rectangular pulse [s]; None for a general shape.
    torque : tuple of float or None
        Torque samples of a general shape, one per ``sample_period`` [N·m].
    sample_period : float or None
        Hold time of each torque sample [s]; required with ``torque``.
    repeats : int or None
        Number of experiments with this shape; None takes the campaign's ``reps``.
    origin : str or None
        Where the shape came from (``file`` row ``n``), for error messages.
    """

    amplitude: float | None = None
    duration: float | None = None
    torque: tuple[float, ...] | None = None
    sample_period: float | None = None
    repeats: int | None = None
    origin: str | None = None

    @property
    def rectangular(self) -> bool:
        """True for a rectangular pulse given by amplitude and duration."""
        return self.torque is None

    def samples(self, sample_period: float) -> np.ndarray:
        """The commanded torque per control sample of ``sample_period`` [N·m].

        Parameters
        ----------
        sample_period : float
            The rig's control sample period [s]; a rectangular pulse's duration and a general
            shape's sample period must be whole multiples of it.

        Returns
        -------
        ndarray
            One torque per control sample [N·m]; a general shape's samples are each held for
            ``self.sample_period / sample_period`` control samples.

        Raises
        ------
        UsageError
            If the shape does not fit a whole number of control samples.
        """
        if self.rectangular:
            assert self.amplitude is not None and self.duration is not None
            n = _whole_samples(self.duration, sample_period, what="duration")
            return np.full(n, float(self.amplitude))
        assert self.torque is not None and self.sample_period is not None
        k = _whole_samples(self.sample_period, sample_period, what="sample_period")
        if k < 1:
            raise UsageError(
                f"sample_period {self.sample_period} s is shorter than the rig's control sample "
                f"period {sample_period} s"
            )
        return np.repeat(np.asarray(self.torque, dtype=np.float64), k)


def _whole_samples(span: float, sample_period: float, *, what: str) -> int:
    ratio = span / sample_period
    n = round(ratio) if math.isfinite(ratio) else 0  # round(inf) raises OverflowError
    if not math.isfinite(ratio) or abs(ratio - n) > 1e-6:
        raise UsageError(
            f"{what} {span:g} s is not a whole number of sample periods ({sample_period:g} s)"
        )
    return int(n)


def rectangular(amplitudes: Sequence[float], durations: Sequence[float]) -> list[PulseShape]:
    """All rectangular shapes of the given amplitudes [N·m] and durations [s].

    Ordered by amplitude, then duration, both in the order given.

    Parameters
    ----------
    amplitudes : sequence of float
        Pulse amplitudes A [N·m].
    durations : sequence of float
        Pulse durations tau [s].
    """
    return [
        PulseShape(amplitude=float(a), duration=float(d)) for a in amplitudes for d in durations
    ]


def _steps(first: float, last: float, step: float) -> list[float]:
    n = round((last - first) / step)
    if n < 0 or abs(first + n * step - last) > 1e-9 * max(1.0, abs(last)):
        raise UsageError(f"range {first:g}..{last:g} is not a whole number of steps of {step:g}")
    return [round(first + i * step, 12) for i in range(n + 1)]


def grid_shapes(
    name: str,
    *,
    durations: Sequence[float] | None = None,
    amplitude_step: float | None = None,
    max_amplitude: float = 20.0,
) -> list[PulseShape]:
    """The identification grids of the paper.

    Parameters
    ----------
    name : {"paper", "fine"}
        ``paper``: section 4.2, amplitudes -20..20 N·m in steps of 1 N·m times durations 0..10 ms
        in steps of 1 ms (451 shapes). ``fine``: the detailed families of Table 1 (5 ms at
        7..20 N·m, 1 ms at 8..13, 3 ms at -11..-8, 9 ms at -20..-8) in amplitude steps of
        0.25 N·m; with ``durations`` given, every amplitude in ±``max_amplitude`` at each of them.
    durations : sequence of float, optional
        ``fine`` only: the durations to explore instead of Table 1's [s].
    amplitude_step : float, optional
        Amplitude step (default 1 N·m for ``paper``, 0.25 N·m for ``fine``) [N·m].
    max_amplitude : float
        Largest |amplitude| of the ``paper`` grid and of ``fine`` with ``durations`` [N·m].

    Raises
    ------
    UsageError
        For an unknown grid name or a step that does not divide the range.
    """
    if name == "paper":
        if durations is not None:
            raise UsageError("grid 'paper' has fixed durations 0..10 ms; use grid 'fine' or a plan")
        step = 1.0 if amplitude_step is None else float(amplitude_step)
        _positive(step, "amplitude step")
        amplitudes = _steps(-max_amplitude, max_amplitude, step)
        return rectangular(amplitudes, [round(0.001 * k, 12) for k in range(11)])
    if name == "fine":
        step = 0.25 if amplitude_step is None else float(amplitude_step)
        _positive(step, "amplitude step")
        shapes: list[PulseShape] = []
        if durations is None:
            for duration, first, last in TABLE_1:
                shapes += rectangular(_steps(first, last, step), [duration])
            return shapes
        amplitudes = _steps(-max_amplitude, max_amplitude, step)
        for duration in durations:
            if not (math.isfinite(duration) and duration >= 0):
                raise UsageError(f"duration {duration} s must be a non-negative number")
            shapes += rectangular(amplitudes, [float(duration)])
        return shapes
    raise UsageError(f"unknown grid '{name}' (known grids: {', '.join(GRIDS)})")


def _positive(value: float, what: str) -> None:
    if not (math.isfinite(value) and value > 0):
        raise UsageError(f"{what} must be positive, got {value}")


def read_plan(path: str | Path) -> list[PulseShape]:
    """The pulse shapes of a Parquet plan (read and checked by :func:`toolkit.plans.read_plan`).

    A row with torque samples is a general shape, unless it also gives the same pulse as
    amplitude and duration: it is then simulated and logged as rectangular. A null or absent
    ``repeats`` takes the campaign's ``reps``.

    Parameters
    ----------
    path : str or path
        The plan's Parquet file (``toolkit plan`` output).

    Returns
    -------
    list of PulseShape
        One per row, in row order; each shape's ``origin`` names the file and the row.

    Raises
    ------
    DataError
        Naming the file, the column and the row of anything malformed, or an empty plan.
    """
    frame = plans.read_plan(path).frame
    if len(frame) == 0:
        raise DataError("the plan has no rows", file=str(path))
    shapes = []
    for row, r in enumerate(frame.itertuples(index=False)):
        repeats = None if pd.isna(r.repeats) else int(r.repeats)
        origin = f"{path} row {row}"
        if pd.notna(r.amplitude):
            shape = PulseShape(
                amplitude=float(r.amplitude),
                duration=float(r.duration),
                repeats=repeats,
                origin=origin,
            )
        else:
            shape = PulseShape(
                torque=tuple(float(v) for v in r.torque),
                sample_period=float(r.sample_period),
                repeats=repeats,
                origin=origin,
            )
        shapes.append(shape)
    return shapes


def check_shapes(rig: Rig, shapes: Sequence[PulseShape]) -> list[np.ndarray]:
    """The control samples of every shape on ``rig``, refusing shapes the rig cannot apply.

    Parameters
    ----------
    rig : Rig
        The rig.
    shapes : sequence of PulseShape
        The shapes.

    Returns
    -------
    list of ndarray
        Commanded torque per control sample of each shape [N·m].

    Raises
    ------
    UsageError
        For a grid shape that is not a whole number of sample periods, lasts longer than the
        rig's record (``record_length``) or exceeds the saturation.
    DataError
        The same for a shape read from a plan, naming the file, column and row.
    """
    out = []
    for shape in shapes:
        column = "duration" if shape.rectangular else "sample_period"
        try:
            samples = shape.samples(rig.sample_period)
        except UsageError as err:
            _fail(shape, str(err), column)
        if samples.size > rig.record_samples:
            _fail(
                shape,
                f"a pulse of {samples.size * rig.sample_period:g} s is longer than the record of "
                f"rig '{rig.name}' ({rig.record_length:g} s, control.record_length), within "
                "which every pulse must end and the joint come to rest (a duration in ms given "
                "in s?)",
                column,
            )
        peak = float(np.max(np.abs(samples))) if samples.size else 0.0
        if peak > rig.max_torque:
            _fail(
                shape,
                f"torque {peak:g} N·m exceeds the saturation of rig '{rig.name}' "
                f"({rig.max_torque:g} N·m)",
                "amplitude" if shape.rectangular else "torque",
            )
        out.append(samples)
    return out


def _fail(shape: PulseShape, message: str, column: str) -> None:
    if shape.origin is None:
        raise UsageError(message)
    file, _, row = shape.origin.rpartition(" row ")
    raise DataError(message, file=file, column=column, row=int(row))
