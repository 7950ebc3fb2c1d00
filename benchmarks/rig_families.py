"""Named families of rigs for a robustness benchmark: rigs nobody tuned the controller for.

Every rig is ``dataclasses.replace`` on the bundled ``paper`` preset, drawn by
:func:`draw` (family, index) from a generator seeded by both, so the same pair gives the same rig
in every process. Family ``around`` is ``draw_rig(index)`` of ``benchmarks/bench_robust.py``
(the same code, the same rigs: everything varied at once, moderately). Every other family varies
mainly its own physics, far from the preset, and keeps the rest near the paper's values: the
inertia and each friction level (static, Coulomb, viscous, both directions) times its own factor
in 0.95..1.05 (Coulomb kept at or below static), and a new random surface.

=============  ===============================================================================
family         its own physics (× = times the paper's value; log = drawn log-uniformly)
=============  ===============================================================================
around         bench_robust's draw: inertia ×0.6..1.6, static ×0.6..1.5 per direction, Coulomb
               0.35..0.85 of static, viscous ×0.5..2, Stribeck velocity ×0.5..2, breakaway
               fraction 0.5..0.95, roughness 0.05..0.25, drift 0.01..0.06
stribeck       Stribeck velocity ×0.2..5 (log), exponent 0.5..3
presliding     bristle stiffness ×0.3..3 (log), bristle damping ×0.2..5 (log)
amplifier      amplifier time constant ×0.5..6 (log)
encoder        counts_per_rev 512,000..2,048,000 (log; the brief's 256,000 narrowed, see below)
inertia        inertia ×0.3..3 (log)
asymmetric     static and Coulomb friction of each direction ×0.5..1.6, each drawn on its own
               (Coulomb capped at the static level of its direction), viscous ×0.5..2 each
rough          roughness 0.2..0.35, correlation length ×0.5..4 (log)
drift          drift 0.05..0.12
dahl           the Dahl friction law; Coulomb levels ×0.6..1.5 per direction (static raised to
               Coulomb where it falls below: unused by the law, kept consistent), bristle
               stiffness ×0.5..2 (log), bristle damping ×0.5..2 (log)
=============  ===============================================================================

Every family's rigs move at least 30 counts each way with the paper grid's largest pulse
(20 N·m for 10 ms; ``tests/test_bench_rig_families.py`` checks three per family), so a range of
128 counts is within reach of most of them and beyond a few. The encoder family is drawn from
512,000 counts per revolution up, not 256,000: a coarser encoder makes 128 counts a larger angle,
and the joint's weaker direction (counting up, 161 counts at 1,024,000) stays above 128 counts
only from about 814,000 on; down to 256,000 most rigs of the family could not reach the range.

``python benchmarks/rig_families.py`` prints each family's first rigs, their own parameters and
the reach of that pulse in both directions.
"""

from __future__ import annotations

import hashlib
import math
import sys
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from toolkit.errors import UsageError
from toolkit.sim import Rig, load_rig, rectangular, simulate_campaign

__all__ = ["FAMILIES", "KEY_PARAMETERS", "draw", "reach"]

_Draw = Callable[[np.random.Generator, Rig], dict[str, Any]]


def draw_around(index: int) -> Rig:
    """``benchmarks/bench_robust.py``'s ``draw_rig``: a rig from physical ranges around the
    paper model (seeded by its index), copied so that the rigs are the same.

    Parameters
    ----------
    index : int
        The rig's number [-].
    """
    base = load_rig("paper")
    rng = np.random.default_rng([index, 0xB0B])
    u = rng.uniform
    sp, sn = (
        base.static_friction_positive * u(0.6, 1.5),
        base.static_friction_negative * u(0.6, 1.5),
    )
    return replace(
        base,
        name=f"drawn{index:02d}",
        description="a rig drawn for bench_robust",
        inertia=base.inertia * u(0.6, 1.6),
        static_friction_positive=sp,
        static_friction_negative=sn,
        coulomb_friction_positive=sp * u(0.35, 0.85),
        coulomb_friction_negative=sn * u(0.35, 0.85),
        viscous_friction_positive=base.viscous_friction_positive * u(0.5, 2.0),
        viscous_friction_negative=base.viscous_friction_negative * u(0.5, 2.0),
        stribeck_velocity=base.stribeck_velocity * u(0.5, 2.0),
        breakaway_fraction=u(0.5, 0.95),
        roughness=u(0.05, 0.25),
        drift=u(0.01, 0.06),
        surface_seed=int(rng.integers(0, 2**31 - 1)),
    )


def _log_uniform(rng: np.random.Generator, low: float, high: float) -> float:
    """A factor drawn log-uniformly in [low, high] [-]."""
    return float(math.exp(rng.uniform(math.log(low), math.log(high))))


def _stribeck(rng: np.random.Generator, base: Rig) -> dict[str, Any]:
    return {
        "stribeck_velocity": base.stribeck_velocity * _log_uniform(rng, 0.2, 5.0),
        "stribeck_exponent": float(rng.uniform(0.5, 3.0)),
    }


def _presliding(rng: np.random.Generator, base: Rig) -> dict[str, Any]:
    return {
        "bristle_stiffness": base.bristle_stiffness * _log_uniform(rng, 0.3, 3.0),
        "bristle_damping": base.bristle_damping * _log_uniform(rng, 0.2, 5.0),
    }


def _amplifier(rng: np.random.Generator, base: Rig) -> dict[str, Any]:
    return {"amplifier_time_constant": base.amplifier_time_constant * _log_uniform(rng, 0.5, 6.0)}


def _encoder(rng: np.random.Generator, base: Rig) -> dict[str, Any]:
    return {"counts_per_rev": round(_log_uniform(rng, 512_000, 2_048_000))}


def _inertia(rng: np.random.Generator, base: Rig) -> dict[str, Any]:
    return {"inertia": base.inertia * _log_uniform(rng, 0.3, 3.0)}


def _asymmetric(rng: np.random.Generator, base: Rig) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for d in ("positive", "negative"):
        static = getattr(base, f"static_friction_{d}") * float(rng.uniform(0.5, 1.6))
        coulomb = getattr(base, f"coulomb_friction_{d}") * float(rng.uniform(0.5, 1.6))
        out[f"static_friction_{d}"] = static
        out[f"coulomb_friction_{d}"] = min(coulomb, static)
        viscous = getattr(base, f"viscous_friction_{d}") * float(rng.uniform(0.5, 2.0))
        out[f"viscous_friction_{d}"] = viscous
    return out


def _rough(rng: np.random.Generator, base: Rig) -> dict[str, Any]:
    return {
        "roughness": float(rng.uniform(0.2, 0.35)),
        "correlation_length": base.correlation_length * _log_uniform(rng, 0.5, 4.0),
    }


def _drift(rng: np.random.Generator, base: Rig) -> dict[str, Any]:
    return {"drift": float(rng.uniform(0.05, 0.12))}


def _dahl(rng: np.random.Generator, base: Rig) -> dict[str, Any]:
    paper = load_rig("paper")
    out: dict[str, Any] = {"friction_law": "dahl"}
    for d in ("positive", "negative"):
        coulomb = getattr(paper, f"coulomb_friction_{d}") * float(rng.uniform(0.6, 1.5))
        out[f"coulomb_friction_{d}"] = coulomb
        out[f"static_friction_{d}"] = max(getattr(base, f"static_friction_{d}"), coulomb)
    out["bristle_stiffness"] = base.bristle_stiffness * _log_uniform(rng, 0.5, 2.0)
    out["bristle_damping"] = base.bristle_damping * _log_uniform(rng, 0.5, 2.0)
    return out


FAMILIES: dict[str, _Draw | None] = {
    "around": None,
    "stribeck": _stribeck,
    "presliding": _presliding,
    "amplifier": _amplifier,
    "encoder": _encoder,
    "inertia": _inertia,
    "asymmetric": _asymmetric,
    "rough": _rough,
    "drift": _drift,
    "dahl": _dahl,
}
"""Family name -> its draw of its own parameters (``around``: ``draw_around``)."""

_LEVELS = tuple(
    f"{kind}_friction_{d}"
    for d in ("positive", "negative")
    for kind in ("static", "coulomb", "viscous")
)

KEY_PARAMETERS: dict[str, tuple[str, ...]] = {
    "around": ("inertia", *_LEVELS, "stribeck_velocity", "breakaway_fraction", "roughness"),
    "stribeck": ("stribeck_velocity", "stribeck_exponent"),
    "presliding": ("bristle_stiffness", "bristle_damping"),
    "amplifier": ("amplifier_time_constant",),
    "encoder": ("counts_per_rev",),
    "inertia": ("inertia",),
    "asymmetric": _LEVELS,
    "rough": ("roughness", "correlation_length"),
    "drift": ("drift",),
    "dahl": (
        "coulomb_friction_positive",
        "coulomb_friction_negative",
        "bristle_stiffness",
        "bristle_damping",
    ),
}
"""Family name -> the parameters it varies (what ``__main__`` prints)."""


def _family_key(family: str) -> int:
    """A stable 32-bit number for a family's name (the second word of its seed) [-]."""
    return int.from_bytes(hashlib.sha256(family.encode("utf-8")).digest()[:4], "big")


def draw(family: str, index: int) -> Rig:
    """Rig ``index`` of ``family``, seeded by both: the same pair gives the same rig.

    Parameters
    ----------
    family : str
        One of :data:`FAMILIES`.
    index : int
        The rig's number within the family, from 0 [-].

    Returns
    -------
    Rig
        Named ``<family><index>`` (``around``: ``drawn<index>``, as in bench_robust).

    Raises
    ------
    UsageError
        For an unknown family, naming the known ones.
    """
    if family not in FAMILIES:
        raise UsageError(f"unknown rig family {family!r} (known: {', '.join(FAMILIES)})")
    own = FAMILIES[family]
    if own is None:
        return draw_around(index)
    base = load_rig("paper")
    rng = np.random.default_rng([index, _family_key(family)])
    # Near the paper's values: inertia and every friction level within ±5 %.
    near: dict[str, Any] = {
        name: getattr(base, name) * float(rng.uniform(0.95, 1.05)) for name in ("inertia", *_LEVELS)
    }
    for d in ("positive", "negative"):
        near[f"coulomb_friction_{d}"] = min(
            near[f"coulomb_friction_{d}"], near[f"static_friction_{d}"]
        )
    base = replace(base, **near)
    changes = own(rng, base)
    changes["surface_seed"] = int(rng.integers(0, 2**31 - 1))
    return replace(
        base,
        name=f"{family}{index:02d}",
        description=f"a rig of the {family} family for the robustness benchmark",
        **changes,
    )


def reach(
    rig: Rig, *, amplitude: float = 20.0, duration: float = 0.01, reps: int = 10, seed: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """How far a rectangular pulse moves the rig, along positive and along negative torque.

    Parameters
    ----------
    rig : Rig
        The rig.
    amplitude : float
        |A| of the pulse, applied as +A and as -A; the paper grid's largest is 20 [N·m].
    duration : float
        Its duration; the paper grid's longest is 0.01 [s].
    reps : int
        Repeats of each, from random initial positions [-].
    seed : int
        The campaign's seed [-].

    Returns
    -------
    tuple of ndarray
        |displacement| of each repeat of +A, then of -A [counts].
    """
    shapes = rectangular([amplitude, -amplitude], [duration])
    table = simulate_campaign(rig, shapes, reps=reps, seed=seed)
    moved = np.abs(
        table.column("final_position").to_numpy() - table.column("initial_position").to_numpy()
    )
    return moved[:reps], moved[reps:]


def _shown(name: str, value: Any) -> str:
    """``name=value``, a float to four significant digits."""
    return f"{name}={value:.4g}" if isinstance(value, float) else f"{name}={value}"


def main(argv: list[str]) -> None:
    """Print each family's first rigs: their own parameters and their reach (the command).

    Parameters
    ----------
    argv : list of str
        Optional: how many rigs per family (default 5), then family names (default all).
    """
    count = int(argv[0]) if argv else 5
    chosen = argv[1:] or list(FAMILIES)
    for family in chosen:
        print(f"== {family}")
        for index in range(count):
            rig = draw(family, index)
            own = ", ".join(_shown(p, getattr(rig, p)) for p in KEY_PARAMETERS[family])
            plus, minus = reach(rig)
            print(
                f"  {rig.name:14s} reach of ±20 N·m × 10 ms [counts]: +A {plus.min()}..{plus.max()}"
                f", -A {minus.min()}..{minus.max()} | {own}",
                flush=True,
            )


if __name__ == "__main__":
    main(sys.argv[1:])
