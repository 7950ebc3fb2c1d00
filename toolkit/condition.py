"""The theory: condition (10) and Corollary 2.1 of the paper (section 2.3).

Theorem 2.1 bounds the error of the closed loop (7) by ``|θd − θ(n+1)| < α^n |θd − θ1|`` when
the random displacement and the controller's error are each a fraction of the error (9). In the
statistics of the exploratory experiments that is condition (10)::

    (|Δθmax − Δθctr| + |Δθctr − Δθd|) / |Δθd| < α < 1                                   (10)

and Corollary 2.1 counts the pulses after which a deadzone controller is inside its deadzone.
The design, the certificate, the controller's validation and the verification all use these
functions; nothing else in the toolkit computes either formula.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

__all__ = [
    "DEFAULT_RESERVE",
    "design_alpha",
    "lhs_bounds",
    "margin",
    "max_pulses",
    "round_half_away",
    "worst",
]

DEFAULT_RESERVE = 0.1
"""Fraction of alpha a design keeps free on its own data, for the fresh data that checks it.

A node set chosen by an exact search over thousands of segments, each estimated from ten
repeats, sits on the limit where it is tightest; fresh repeats of the emitted pulses then break
(10) there. Designing at (1 - reserve) alpha leaves that room (:func:`design_alpha`).
"""


def design_alpha(alpha: float, reserve: float) -> float:
    """The alpha a design aims at to keep a reserve below the promised alpha.

    Parameters
    ----------
    alpha : float
        The promised convergence rate of (10), 0 < alpha < 1 [-].
    reserve : float
        Fraction of alpha kept free, 0 <= reserve < 1 [-].

    Returns
    -------
    float
        (1 - reserve) alpha [-].
    """
    return float(alpha) * (1.0 - float(reserve))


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
    lower : ndarray
        Lower bound of the displacement of the emitted pulse [counts].
    upper : ndarray
        Upper bound of that displacement [counts].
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
        Convergence rate of condition (10), 0 < alpha < 1 [-].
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


def round_half_away(x: np.ndarray) -> np.ndarray:
    """Round to the nearest integer, halves away from zero (sign-symmetric).

    Parameters
    ----------
    x : ndarray
        Displacements [counts].

    Returns
    -------
    ndarray of int64
        The nearest whole counts [counts].
    """
    x = np.asarray(x, dtype=np.float64)
    # floor(|x| + 0.5) would round 0.49999999999999994 up (the sum rounds to 1.0); |x| - floor(|x|)
    # is exact in binary64, so comparing it with one half rounds every value correctly
    size = np.abs(x)
    whole = np.floor(size)
    rounded = whole + (size - whole >= 0.5)
    return np.where(x >= 0, rounded, -rounded).astype(np.int64)


def worst(lhs: list[float | None], displacement: list[int]) -> tuple[float | None, int | None]:
    """The largest left-hand side of (10) of a certificate and the d where it is reached.

    Parameters
    ----------
    lhs : list of float or None
        Left-hand side of (10) per d; None inside the deadzone [-].
    displacement : list of int
        The d of each entry [counts].

    Returns
    -------
    (float or None, int or None)
        The worst value and its d (the largest d among equal values); (None, None) when every
        entry is None.
    """
    finite = [(v, d) for v, d in zip(lhs, displacement, strict=True) if v is not None]
    return max(finite) if finite else (None, None)
