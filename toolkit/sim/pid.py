"""The conventional baseline: a PID position loop at the control sample period on the bundled rig.

The paper's pulse controller takes over from a conventional controller which, on its direct-drive
joint, "is capable of positioning the motor with an accuracy up to ±30 encoder increments"
(section 4.1). This module is that baseline on the simulated rig, run on the same starts and
targets as the pulse controller, through the same plant code (``toolkit.sim.plant``), one
control sample at a time.

Tuning rule (:func:`tune`), from the rig's inertia J, its smaller sliding viscous coefficient b
and a desired bandwidth ω (by default 1/20 of the sampling rate, ω = 2π / (20 Ts)):

- pole placement of the rigid joint J s² + b s under PID control on a triple pole at −ω:
  J s³ + (b + Kd) s² + Kp s + Ki = J (s + ω)³, i.e. ``Kp = 3 J ω²``, ``Ki = J ω³``,
  ``Kd = max(3 J ω − b, 0)``;
- a friction-aware limit on the integral term: ``|I| <= min(Fc+, Fc-)``, the lower Coulomb
  level. The integral can hold the joint against kinetic friction, but can never break static
  friction on its own; without the limit it winds up until the joint breaks away, overshoots
  and sticks again (stick-slip hunting);
- derivative on the measurement (no kick on a target step), low-passed with a time constant of
  ``1 / (10 ω)``.

Near the target the proportional torque Kp |e| plus the integral limit falls below the static
friction, the joint sticks and the loop stalls: on the paper rig the rule gives 0.19 N·m per
count and a stall band of about 25 counts, the paper's "±30 encoder increments".
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from toolkit.errors import UsageError
from toolkit.sim.plant import Plant, PlantState, encoder_reading
from toolkit.sim.rig import Rig

__all__ = [
    "BANDWIDTH_FRACTION",
    "DERIVATIVE_FILTER",
    "REST_SAMPLES",
    "REST_SPEED",
    "PidGains",
    "PidResult",
    "initial_state",
    "run_pid",
    "tune",
]

BANDWIDTH_FRACTION = 1.0 / 20.0
"""Default closed-loop bandwidth as a fraction of the sampling rate [-]."""

DERIVATIVE_FILTER = 10.0
"""The derivative low-pass sits this many times above the bandwidth [-]."""

REST_SAMPLES = 20
"""Samples over which a joint's reading and command must stay constant to count as stalled [-]."""

REST_SPEED = 0.01
"""Largest speed of a stalled joint [counts/s]: it moves less than 0.01 count in a second."""


@dataclass(frozen=True)
class PidGains:
    """Gains of the baseline PID (motor frame: torque [N·m] per joint angle [rad]).

    Parameters
    ----------
    kp : float
        Proportional gain [N·m/rad].
    ki : float
        Integral gain [N·m/(rad·s)].
    kd : float
        Derivative gain, on the measured velocity [N·m·s/rad].
    integral_limit : float
        Largest magnitude of the integral term [N·m].
    derivative_time_constant : float
        Time constant of the derivative's first-order low-pass [s].
    sample_period : float
        Control sample period Ts [s].
    bandwidth : float
        The triple closed-loop pole ω the gains place [rad/s].
    rule : str
        How the gains were obtained, in words.
    """

    kp: float
    ki: float
    kd: float
    integral_limit: float
    derivative_time_constant: float
    sample_period: float
    bandwidth: float
    rule: str

    def torque_per_count(self, rig: Rig) -> float:
        """Proportional torque of one count of error on ``rig`` [N·m/count].

        Parameters
        ----------
        rig : Rig
            The rig whose count angle converts the gain (perhaps not the rig it was tuned on).
        """
        return self.kp * rig.count_angle

    def stall_band(self, rig: Rig) -> float:
        """Error below which proportional torque and integral limit cannot break static
        friction, (Fs − integral_limit) / (Kp · count angle), with the lower static level [counts].

        Parameters
        ----------
        rig : Rig
            The rig whose static friction levels and count angle set the band.
        """
        fs = min(rig.static_friction_positive, rig.static_friction_negative)
        return max(fs - self.integral_limit, 0.0) / self.torque_per_count(rig)

    def to_dict(self) -> dict[str, float | str]:
        """The gains as a plain dictionary (for the JSON summary)."""
        return {
            "kp": self.kp,
            "ki": self.ki,
            "kd": self.kd,
            "integral_limit": self.integral_limit,
            "derivative_time_constant": self.derivative_time_constant,
            "sample_period": self.sample_period,
            "bandwidth": self.bandwidth,
            "rule": self.rule,
        }


def tune(rig: Rig, *, bandwidth: float | None = None) -> PidGains:
    """PID gains for a rig by pole placement and a friction-aware integral limit.

    Parameters
    ----------
    rig : Rig
        The rig whose inertia, viscous and Coulomb friction set the gains.
    bandwidth : float, optional
        The triple closed-loop pole ω [rad/s]; by default 2π / (20 Ts), a twentieth of the
        sampling rate.

    Returns
    -------
    PidGains
        ``Kp = 3 J ω²``, ``Ki = J ω³``, ``Kd = max(3 J ω − b, 0)`` with b the smaller sliding
        viscous coefficient, ``|I| <= min(Fc+, Fc-)``, derivative low-pass 1 / (10 ω).

    Raises
    ------
    UsageError
        For a bandwidth that is not positive and finite.
    """
    ts = rig.sample_period
    if bandwidth is None:
        w = 2.0 * math.pi * BANDWIDTH_FRACTION / ts
    else:
        w = float(bandwidth)
        if not (math.isfinite(w) and w > 0):
            raise UsageError(f"PID bandwidth must be a positive angular frequency, got {bandwidth}")
    j = rig.inertia
    b = min(rig.viscous_friction_positive, rig.viscous_friction_negative)
    limit = min(rig.coulomb_friction_positive, rig.coulomb_friction_negative)
    return PidGains(
        kp=3.0 * j * w * w,
        ki=j * w**3,
        kd=max(3.0 * j * w - b, 0.0),
        integral_limit=limit,
        derivative_time_constant=1.0 / (DERIVATIVE_FILTER * w),
        sample_period=ts,
        bandwidth=w,
        rule=(
            f"triple pole at {w:.4g} rad/s on J s^2 + b s (J {j:g} kg*m^2, b {b:g} N*m*s/rad), "
            f"integral limited to the lower Coulomb level {limit:g} N*m"
        ),
    )


@dataclass(frozen=True)
class PidResult:
    """Episodes of the PID baseline.

    Parameters
    ----------
    starts : ndarray of int64
        Encoder reading at the start of each episode [counts].
    targets : ndarray of int64
        Desired position of each episode [counts].
    final_errors : ndarray of int64
        Error (target − reading) at the end of each episode [counts].
    rest_time : ndarray
        Time at which each joint was found stalled for good; NaN when it still moved at the end
        of the run [s].
    duration : float
        Length of each episode [s].
    gains : PidGains
        The gains.
    rig : Rig
        The rig the episodes ran on.
    torque : dict of int to ndarray
        Commanded torque every sample period of each traced episode [N·m].
    position : dict of int to ndarray of int64
        Encoder reading every sample period of each traced episode, element 0 at the start
        [counts].
    """

    starts: np.ndarray
    targets: np.ndarray
    final_errors: np.ndarray
    rest_time: np.ndarray
    duration: float
    gains: PidGains
    rig: Rig
    torque: dict[int, np.ndarray]
    position: dict[int, np.ndarray]


def initial_state(rig: Rig, starts: np.ndarray, seed: int) -> PlantState:
    """Joints at rest at ``starts``, with the sub-count positions and friction drifts that
    :func:`toolkit.sim.run_episodes` draws for the same seed and number of episodes.

    Parameters
    ----------
    rig : Rig
        The rig: its encoder and friction drift.
    starts : ndarray of int64
        Encoder reading of each joint at rest [counts].
    seed : int
        Seed of where within its count each joint rests and of its friction drift.

    Returns
    -------
    PlantState
        One joint per start, at rest.
    """
    n = starts.size
    rng = np.random.default_rng([int(seed), 0xC1])
    fraction = rng.uniform(0.0, 1.0, size=n)
    scale = 1.0 + rig.drift * rng.uniform(-1.0, 1.0, size=n)
    return PlantState.at_rest(rig, starts, fraction, scale)


def run_pid(
    rig: Rig,
    starts: Sequence[int] | np.ndarray,
    targets: Sequence[int] | np.ndarray,
    gains: PidGains | None = None,
    *,
    duration: float = 0.5,
    seed: int = 0,
    trace: Sequence[int] = (),
    stop_at_rest: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> PidResult:
    """Run the PID position loop from each start to its target, all episodes in lockstep.

    Each sample period: read the encoder, compute the command from the error in the motor
    frame (error [counts] × encoder direction × count angle), hold it for the sample through
    the plant's integrator (the same code as every pulse of the simulator).

    Parameters
    ----------
    rig : Rig
        The rig to run on (perhaps perturbed); the gains may come from another rig.
    starts : sequence of int
        Encoder reading at the start of each episode, joint at rest [counts].
    targets : sequence of int
        Desired position of each episode [counts].
    gains : PidGains, optional
        The gains; by default :func:`tune` of ``rig``.
    duration : float
        Length of each episode [s].
    seed : int
        Seed of the sub-count start positions and friction drifts (as ``run_episodes``).
    trace : sequence of int
        Episodes whose torque and position are recorded every sample.
    stop_at_rest : bool
        Stop integrating a joint once it is stalled for good: for ``REST_SAMPLES`` samples its
        reading and command have not changed, and it moves slower than ``REST_SPEED``. With a
        constant command on a joint in presliding, the plant has reached its equilibrium; the
        final error is the one it would have at the end. False integrates every joint for the
        whole duration (the check of this shortcut).
    progress : callable(done, total), optional
        Called as episodes stall or end.

    Returns
    -------
    PidResult

    Raises
    ------
    UsageError
        For mismatched starts and targets, a duration shorter than a sample, or gains for
        another sample period.
    """
    starts_a = np.asarray(starts, dtype=np.int64).reshape(-1)
    targets_a = np.asarray(targets, dtype=np.int64).reshape(-1)
    if starts_a.shape != targets_a.shape:
        raise UsageError(f"{starts_a.size} starts but {targets_a.size} targets")
    g = tune(rig) if gains is None else gains
    ts = rig.sample_period
    if abs(g.sample_period - ts) > 1e-12 * ts:
        raise UsageError(
            f"PID gains for a sample period of {g.sample_period} s, the rig samples at {ts} s"
        )
    if not math.isfinite(duration) or round(float(duration) / ts) < 1:
        raise UsageError(
            f"PID duration must be finite and at least one sample period ({ts} s), got {duration}"
        )
    total = round(float(duration) / ts)
    n = starts_a.size
    traced = sorted({int(i) for i in trace})
    if any(i < 0 or i >= n for i in traced):
        raise UsageError(f"traced episodes {traced} outside 0..{n - 1}")

    plant = Plant(rig)
    state = initial_state(rig, starts_a, seed)
    theta, v, z, u = state.theta, state.velocity, state.bristle, state.torque
    scale = state.friction_scale
    gain = rig.encoder_direction * rig.count_angle  # counts -> motor-frame angle [rad]
    blend = ts / (g.derivative_time_constant + ts)  # first-order derivative low-pass
    rest_speed = REST_SPEED * rig.count_angle
    limit, top = g.integral_limit, rig.max_torque

    active = np.arange(n)
    target = targets_a.astype(np.float64)
    previous = starts_a.copy()
    integral = np.zeros(n)
    rate = np.zeros(n)  # measured velocity, low-passed [rad/s]
    command = np.zeros(n)
    quiet = np.zeros(n, dtype=np.int64)  # samples with unchanged reading and command
    final = np.empty(n, dtype=np.int64)
    rest_time = np.full(n, np.nan)
    torque_trace = {i: np.zeros(total) for i in traced}
    position_trace = {i: np.zeros(total + 1, dtype=np.int64) for i in traced}
    for i in traced:
        position_trace[i][0] = starts_a[i]
    rows = {i: i for i in traced}  # traced episode -> its row among the active joints
    done = 0
    for k in range(total):
        reading = encoder_reading(rig, theta)
        error = (target - reading) * gain
        measured = (reading - previous) * (gain / ts)
        rate += blend * (measured - rate)
        # derivative on the measurement: for a fixed target d(error)/dt = -d(position)/dt
        new = np.clip(g.kp * error + integral - g.kd * rate, -top, top)
        integral = np.clip(integral + g.ki * ts * error, -limit, limit)
        same = (reading == previous) & (np.abs(new - command) <= 1e-12 * top)
        quiet = np.where(same, quiet + 1, 0)
        previous = reading
        command = new
        for i, row in rows.items():
            torque_trace[i][k] = command[row]
        theta, v, z, u = plant.integrate_sample(theta, v, z, u, scale, command)
        after = encoder_reading(rig, theta)
        for i, row in rows.items():
            position_trace[i][k + 1] = after[row]
        if k == total - 1:
            final[active] = targets_a[active] - after
            break
        if not stop_at_rest:
            continue
        stalled = (quiet >= REST_SAMPLES) & (np.abs(v) < rest_speed) & (after == reading)
        if stalled.any():
            idx = active[stalled]
            final[idx] = targets_a[idx] - after[stalled]
            rest_time[idx] = (k + 1) * ts
            for i in np.flatnonzero(stalled):
                episode = int(active[i])
                if episode in position_trace:
                    position_trace[episode][k + 2 :] = after[i]
                    torque_trace[episode][k + 1 :] = command[i]
            keep = ~stalled
            active = active[keep]
            theta, v, z, u, scale = theta[keep], v[keep], z[keep], u[keep], scale[keep]
            target, previous, integral = target[keep], previous[keep], integral[keep]
            rate, command, quiet = rate[keep], command[keep], quiet[keep]
            position = {int(e): r for r, e in enumerate(active)}
            rows = {i: position[i] for i in rows if i in position}
            done += int(stalled.sum())
            if progress is not None:
                progress(done, n)
            if active.size == 0:
                break
    if progress is not None:
        progress(n, n)
    return PidResult(
        starts=starts_a,
        targets=targets_a,
        final_errors=final,
        rest_time=rest_time,
        duration=total * ts,
        gains=g,
        rig=rig,
        torque=torque_trace,
        position=position_trace,
    )
