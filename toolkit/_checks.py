"""Argument checks shared by the stages: alpha, counts, deadzones, positive numbers, choices.

Each returns the value in its canonical type or raises :class:`toolkit.errors.UsageError` with a
message that names the argument and its domain.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from toolkit.errors import UsageError

__all__ = [
    "FRACTION_INTERVALS",
    "MAX_COUNT",
    "MAX_PULSE_SAMPLES",
    "check_alpha",
    "check_choice",
    "check_count",
    "check_deadzone",
    "check_fraction",
    "check_int",
    "check_positive",
]

MAX_COUNT = 2**23
"""Largest count an option may give [counts]: node spans then stay exact in float32."""

MAX_PULSE_SAMPLES = 10_000
"""Most samples one pulse may last [samples]: a thousand times the paper's longest pulse (10
samples of 1 ms), 10 s at its 1 ms sample period. Beyond it a duration or a sample period is
in the wrong unit (a duration in ms read as s, a period of 1e-9 s); and since every pulse the
controller emits is built sample by sample (the certificate builds one per error in range, the
table lists its nodes' samples), refusing it first keeps ``ingest`` and ``design`` from running
for hours on such a log or option."""

FRACTION_INTERVALS = ("(0, 1)", "[0, 1]", "[0, 1)")
"""The intervals :func:`check_fraction` knows."""


def _is_number(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, int | float | np.integer | np.floating)


def check_alpha(alpha: Any) -> float:
    """Alpha as a float in (0, 1), or UsageError.

    Parameters
    ----------
    alpha : float
        Convergence rate of condition (10) [-].

    Returns
    -------
    float
    """
    if not _is_number(alpha):
        raise UsageError(f"alpha must be a number in (0, 1), not {alpha!r}")
    a = float(alpha)
    if not (math.isfinite(a) and 0.0 < a < 1.0):
        raise UsageError(f"alpha must lie in (0, 1), got {alpha!r}")
    return a


def check_count(value: Any, name: str, *, minimum: int = 0) -> int:
    """A non-negative integer count (integral floats accepted), or UsageError.

    Parameters
    ----------
    value : int
        The count [counts].
    name : str
        The argument's name, for the message.
    minimum : int
        Smallest value allowed [counts].

    Returns
    -------
    int
    """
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
    if v > MAX_COUNT:
        raise UsageError(f"{name} must be at most 2**23 counts, got {v}")
    return v


def check_deadzone(deadzone: Any, range: int) -> int | None:
    """A deadzone option: "auto" (None), or an integer count below the range (also as text).

    Parameters
    ----------
    deadzone : int or str
        Δo [counts], or ``"auto"``.
    range : int
        Θ*, which the deadzone must stay below [counts].

    Returns
    -------
    int or None
        The deadzone [counts]; None for ``"auto"``.
    """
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


def check_positive(value: Any, name: str, unit: str) -> float | None:
    """A positive finite number, or None when not given; UsageError otherwise.

    Parameters
    ----------
    value : float or None
        The value [unit].
    name : str
        The argument's name, for the message.
    unit : str
        Its unit, for the message (``s``, ``N·m``).

    Returns
    -------
    float or None
    """
    if value is None:
        return None
    if not _is_number(value):
        raise UsageError(f"{name} must be a positive number [{unit}], not {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise UsageError(f"{name} must be a positive number [{unit}], got {value!r}")
    return v


def check_choice(value: Any, name: str, choices: Sequence[str]) -> str:
    """One of ``choices``, or UsageError listing them.

    Parameters
    ----------
    value : str
        The value given.
    name : str
        The argument's name, for the message.
    choices : sequence of str
        The values allowed.

    Returns
    -------
    str
    """
    if value not in choices:
        raise UsageError(f"{name} must be one of {', '.join(choices)}; got {value!r}")
    return str(value)


def check_fraction(value: Any, name: str, *, interval: str = "(0, 1)") -> float:
    """A number in an interval of [0, 1], or UsageError.

    Parameters
    ----------
    value : float
        The fraction [-].
    name : str
        The argument's name, for the message.
    interval : {"(0, 1)", "[0, 1]", "[0, 1)"}
        Which ends belong to the domain.

    Returns
    -------
    float
    """
    if interval not in FRACTION_INTERVALS:
        raise ValueError(f"unknown interval {interval!r}")
    v = float(value) if _is_number(value) else math.nan
    low_ok = v > 0.0 if interval[0] == "(" else v >= 0.0
    high_ok = v < 1.0 if interval[-1] == ")" else v <= 1.0
    if not (low_ok and high_ok):
        raise UsageError(f"{name} must be a number in {interval}, got {value!r}")
    return v


def check_int(value: Any, name: str, minimum: int) -> int:
    """An integer of at least ``minimum``, or UsageError.

    Parameters
    ----------
    value : int
        The value.
    name : str
        The argument's name, for the message.
    minimum : int
        Smallest value allowed.

    Returns
    -------
    int
    """
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise UsageError(f"{name} must be an integer of at least {minimum}, got {value!r}")
    return int(value)
