"""Peer controllers: the pulse and impulse laws a user would pick instead of the table.

Three controllers from the literature finish a move through stick-slip friction without a
certificate. Each is implemented here from its published law and run on the bundled rig through
the same plant code as the table's closed loop (:mod:`toolkit.sim.closed_loop`) and the PID
(:mod:`toolkit.sim.pid`). All three rest on the pulse response of a rigid body under Coulomb
friction: a joint of inertia J at rest, driven by a torque u above its static friction for a
width w, slides against the Coulomb level T_c; it accelerates at (u − T_c)/J for w, then
decelerates at T_c/J to rest, a displacement of ::

    θ(u, w) = u (u − T_c) w² / (2 J T_c)                                              (P1)

(:func:`coulomb_displacement`; Yang and Tomizuka, ASME J. Dyn. Sys. Meas. Control 110(3), 1988).

* ``pwc``, adaptive pulse-width control (Yang and Tomizuka 1988): a pulse of fixed amplitude U
  whose width follows (P1) solved for w, w = √(|e| / k) with k = U (U − T_c) / (2 J T_c) in
  counts/s² (P2), the coefficient k adapted online from each pulse's measured displacement Δ,
  k ← k + γ (|Δ| / w² − k) (P3). The amplifier holds a command for whole sample periods, so
  the width is rounded to the nearest sample, one at least: below the displacement of a
  one-sample pulse PWC cannot go.
* ``papwc``, pulse-amplitude/pulse-width control (Wijdeven and Singh; Kased and Singh): the width
  of (P2) at the top amplitude rounded up to whole samples, n T_s, and the amplitude corrected
  for the rounding by (P1) solved for u, u = (T_c + √(T_c² + 8 J T_c θ / (n T_s)²)) / 2 (P4),
  never below the static friction (a weaker pulse does not break away).
* ``impulse``, hybrid PID plus impulse control (van Duin, Cook, Li and Alici): the PID while the
  joint moves; once it is stuck (the reading unchanged for :data:`STUCK_SAMPLES`) outside the
  deadzone, the PID's output is replaced by an impulse of fixed width whose height follows the
  error, h = sign(e) min(T_max, T_s + K |e|) (P5), then a rest until the joint is still, the
  integral reset. Its known limit cycle: where the weakest impulse moves the joint further than
  twice the deadzone, the error hops across the target for ever (:func:`limit_cycles`).

The model numbers (J, T_c, T_s per direction) are the rig's nominal ones, as the PID's pole
placement takes the rig's inertia and viscous friction (:func:`toolkit.sim.pid.tune`); each
controller's own parameters are then searched (:func:`search`) with the PID's budget: as many
candidates as :func:`toolkit.sim.pid.search` (28), on its tuning episodes (its seed and count),
with its objective (the 95th percentile of the final |error|, then its maximum, then its mean).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from toolkit.errors import UsageError
from toolkit.sim.closed_loop import run_episodes
from toolkit.sim.pid import (
    SEARCH_EPISODES,
    SEARCH_SEED,
    PidGains,
    _control,
    _start_draws,
    _start_loop,
    initial_state,
)
from toolkit.sim.plant import Plant, PlantState, encoder_reading
from toolkit.sim.rig import Rig

__all__ = [
    "ADAPTATION",
    "PEERS",
    "STUCK_SAMPLES",
    "PeerResult",
    "PeerSearch",
    "coulomb_amplitude",
    "coulomb_displacement",
    "coulomb_width",
    "limit_cycles",
    "overshoots",
    "run_peer",
    "search",
]

PEERS = ("pwc", "papwc", "impulse")
"""The peer controllers, by name."""

ADAPTATION = 0.5
"""γ of PWC's adaptation law (P3) [-]: each pulse moves the estimate halfway to what it saw."""

STUCK_SAMPLES = 5
"""Samples with an unchanged reading after which the hybrid controller counts the joint stuck
and fires an impulse [-]."""

_AMPLITUDES = (0.3, 0.4, 0.5, 0.6, 0.7, 0.85, 1.0)
"""PWC's and PAPWC's top amplitude U as fractions of the amplifier's saturation [-]."""
_MODEL_SCALES = (0.5, 1.0, 2.0, 4.0)
"""Factors on the nominal model PWC starts its coefficient from, and PAPWC's Coulomb level [-]."""
_HEIGHT_GAINS = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)
"""The hybrid's impulse gain K as the fraction of (T_max − T_s) added per 100 counts [-]."""
_BREAKAWAY_SCALES = (0.8, 1.0, 1.2, 1.5)
"""Factors on the nominal static friction of the hybrid's weakest impulse [-]."""


# ---------------------------------------------------------------------------------------------
# The Coulomb body
# ---------------------------------------------------------------------------------------------
def coulomb_displacement(
    amplitude: float, width: float, inertia: float, coulomb: float, static: float | None = None
) -> float:
    """Displacement of a rigid body under Coulomb friction after a rectangular pulse, (P1).

    Parameters
    ----------
    amplitude : float
        Pulse height u [N·m].
    width : float
        Pulse width w [s].
    inertia : float
        J [kg·m²].
    coulomb : float
        Sliding friction T_c [N·m].
    static : float, optional
        Static friction T_s; a pulse no stronger does not break away [N·m]. T_c by default.

    Returns
    -------
    float
        θ = u (u − T_c) w² / (2 J T_c), signed as u; 0 below breakaway [rad].
    """
    u = abs(float(amplitude))
    if u <= (coulomb if static is None else static) or width <= 0:
        return 0.0
    return math.copysign(u * (u - coulomb) * width**2 / (2.0 * inertia * coulomb), amplitude)


def coulomb_width(displacement: float, amplitude: float, inertia: float, coulomb: float) -> float:
    """The width of a pulse of height ``amplitude`` that moves the Coulomb body by
    ``displacement``: (P1) solved for w, (P2).

    Parameters
    ----------
    displacement : float
        |θ| wanted [rad].
    amplitude : float
        Pulse height |u| > T_c [N·m].
    inertia, coulomb : float
        J [kg·m²] and T_c [N·m].

    Returns
    -------
    float
        w = √(2 J T_c |θ| / (u (u − T_c))) [s].
    """
    u = abs(float(amplitude))
    if u <= coulomb:
        raise UsageError(f"a pulse of {u:g} N·m does not overcome Coulomb friction {coulomb:g}")
    return math.sqrt(2.0 * inertia * coulomb * abs(displacement) / (u * (u - coulomb)))


def coulomb_amplitude(displacement: float, width: float, inertia: float, coulomb: float) -> float:
    """The height of a pulse of ``width`` that moves the Coulomb body by ``displacement``: (P1)
    solved for u, (P4).

    Parameters
    ----------
    displacement : float
        |θ| wanted [rad].
    width : float
        Pulse width w > 0 [s].
    inertia, coulomb : float
        J [kg·m²] and T_c [N·m].

    Returns
    -------
    float
        u = (T_c + √(T_c² + 8 J T_c |θ| / w²)) / 2 [N·m].
    """
    c = float(coulomb)
    return 0.5 * (c + math.sqrt(c * c + 8.0 * inertia * c * abs(displacement) / width**2))


# ---------------------------------------------------------------------------------------------
# The pulse peers: PWC and PAPWC
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Model:
    """The nominal Coulomb body of a rig, per direction of the torque (+1, −1) [kg·m², N·m]."""

    inertia: float
    coulomb: dict[int, float]
    static: dict[int, float]

    @classmethod
    def of(cls, rig: Rig) -> _Model:
        coulomb = {1: rig.coulomb_friction_positive, -1: rig.coulomb_friction_negative}
        static = {1: rig.static_friction_positive, -1: rig.static_friction_negative}
        if rig.friction_law == "dahl":  # no static level: the Coulomb level breaks away
            static = dict(coulomb)
        return cls(rig.inertia, coulomb, static)


@dataclass
class _PulsePeer:
    """PWC or PAPWC as a closed-loop controller of :func:`toolkit.sim.closed_loop.run_episodes`:
    one pulse per pulse period from each episode's error, with its own parameters (``amplitude``
    U [N·m], ``scale`` [-]: PWC's factor on the nominal k, PAPWC's on the Coulomb level) and
    state per episode."""

    rig: Rig
    law: str
    amplitude: np.ndarray
    scale: np.ndarray
    deadzone: int
    capacity: int  # samples a pulse may last [-]
    model: _Model = field(init=False)
    gain: dict[int, float] = field(default_factory=dict)  # PWC's k per episode [counts/s²]
    last: dict[int, tuple[int, float]] = field(default_factory=dict)  # error, width [counts, s]

    def __post_init__(self) -> None:
        self.model = _Model.of(self.rig)

    def pulses(self, errors: np.ndarray, episodes: np.ndarray) -> list[np.ndarray]:
        """The pulse of each episode for its error [counts]: torque samples [N·m]."""
        return [self._pulse(e, i) for e, i in zip(errors.tolist(), episodes.tolist(), strict=True)]

    def _pulse(self, error: int, episode: int) -> np.ndarray:
        if abs(error) <= self.deadzone:
            return np.zeros(0)
        sign = (1 if error > 0 else -1) * self.rig.encoder_direction  # the torque's
        ts = self.rig.sample_period
        u = float(self.amplitude[episode])
        if self.law == "pwc":
            k = self._adapted_gain(error, episode, sign)
            width = math.sqrt(abs(error) / k) if k > 0 else self.capacity * ts
            n = min(self.capacity, max(1, round(width / ts)))
        else:  # papwc: the width on whole samples, the amplitude corrected by (P4)
            j = self.model.inertia
            c = float(self.scale[episode]) * self.model.coulomb[sign]
            floor = max(c, self.model.static[sign])
            theta = abs(error) * self.rig.count_angle
            width = coulomb_width(theta, u, j, c) if u > c else self.capacity * ts
            n = min(self.capacity, max(1, math.ceil(width / ts - 1e-9)))
            u = min(max(coulomb_amplitude(theta, n * ts, j, c), floor), self.rig.max_torque)
        self.last[episode] = (error, n * ts)
        return np.full(n, sign * u)

    def _nominal_gain(self, episode: int, sign: int) -> float:
        """k of (P2) at the episode's amplitude, times its scale [counts/s²]."""
        c, u = self.model.coulomb[sign], float(self.amplitude[episode])
        k = u * (u - c) / (2.0 * self.model.inertia * c) if u > c else 0.0
        return float(self.scale[episode]) * k / self.rig.count_angle

    def _adapted_gain(self, error: int, episode: int, sign: int) -> float:
        """PWC's coefficient k for this pulse: the nominal one at an episode's first pulse,
        then adapted by (P3) from the displacement of its last pulse (none when it moved the
        joint away or not at all) [counts/s²]."""
        k = self.gain.get(episode)
        if k is None:
            k = self._nominal_gain(episode, sign)
        else:
            before, width = self.last[episode]
            moved = abs(before - error) if (before - error) * before > 0 else 0
            k += ADAPTATION * (moved / width**2 - k)
            k = max(k, 1e-3 * self._nominal_gain(episode, sign))
        self.gain[episode] = k
        return k


# ---------------------------------------------------------------------------------------------
# The hybrid PID plus impulse controller
# ---------------------------------------------------------------------------------------------
def _run_impulse(
    rig: Rig,
    gains: PidGains,
    starts: np.ndarray,
    targets: np.ndarray,
    base_scale: np.ndarray,
    height_gain: np.ndarray,
    *,
    deadzone: int,
    duration: float,
    state: PlantState,
) -> tuple[np.ndarray, np.ndarray, list[list[int]], np.ndarray]:
    """The hybrid controller's episodes in lockstep, one sample at a time, each with its own
    ``base_scale`` and ``height_gain`` [-] of (P5), from the joints at rest of ``state``.

    Returns the final errors [counts], the impulses fired [-], per episode the error at the
    start and once still after every impulse [counts], and the time from which each episode
    stayed inside ``deadzone`` (NaN: it ended outside) [s]."""
    n = starts.size
    ts = rig.sample_period
    top = rig.max_torque
    plant = Plant(rig)
    loop = _start_loop(rig, state, [gains] * n, starts, targets, [])
    model = _Model.of(rig)
    weak = {s: base_scale * model.static[s] for s in (1, -1)}  # the weakest impulse [N·m]
    still = np.zeros(n, dtype=np.int64)  # samples with an unchanged reading
    busy = np.zeros(n, dtype=np.int64)  # samples left of an impulse (1) and its rest
    height = np.zeros(n)
    fired = np.zeros(n, dtype=np.int64)
    errors: list[list[int]] = [[int(t - s)] for s, t in zip(starts, targets, strict=True)]
    inside = np.where(np.abs(targets - starts) <= deadzone, 0.0, np.nan)
    reading = after = encoder_reading(rig, loop.plant.theta)  # at rest: the starts
    for k in range(max(1, round(duration / ts))):
        previous, reading = reading, after  # the reading the last sample ended on
        error = targets - reading
        still = np.where(reading == previous, still + 1, 0)
        for i in np.flatnonzero((busy == 0) & (fired > 0) & (still == STUCK_SAMPLES)):
            errors[i].append(int(error[i]))  # where the last impulse left the joint
        _control(rig, loop, reading)
        settled = (busy == 0) & (still >= STUCK_SAMPLES)
        fire = settled & (np.abs(error) > deadzone)
        sign = np.where(error > 0, 1, -1) * rig.encoder_direction
        low = np.where(sign > 0, weak[1], weak[-1])
        h = np.minimum(top, low + height_gain * (top - low) * np.abs(error) / 100.0)  # (P5)
        height = np.where(fire, sign * h, height)
        busy = np.where(fire, 1 + STUCK_SAMPLES, busy)
        fired += fire
        still = np.where(fire, 0, still)
        loop.integral = np.where(fire, 0.0, loop.integral)  # reset at the switch
        command = np.where(busy > STUCK_SAMPLES, height, loop.command)
        command = np.where((busy > 0) & (busy <= STUCK_SAMPLES), 0.0, command)  # the rest
        command = np.where(settled & ~fire, 0.0, command)  # in position and still
        loop.command = command
        busy = np.maximum(busy - 1, 0)
        s = loop.plant
        s.theta, s.velocity, s.bristle, s.torque = plant.integrate_sample(
            s.theta, s.velocity, s.bristle, s.torque, s.friction_scale, command
        )
        after = encoder_reading(rig, s.theta)
        now = np.abs(targets - after) <= deadzone
        inside = np.where(now, np.where(np.isnan(inside), (k + 1) * ts, inside), np.nan)
    final = targets - after
    for i in range(n):
        if errors[i][-1] != int(final[i]):
            errors[i].append(int(final[i]))
    return final.astype(np.int64), fired, errors, inside


# ---------------------------------------------------------------------------------------------
# Running and tuning
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PeerResult:
    """Episodes of a peer controller.

    Parameters
    ----------
    name : str
        The controller (:data:`PEERS`).
    parameters : dict
        Its parameters, in their units (``amplitude`` [N·m], scales and gains [-]).
    final_errors : ndarray of int64
        Error (target − reading) at the end of each episode [counts].
    pulses : ndarray of int64
        Pulses (impulses of the hybrid) each episode applied [-].
    errors : tuple of tuple of int
        Per episode the error at the start and after every pulse [counts].
    time_to_position : ndarray
        Time from which each episode stayed inside the deadzone, NaN when it ended outside [s].
    duration : float
        Length of each episode [s].
    """

    name: str
    parameters: dict[str, float]
    final_errors: np.ndarray
    pulses: np.ndarray
    errors: tuple[tuple[int, ...], ...]
    time_to_position: np.ndarray
    duration: float


def run_peer(
    rig: Rig,
    name: str,
    parameters: dict[str, float],
    starts: Sequence[int] | np.ndarray,
    targets: Sequence[int] | np.ndarray,
    *,
    deadzone: int,
    pulse_period: float,
    max_pulses: int,
    gains: PidGains | None = None,
    seed: int = 0,
) -> PeerResult:
    """Run a peer controller from each start to its target on the bundled rig.

    Parameters
    ----------
    rig : Rig
        The rig (perhaps perturbed).
    name : {"pwc", "papwc", "impulse"}
        The controller.
    parameters : dict
        ``amplitude`` [N·m] and ``scale`` [-] for ``pwc`` and ``papwc``; ``base_scale`` and
        ``height_gain`` [-] for ``impulse`` (as :func:`search` returns them).
    starts, targets : sequence of int
        Encoder reading at the start, the joint at rest, and the desired position [counts].
    deadzone : int
        The error at which a controller stops acting [counts].
    pulse_period : float
        Time between pulses, the table's [s].
    max_pulses : int
        Pulses an episode may apply; an episode lasts ``max_pulses`` pulse periods [-].
    gains : PidGains, optional
        The hybrid's PID (its moving phase); required for ``impulse``.
    seed : int
        Seed of the sub-count starts and friction drifts (as ``run_episodes``).

    Returns
    -------
    PeerResult
    """
    s = np.asarray(starts, dtype=np.int64).reshape(-1)
    t = np.asarray(targets, dtype=np.int64).reshape(-1)
    each = {k: np.full(s.size, float(v)) for k, v in parameters.items()}
    state = initial_state(rig, s, seed)
    final, pulses, errors, reach = _episodes(
        rig, name, each, s, t, deadzone, pulse_period, max_pulses, gains, state
    )
    return PeerResult(
        name, dict(parameters), final, pulses, errors, reach, max_pulses * pulse_period
    )


def _episodes(
    rig: Rig,
    name: str,
    each: dict[str, np.ndarray],
    starts: np.ndarray,
    targets: np.ndarray,
    deadzone: int,
    pulse_period: float,
    max_pulses: int,
    gains: PidGains | None,
    state: PlantState,
) -> tuple[np.ndarray, np.ndarray, tuple[tuple[int, ...], ...], np.ndarray]:
    """Episodes of ``name`` with parameters per episode (``each``): final errors [counts],
    pulses [-], error sequences [counts] and times to position [s] (NaN: ended outside)."""
    duration = max_pulses * pulse_period
    if name == "impulse":
        if gains is None:
            raise UsageError("the hybrid PID plus impulse controller needs PID gains")
        final, fired, errors, inside = _run_impulse(
            rig,
            gains,
            starts,
            targets,
            each["base_scale"],
            each["height_gain"],
            deadzone=deadzone,
            duration=duration,
            state=state,
        )
        return final, fired, tuple(tuple(e) for e in errors), inside
    if name not in PEERS:
        raise UsageError(f"unknown peer controller {name!r}; choose from {', '.join(PEERS)}")
    capacity = round(pulse_period / rig.sample_period)
    peer = _PulsePeer(rig, name, each["amplitude"], each["scale"], deadzone, capacity)
    res = run_episodes(
        rig, starts, targets, peer, max_pulses=max_pulses, pulse_period=pulse_period, state=state
    )
    reach = np.array(
        [e.pulses * pulse_period if e.converged else np.nan for e in res.episodes], dtype=float
    )
    return res.final_errors, res.pulses, tuple(e.errors for e in res.episodes), reach


def overshoots(errors: Sequence[Sequence[int]], deadzone: int) -> int:
    """Episodes whose error crossed the target by more than ``deadzone`` at some point [-].

    Parameters
    ----------
    errors : sequence of sequences of int
        Per episode the error at the start and after every pulse [counts].
    deadzone : int
        The error counted as in position [counts].
    """
    count = 0
    for seq in errors:
        if seq and any(e * seq[0] < 0 and abs(e) > deadzone for e in seq[1:]):
            count += 1
    return count


def limit_cycles(errors: Sequence[Sequence[int]], deadzone: int, hops: int = 4) -> int:
    """Episodes that ended outside ``deadzone`` with the error hopping across the target: the
    last ``hops`` errors alternate in sign [-].

    Parameters
    ----------
    errors : sequence of sequences of int
        Per episode the error at the start and after every pulse [counts].
    deadzone : int
        The error counted as in position [counts].
    hops : int
        Sign changes in a row that count as a cycle [-].
    """
    count = 0
    for seq in errors:
        tail = list(seq)[-(hops + 1) :]
        if len(tail) == hops + 1 and abs(tail[-1]) > deadzone:
            if all(a * b < 0 for a, b in itertools.pairwise(tail)):
                count += 1
    return count


@dataclass(frozen=True)
class PeerSearch:
    """The result of :func:`search`: the parameters chosen and every candidate's figures.

    Parameters
    ----------
    name : str
        The controller.
    parameters : dict
        The best candidate's parameters.
    candidates : tuple of dict
        Per candidate its parameters and final |error| ``p95``, ``max``, ``mean`` [counts].
    episodes : int
        Tuning episodes per candidate [-].
    """

    name: str
    parameters: dict[str, float]
    candidates: tuple[dict[str, float], ...]
    episodes: int

    def to_dict(self) -> dict[str, object]:
        """The search as a plain dictionary (for the JSON summary)."""
        return {
            "parameters": dict(self.parameters),
            "episodes": self.episodes,
            "candidates": [dict(c) for c in self.candidates],
        }


def _candidates(rig: Rig, name: str) -> list[dict[str, float]]:
    """The parameters :func:`search` tries for ``name``: 7 × 4, as many as the PID's search."""
    if name == "impulse":
        pairs = [(g, b) for g in _HEIGHT_GAINS for b in _BREAKAWAY_SCALES]
        return [{"base_scale": b, "height_gain": g} for g, b in pairs]
    top = rig.max_torque
    return [{"amplitude": f * top, "scale": m} for f in _AMPLITUDES for m in _MODEL_SCALES]


def search(
    rig: Rig,
    name: str,
    *,
    targets: int,
    deadzone: int,
    pulse_period: float,
    max_pulses: int,
    gains: PidGains | None = None,
    episodes: int = SEARCH_EPISODES,
    seed: int = SEARCH_SEED,
) -> PeerSearch:
    """The parameters of a peer controller that position best on the PID's tuning episodes.

    The tuning episodes are those of :func:`toolkit.sim.pid.search` (starts over one
    revolution, targets within ±``targets`` counts, drawn from ``seed``), never the episodes a
    comparison then runs. The objective, smallest first: the 95th percentile of the final
    |error|, then its maximum, then its mean.

    Parameters
    ----------
    rig : Rig
        The rig the parameters are tuned on.
    name : {"pwc", "papwc", "impulse"}
        The controller.
    targets : int
        Largest |target − start| of the tuning episodes [counts].
    deadzone : int
        The error at which the controller stops [counts].
    pulse_period : float
        Time between pulses [s].
    max_pulses : int
        Pulses per episode; the episode length is ``max_pulses`` pulse periods [-].
    gains : PidGains, optional
        The hybrid's PID gains (``impulse`` only).
    episodes : int
        Tuning episodes per candidate [-].
    seed : int
        Seed of the tuning episodes.

    Returns
    -------
    PeerSearch
    """
    rng = np.random.default_rng([int(seed), 0x9D])
    starts = rng.integers(0, rig.counts_per_rev, size=episodes, dtype=np.int64)
    goals = starts + rng.integers(-targets, targets + 1, size=episodes, dtype=np.int64)
    fraction, drift = _start_draws(rig, episodes, seed)
    candidates = _candidates(rig, name)
    c = len(candidates)
    state = PlantState.at_rest(rig, np.tile(starts, c), np.tile(fraction, c), np.tile(drift, c))
    each = {k: np.repeat([p[k] for p in candidates], episodes) for k in candidates[0]}
    final, *_ = _episodes(
        rig,
        name,
        each,
        np.tile(starts, c),
        np.tile(goals, c),
        deadzone,
        pulse_period,
        max_pulses,
        gains,
        state,
    )
    figures = []
    for params, e in zip(candidates, np.abs(final).reshape(c, episodes), strict=True):
        e = e.astype(np.float64)
        figures.append(
            {
                **params,
                "p95": float(np.percentile(e, 95, method="inverted_cdf")),
                "max": float(e.max()),
                "mean": float(e.mean()),
            }
        )
    best = min(range(len(figures)), key=lambda i: (figures[i]["p95"], figures[i]["max"],
                                                   figures[i]["mean"]))  # fmt: skip
    chosen = {k: v for k, v in figures[best].items() if k not in ("p95", "max", "mean")}
    return PeerSearch(name, chosen, tuple(figures), episodes)
