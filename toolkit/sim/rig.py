"""Rig presets: the physical parameters of the bundled simulator, read from documented TOML files.

A preset is a TOML file in which every parameter carries its value and its unit, e.g.
``inertia = { value = 0.034, unit = "kg·m²" }``; the unit is checked on load, so a preset written
in other units is refused instead of silently misread. The bundled presets live in
``toolkit/sim/rigs/`` and are documented parameter by parameter in ``docs/rig.md``. One entry is a
name, not a quantity, and is written as a plain string: the friction law,
``[friction] law = "dahl"`` (optional; ``"elastoplastic"`` when absent).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.errors import DataError, UsageError
from toolkit.io import input_error

__all__ = [
    "FRICTION_LAWS",
    "PERTURBED",
    "RIG_DIR",
    "Rig",
    "bundled_rigs",
    "load_rig",
    "rig_from_dict",
]

RIG_DIR = Path(__file__).resolve().parent / "rigs"

FRICTION_LAWS = ("elastoplastic", "dahl")
"""The bristle laws of the plant (``toolkit.sim.plant``); the first is the default."""


@dataclass(frozen=True)
class _Spec:
    """One preset parameter: where it lives in the TOML file, its unit and its domain."""

    field: str
    key: str
    unit: str
    kind: str  # "positive", "nonnegative", "fraction", "count", "sign", "seed", "choice"
    choices: tuple[str, ...] = ()  # kind "choice": the allowed names, the first the default


# Every parameter of a preset, in the order of the documentation (docs/rig.md).
_SPECS: tuple[_Spec, ...] = (
    _Spec("counts_per_rev", "encoder.counts_per_rev", "counts/rev", "count"),
    _Spec("encoder_direction", "encoder.direction", "1", "sign"),
    _Spec("sample_period", "control.sample_period", "s", "positive"),
    _Spec("record_length", "control.record_length", "s", "positive"),
    _Spec("amplifier_time_constant", "amplifier.time_constant", "s", "positive"),
    _Spec("max_torque", "amplifier.max_torque", "N·m", "positive"),
    _Spec("inertia", "mechanism.inertia", "kg·m²", "positive"),
    _Spec("friction_law", "friction.law", "", "choice", FRICTION_LAWS),
    _Spec("bristle_stiffness", "friction.bristle_stiffness", "N·m/rad", "positive"),
    _Spec("bristle_damping", "friction.bristle_damping", "N·m·s/rad", "nonnegative"),
    _Spec("stribeck_velocity", "friction.stribeck_velocity", "rad/s", "positive"),
    _Spec("stribeck_exponent", "friction.stribeck_exponent", "1", "positive"),
    _Spec("breakaway_fraction", "friction.breakaway_fraction", "1", "fraction"),
    _Spec("static_friction_positive", "friction.positive.static", "N·m", "positive"),
    _Spec("coulomb_friction_positive", "friction.positive.coulomb", "N·m", "positive"),
    _Spec("viscous_friction_positive", "friction.positive.viscous", "N·m·s/rad", "nonnegative"),
    _Spec("static_friction_negative", "friction.negative.static", "N·m", "positive"),
    _Spec("coulomb_friction_negative", "friction.negative.coulomb", "N·m", "positive"),
    _Spec("viscous_friction_negative", "friction.negative.viscous", "N·m·s/rad", "nonnegative"),
    _Spec("roughness", "random.roughness", "1", "fraction"),
    _Spec("correlation_length", "random.correlation_length", "rad", "positive"),
    _Spec("drift", "random.drift", "1", "fraction"),
    _Spec("surface_seed", "random.surface_seed", "1", "seed"),
    _Spec("integration_step", "integration.step", "s", "positive"),
)

# Spellings accepted for each canonical unit (compared after removing spaces).
_UNIT_ALIASES: dict[str, tuple[str, ...]] = {
    "counts/rev": ("counts/rev", "count/rev", "counts/revolution"),
    "1": ("1", "-", ""),
    "s": ("s",),
    "N·m": ("N·m", "N*m", "Nm", "N.m"),
    "kg·m²": ("kg·m²", "kg·m^2", "kg*m^2", "kgm^2", "kg*m**2", "kg.m^2", "kgm²"),
    "N·m/rad": ("N·m/rad", "N*m/rad", "Nm/rad", "N.m/rad"),
    "N·m·s/rad": ("N·m·s/rad", "N*m*s/rad", "Nms/rad", "N.m.s/rad"),
    "rad/s": ("rad/s",),
    "rad": ("rad",),
}


def _unit_ok(given: str, canonical: str) -> bool:
    compact = given.replace(" ", "")
    return compact in _UNIT_ALIASES[canonical]


PERTURBED = (
    "inertia",
    "static_friction_positive",
    "coulomb_friction_positive",
    "viscous_friction_positive",
    "static_friction_negative",
    "coulomb_friction_negative",
    "viscous_friction_negative",
)
"""The parameters :meth:`Rig.with_perturbation` draws anew: inertia and every friction level."""


@dataclass(frozen=True)
class Rig:
    """The physical parameters of the bundled rig: one rotary joint with stick-slip friction.

    Friction levels are given per direction of motion in the motor's frame (positive = the
    direction positive torque pushes); the encoder may count the other way (``encoder_direction``).

    Parameters
    ----------
    name : str
        Preset name, written into the experiments' ``rig`` column.
    description : str
        One line about the rig.
    counts_per_rev : int
        Encoder resolution [counts/rev].
    encoder_direction : int
        +1 when positive torque makes the encoder count up, -1 when it counts down [-].
    sample_period : float
        Control sample period: torque commands are zero-order held for this long [s].
    record_length : float
        Time after a pulse's start within which the rig is at rest; the length of a recorded
        trajectory and the natural pulse period of the closed loop [s].
    amplifier_time_constant : float
        Time constant of the torque amplifier's first-order lag [s].
    max_torque : float
        Saturation of the amplifier [N·m].
    inertia : float
        Moment of inertia of the joint [kg·m²].
    friction_law : str
        The bristle law of the plant, one of :data:`FRICTION_LAWS` (keyword only, default
        ``"elastoplastic"``): ``"elastoplastic"`` (elastic presliding below the breakaway
        deflection, true stiction, the Stribeck curve) or ``"dahl"`` (Dahl 1968: plastic
        everywhere, the Coulomb level only, so the joint creeps under any load and static
        friction, the Stribeck curve and the breakaway fraction do not enter) [-].
    bristle_stiffness : float
        Presliding stiffness of the LuGre bristles, sigma0 [N·m/rad].
    bristle_damping : float
        Damping of the bristle deflection, sigma1 [N·m·s/rad].
    stribeck_velocity : float
        Velocity scale of the Stribeck decay from static to Coulomb friction [rad/s].
    stribeck_exponent : float
        Exponent of the Stribeck curve exp(-|v / v_s|^delta) [-].
    breakaway_fraction : float
        Bristle deflection, relative to its steady sliding deflection, below which presliding is
        purely elastic (the elasto-plastic model's z_ba / z_ss) [-].
    static_friction_positive, static_friction_negative : float
        Static (breakaway) friction level for motion in each direction [N·m].
    coulomb_friction_positive, coulomb_friction_negative : float
        Coulomb (kinetic) friction level for motion in each direction [N·m].
    viscous_friction_positive, viscous_friction_negative : float
        Viscous friction coefficient for motion in each direction [N·m·s/rad].
    roughness : float
        Relative amplitude of the position-dependent random friction (bounded field) [-].
    correlation_length : float
        Distance between independent values of the random friction field [rad].
    drift : float
        Relative amplitude of the per-experiment friction level variation [-].
    surface_seed : int
        Seed of the random friction field: the identity of the simulated surface [-].
    integration_step : float
        Integration step; the sample period must be an integer multiple of it [s].
    """

    name: str
    description: str
    counts_per_rev: int
    encoder_direction: int
    sample_period: float
    record_length: float
    amplifier_time_constant: float
    max_torque: float
    inertia: float
    friction_law: str = field(default=FRICTION_LAWS[0], kw_only=True)
    bristle_stiffness: float
    bristle_damping: float
    stribeck_velocity: float
    stribeck_exponent: float
    breakaway_fraction: float
    static_friction_positive: float
    coulomb_friction_positive: float
    viscous_friction_positive: float
    static_friction_negative: float
    coulomb_friction_negative: float
    viscous_friction_negative: float
    roughness: float
    correlation_length: float
    drift: float
    surface_seed: int
    integration_step: float

    def __post_init__(self) -> None:
        _check_consistency(self)

    @property
    def count_angle(self) -> float:
        """Angle of one encoder count [rad]."""
        return 2.0 * math.pi / self.counts_per_rev

    @property
    def settle_time(self) -> float:
        """Time within which every pulse has come to rest: the record length [s]."""
        return self.record_length

    @property
    def substeps(self) -> int:
        """Integration steps per sample period [-]."""
        return round(self.sample_period / self.integration_step)

    @property
    def record_samples(self) -> int:
        """Sample periods in one record (``record_length / sample_period``) [-]."""
        return round(self.record_length / self.sample_period)

    def with_perturbation(self, fraction: float, seed: int) -> Rig:
        """A rig whose inertia and friction levels each lie within ±``fraction`` of this one's.

        Every friction level (static, Coulomb and viscous, in both directions) and the inertia is
        multiplied by its own factor drawn uniformly from [1 - fraction, 1 + fraction]; the random
        surface is redrawn. Used by ``toolkit verify --perturb``.

        Parameters
        ----------
        fraction : float
            Largest relative change, in [0, 1) [-].
        seed : int
            Seed of the draw; the same seed gives the same rig.

        Raises
        ------
        UsageError
            If ``fraction`` is outside [0, 1).
        """
        if not (0.0 <= fraction < 1.0) or not math.isfinite(fraction):
            raise UsageError(f"perturbation fraction must be in [0, 1), got {fraction}")
        rng = np.random.default_rng([int(seed), 0x5EED])
        names = PERTURBED
        factors = rng.uniform(1.0 - fraction, 1.0 + fraction, size=len(names))
        changes: dict[str, Any] = {
            n: getattr(self, n) * float(f) for n, f in zip(names, factors, strict=True)
        }
        # Keep Coulomb at or below static friction in each direction.
        for d in ("positive", "negative"):
            s, c = changes[f"static_friction_{d}"], changes[f"coulomb_friction_{d}"]
            changes[f"coulomb_friction_{d}"] = min(c, s)
        changes["surface_seed"] = int(rng.integers(0, 2**31 - 1))
        changes["name"] = f"{self.name}~{fraction:g}#{seed}"
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The parameters as a plain dictionary (for reports and JSON)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def bundled_rigs() -> list[str]:
    """Names of the presets shipped with the toolkit."""
    return sorted(p.stem for p in RIG_DIR.glob("*.toml"))


def load_rig(name_or_path: str | Path) -> Rig:
    """A bundled preset by name (``paper``, ``benchtop``) or a preset TOML file by path.

    Parameters
    ----------
    name_or_path : str or path
        A bundled preset's name, or the path of a TOML preset.

    Raises
    ------
    UsageError
        For a name that is neither a bundled preset nor a path.
    MissingFileError
        For a preset file that does not exist.
    DataError
        For a malformed preset, naming the file and the parameter: a missing parameter, a wrong
        unit, a value out of its domain (a negative inertia, say), an unknown parameter, a
        friction law other than those of :data:`FRICTION_LAWS` (naming the allowed values).
    """
    text = str(name_or_path)
    path = Path(text)
    if not (text.endswith(".toml") or path.exists() or "/" in text or "\\" in text):
        candidate = RIG_DIR / f"{text}.toml"
        if not candidate.exists():
            known = ", ".join(bundled_rigs())
            raise UsageError(
                f"unknown rig '{text}' (bundled presets: {known}; or give a .toml path)"
            )
        path = candidate
    if not path.exists():
        raise input_error(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise DataError(f"not a valid TOML file: {err}", file=str(path)) from None
    return rig_from_dict(data, file=str(path))


def rig_from_dict(data: dict[str, Any], *, file: str = "<preset>") -> Rig:
    """Build a rig from the parsed contents of a preset file, checking every parameter and unit.

    Parameters
    ----------
    data : dict
        The parsed TOML document.
    file : str
        Where it came from, for error messages.

    Raises
    ------
    DataError
        Naming the file and the parameter.
    """
    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        raise DataError("parameter 'name' is missing or not a non-empty string", file=file)
    if any(c.isspace() for c in name):
        raise DataError(f"parameter 'name' must not contain spaces: {name!r}", file=file)
    description = data.get("description", "")
    if not isinstance(description, str):
        raise DataError("parameter 'description' must be a string", file=file)
    values: dict[str, Any] = {"name": name, "description": description}
    for spec in _SPECS:
        values[spec.field] = _read_parameter(data, spec, file)
    _check_unknown(data, file)
    try:
        return Rig(**values)
    except UsageError as err:
        raise DataError(str(err), file=file) from None


def _read_parameter(data: dict[str, Any], spec: _Spec, file: str) -> Any:
    if spec.kind == "choice":
        return _read_choice(data, spec, file)
    node: Any = data
    for part in spec.key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise DataError(
                f"parameter '{spec.key}' is missing (expected {{ value = ..., unit = "
                f'"{spec.unit}" }})',
                file=file,
            )
        node = node[part]
    if not isinstance(node, dict) or "value" not in node or "unit" not in node:
        raise DataError(
            f"parameter '{spec.key}' must be a table {{ value = ..., unit = \"{spec.unit}\" }}",
            file=file,
        )
    extra = set(node) - {"value", "unit", "note"}
    if extra:
        raise DataError(f"parameter '{spec.key}' has unknown entries {sorted(extra)}", file=file)
    unit = node["unit"]
    if not isinstance(unit, str) or not _unit_ok(unit, spec.unit):
        raise DataError(
            f"parameter '{spec.key}' has unit {unit!r}; expected \"{spec.unit}\"", file=file
        )
    value = node["value"]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DataError(f"parameter '{spec.key}' value {value!r} is not a number", file=file)
    if not math.isfinite(value):
        raise DataError(f"parameter '{spec.key}' value {value!r} is not finite", file=file)
    if spec.kind in ("count", "sign", "seed"):
        if float(value) != int(value):
            raise DataError(f"parameter '{spec.key}' value {value!r} is not an integer", file=file)
        value = int(value)
        if spec.kind == "count" and value < 1:
            raise DataError(f"parameter '{spec.key}' must be a positive integer", file=file)
        if spec.kind == "sign" and value not in (-1, 1):
            raise DataError(f"parameter '{spec.key}' must be +1 or -1, got {value}", file=file)
        if spec.kind == "seed" and value < 0:
            raise DataError(f"parameter '{spec.key}' must be a non-negative integer", file=file)
        return value
    value = float(value)
    if spec.kind == "positive" and not value > 0:
        raise DataError(f"parameter '{spec.key}' must be positive, got {value}", file=file)
    if spec.kind == "nonnegative" and value < 0:
        raise DataError(f"parameter '{spec.key}' must not be negative, got {value}", file=file)
    if spec.kind == "fraction" and not (0.0 <= value < 1.0):
        raise DataError(f"parameter '{spec.key}' must be in [0, 1), got {value}", file=file)
    return value


def _read_choice(data: dict[str, Any], spec: _Spec, file: str) -> str:
    """A named option written as a plain string (``law = "dahl"``); its default when absent."""
    allowed = ", ".join(f'"{c}"' for c in spec.choices)
    node: Any = data
    for part in spec.key.split("."):
        if not isinstance(node, dict) or part not in node:
            return spec.choices[0]
        node = node[part]
    if not isinstance(node, str):
        raise DataError(
            f"parameter '{spec.key}' must be a string, one of {allowed} (e.g. "
            f'{spec.key.rsplit(".", 1)[-1]} = "{spec.choices[-1]}"), got {node!r}',
            file=file,
        )
    if node not in spec.choices:
        raise DataError(f"parameter '{spec.key}' is {node!r}; allowed values: {allowed}", file=file)
    return node


def _check_unknown(data: dict[str, Any], file: str) -> None:
    """Refuse parameters the rig does not know (a typo would otherwise be ignored)."""
    known = {s.key for s in _SPECS} | {"name", "description"}
    prefixes = {".".join(k.split(".")[:i]) for k in known for i in range(1, k.count(".") + 1)}

    def walk(node: dict[str, Any], prefix: str) -> None:
        for key, value in node.items():
            full = f"{prefix}{key}"
            if full in known:
                continue
            if full in prefixes and isinstance(value, dict):
                walk(value, f"{full}.")
                continue
            raise DataError(f"unknown parameter '{full}'", file=file)

    walk(data, "")


def _check_consistency(rig: Rig) -> None:
    """Relations between parameters that single-parameter checks cannot see.

    Raises
    ------
    UsageError
        Naming the parameter (``rig_from_dict`` turns it into a DataError naming the file).
    """

    def fail(message: str) -> None:
        raise UsageError(message)

    if rig.inertia <= 0:
        fail(f"parameter 'mechanism.inertia' must be positive, got {rig.inertia}")
    if rig.friction_law not in FRICTION_LAWS:
        allowed = ", ".join(f'"{c}"' for c in FRICTION_LAWS)
        fail(f"parameter 'friction.law' is {rig.friction_law!r}; allowed values: {allowed}")
    for d in ("positive", "negative"):
        s = getattr(rig, f"static_friction_{d}")
        c = getattr(rig, f"coulomb_friction_{d}")
        if c > s:
            fail(
                f"parameter 'friction.{d}.coulomb' ({c} N·m) exceeds 'friction.{d}.static' "
                f"({s} N·m)"
            )
    ratio = rig.sample_period / rig.integration_step
    if ratio < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
        fail(
            f"parameter 'control.sample_period' ({rig.sample_period} s) is not an integer multiple"
            f" of 'integration.step' ({rig.integration_step} s)"
        )
    samples = rig.record_length / rig.sample_period
    if samples < 1 or abs(samples - round(samples)) > 1e-9 * samples:
        fail(
            f"parameter 'control.record_length' ({rig.record_length} s) is not an integer multiple"
            f" of 'control.sample_period' ({rig.sample_period} s)"
        )
    if rig.correlation_length > math.pi:
        fail("parameter 'random.correlation_length' must be below half a revolution")
