"""The random friction of the surface asperities: a seeded, smooth, position-dependent field.

The paper (footnote 3) attributes the scatter of small displacements to "random friction, generated
by the surface asperities, which is position dependent and changes every 1e-7 m". The simulator
models it as a multiplicative factor ``1 + roughness * rho(theta)`` on the friction levels, where
``rho`` is bounded in [-1, 1]: independent uniform values at knots spaced one correlation length
apart around the whole revolution (so the surface repeats every turn, as a real joint does),
joined by a C1 smoothstep between knots.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

__all__ = ["Surface"]


@lru_cache(maxsize=8)
def _knots(seed: int, count: int) -> np.ndarray:
    rng = np.random.default_rng([int(seed), 0x5A2F])
    values = rng.uniform(-1.0, 1.0, size=count + 1)
    values[count] = values[0]  # the revolution closes on itself
    values.setflags(write=False)
    return values


class Surface:
    """The random friction field of one rig's surface.

    Parameters
    ----------
    seed : int
        Seed of the field (the preset's ``random.surface_seed``) [-].
    correlation_length : float
        Nominal distance between independent field values [rad]; rounded so that a whole number
        of knots fits in one revolution.
    """

    def __init__(self, seed: int, correlation_length: float) -> None:
        self.count = max(1, round(2.0 * math.pi / correlation_length))
        self.spacing = 2.0 * math.pi / self.count
        self.knots = _knots(int(seed), self.count)

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        """The field rho at angles ``theta`` [rad], values in [-1, 1] [-]."""
        x = np.asarray(theta, dtype=np.float64) / self.spacing
        i = np.floor(x)
        f = x - i
        idx = np.mod(i.astype(np.int64), self.count)
        k0 = self.knots[idx]
        return k0 + (self.knots[idx + 1] - k0) * (f * f * (3.0 - 2.0 * f))
