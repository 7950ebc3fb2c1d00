"""The conventional baseline: a PID position loop at the control sample period on the bundled rig.

The paper's pulse controller takes over from a conventional controller which, on its direct-drive
joint, "is capable of positioning the motor with an accuracy up to ±30 encoder increments"
(section 4.1). This module is that baseline on the simulated rig, run on the same starts and
targets as the pulse controller, through the same plant code (``toolkit.sim.plant``), one
control sample at a time. It is meant to be a PID a controls engineer would accept as fair, so
nothing in it caps the torque below the friction it must overcome:

- pole placement (:func:`tune`) of the rigid joint J s² + b s, with J the rig's inertia, b its
  smaller sliding viscous coefficient, on a triple pole at −ω:
  J s³ + (b + Kd) s² + Kp s + Ki = J (s + ω)³, i.e. ``Kp = 3 J ω²``, ``Ki = J ω³``,
  ``Kd = max(3 J ω − b, 0)``, then ``Ki`` scaled by a factor (1 for the pure rule);
- standard clamping anti-windup: the integral is bounded by the amplifier's saturation
  (``max_torque``), and it is held, not accumulated, while the command is saturated in the
  direction the error pushes it (conditional integration). The integral can therefore build up
  to whatever static friction needs;
- derivative on the measurement (no kick on a target step), low-passed with a time constant of
  ``1 / (10 ω)``.

The gains are chosen by a documented search (:func:`search`): every bandwidth of
:data:`SEARCH_BANDWIDTHS` with every integral scale of :data:`SEARCH_INTEGRAL_SCALES`, run on
tuning episodes of their own (:data:`SEARCH_EPISODES` starts and targets drawn from
:data:`SEARCH_SEED`, not the episodes the baseline is then compared on), each for the time budget
it is given; the objective is the 95th percentile of the final |error| after the budget, then
its maximum, then its mean, then the mean time to position.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from toolkit.errors import UsageError
from toolkit.sim.plant import Plant, PlantState, encoder_reading
from toolkit.sim.rig import Rig

__all__ = [
    "BANDWIDTH_FRACTION",
    "DERIVATIVE_FILTER",
    "REST_SAMPLES",
    "REST_SPEED",
    "SEARCH_BANDWIDTHS",
    "SEARCH_EPISODES",
    "SEARCH_INTEGRAL_SCALES",
    "SEARCH_SEED",
    "PidGains",
    "PidResult",
    "PidSearch",
    "initial_state",
    "run_pid",
    "search",
    "tune",
]

BANDWIDTH_FRACTION = 1.0 / 20.0
"""Closed-loop bandwidth of the plain rule, :func:`tune` without arguments, as a fraction of the
sampling rate [-]."""

DERIVATIVE_FILTER = 10.0
"""The derivative low-pass sits this many times above the bandwidth [-]."""

REST_SAMPLES = 20
"""Samples over which a joint's reading and command must stay constant to count as stalled [-]."""

REST_SPEED = 0.01
"""Largest speed of a stalled joint [counts/s]: it moves less than 0.01 count in a second."""

SEARCH_BANDWIDTHS = (1 / 40, 1 / 28, 1 / 20, 1 / 14, 1 / 10, 1 / 7, 1 / 5)
"""Bandwidths :func:`search` tries, as fractions of the sampling rate [-]: a factor √2 apart,
from a slow loop to one the sampling cannot hold (the search sees that and rejects it)."""

SEARCH_INTEGRAL_SCALES = (0.25, 0.5, 1.0, 2.0)
"""Factors on the pole-placement integral gain that :func:`search` tries [-]."""

SEARCH_EPISODES = 48
"""Tuning episodes per candidate in :func:`search` [-]."""

SEARCH_SEED = 0x51D
"""Seed of the tuning episodes of :func:`search`, distinct from any verification's episodes."""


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
    integral_scale : float
        Factor on the pole-placement integral gain J ω³ [-].
    """

    kp: float
    ki: float
    kd: float
    integral_limit: float
    derivative_time_constant: float
    sample_period: float
    bandwidth: float
    rule: str
    integral_scale: float = 1.0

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
        friction, (Fs − integral_limit) / (Kp · count angle), with the lower static level; 0 when
        the integral may exceed the static friction, as :func:`tune`'s may [counts]. On a rig
        with the Dahl friction law (no static level) the Coulomb level takes its place: below
        it the joint only creeps, by a bounded amount (a fraction of a count well below it).

        Parameters
        ----------
        rig : Rig
            The rig whose static friction levels and count angle set the band.
        """
        fs = min(rig.static_friction_positive, rig.static_friction_negative)
        if rig.friction_law == "dahl":
            fs = min(rig.coulomb_friction_positive, rig.coulomb_friction_negative)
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
            "integral_scale": self.integral_scale,
            "rule": self.rule,
        }


def tune(rig: Rig, *, bandwidth: float | None = None, integral_scale: float = 1.0) -> PidGains:
    """PID gains for a rig by pole placement, with clamping anti-windup at the saturation.

    Parameters
    ----------
    rig : Rig
        The rig whose inertia, viscous friction and saturation set the gains.
    bandwidth : float, optional
        The triple closed-loop pole ω [rad/s]; by default 2π / (20 Ts), a twentieth of the
        sampling rate.
    integral_scale : float
        Factor on the pole-placement integral gain [-].

    Returns
    -------
    PidGains
        ``Kp = 3 J ω²``, ``Ki = integral_scale · J ω³``, ``Kd = max(3 J ω − b, 0)`` with b the
        smaller sliding viscous coefficient, ``|I| <= max_torque``, derivative low-pass
        1 / (10 ω).

    Raises
    ------
    UsageError
        For a bandwidth or integral scale that is not positive and finite.
    """
    ts = rig.sample_period
    if bandwidth is None:
        w = 2.0 * math.pi * BANDWIDTH_FRACTION / ts
    else:
        w = float(bandwidth)
        if not (math.isfinite(w) and w > 0):
            raise UsageError(f"PID bandwidth must be a positive angular frequency, got {bandwidth}")
    m = float(integral_scale)
    if not (math.isfinite(m) and m > 0):
        raise UsageError(f"PID integral scale must be positive, got {integral_scale}")
    j = rig.inertia
    b = min(rig.viscous_friction_positive, rig.viscous_friction_negative)
    scale = "" if m == 1.0 else f", integral gain x{m:g}"
    return PidGains(
        kp=3.0 * j * w * w,
        ki=m * j * w**3,
        kd=max(3.0 * j * w - b, 0.0),
        integral_limit=rig.max_torque,
        derivative_time_constant=1.0 / (DERIVATIVE_FILTER * w),
        sample_period=ts,
        bandwidth=w,
        integral_scale=m,
        rule=(
            f"triple pole at {w:.4g} rad/s ({w * ts / (2 * math.pi):.3g} of the sampling rate) "
            f"on J s^2 + b s (J {j:g} kg*m^2, b {b:g} N*m*s/rad){scale}, clamping anti-windup "
            f"at the saturation {rig.max_torque:g} N*m"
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
    time_to_position : ndarray
        Time from which the error stayed within ``deadzone`` to the end of the episode; NaN when
        it ended outside [s].
    duration : float
        Length of each episode [s].
    gains : PidGains or tuple of PidGains
        The gains (one per episode when given so).
    rig : Rig
        The rig the episodes ran on.
    torque : dict of int to ndarray
        Commanded torque every sample period of each traced episode [N·m].
    position : dict of int to ndarray of int64
        Encoder reading every sample period of each traced episode, element 0 at the start
        [counts].
    deadzone : int
        The error counted as in position [counts].
    """

    starts: np.ndarray
    targets: np.ndarray
    final_errors: np.ndarray
    rest_time: np.ndarray
    time_to_position: np.ndarray
    duration: float
    gains: PidGains | tuple[PidGains, ...]
    rig: Rig
    torque: dict[int, np.ndarray]
    position: dict[int, np.ndarray]
    deadzone: int = 0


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
    fraction, scale = _start_draws(rig, starts.size, seed)
    return PlantState.at_rest(rig, starts, fraction, scale)


def _start_draws(rig: Rig, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Where within its count each joint rests [counts] and its friction drift factor [-]."""
    rng = np.random.default_rng([int(seed), 0xC1])
    fraction = rng.uniform(0.0, 1.0, size=n)
    scale = 1.0 + rig.drift * rng.uniform(-1.0, 1.0, size=n)
    return fraction, scale


def _per_episode(gains: Sequence[PidGains], name: str) -> np.ndarray:
    return np.array([getattr(g, name) for g in gains], dtype=np.float64)


def run_pid(
    rig: Rig,
    starts: Sequence[int] | np.ndarray,
    targets: Sequence[int] | np.ndarray,
    gains: PidGains | Sequence[PidGains] | None = None,
    *,
    duration: float = 0.5,
    seed: int = 0,
    deadzone: int = 0,
    trace: Sequence[int] = (),
    stop_at_rest: bool = True,
    progress: Callable[[int, int], None] | None = None,
    state: PlantState | None = None,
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
    gains : PidGains or sequence of PidGains, optional
        The gains, or one set per episode; by default :func:`tune` of ``rig``.
    duration : float
        Length of each episode [s].
    seed : int
        Seed of the sub-count start positions and friction drifts (as ``run_episodes``).
    deadzone : int
        Error counted as in position, for :attr:`PidResult.time_to_position` [counts].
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
    state : PlantState, optional
        The joints at rest at ``starts``, instead of :func:`initial_state` of ``seed``.

    Returns
    -------
    PidResult

    Raises
    ------
    UsageError
        For mismatched starts, targets and gains, a duration shorter than a sample, or gains
        for another sample period.
    """
    starts_a, targets_a = _episode_positions(starts, targets)
    n = starts_a.size
    given, each = _episode_gains(rig, gains, n)
    total = _sample_count(rig, duration)
    traced = _traced_episodes(trace, n)
    plant = Plant(rig)
    if state is None:
        state = initial_state(rig, starts_a, seed)
    loop = _start_loop(rig, state, each, starts_a, targets_a, traced)
    record = _start_record(starts_a, targets_a, traced, total, deadzone)
    _close_loop(plant, loop, record, total, deadzone, stop_at_rest, progress)
    if progress is not None:
        progress(n, n)
    return PidResult(
        starts=starts_a,
        targets=targets_a,
        final_errors=record.final,
        rest_time=record.rest_time,
        time_to_position=record.inside_since,
        duration=total * rig.sample_period,
        gains=given,
        rig=rig,
        torque=record.torque,
        position=record.position,
        deadzone=int(deadzone),
    )


def _episode_positions(
    starts: Sequence[int] | np.ndarray, targets: Sequence[int] | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Starts and targets as flat int64 arrays [counts]; UsageError when their sizes differ."""
    starts_a = np.asarray(starts, dtype=np.int64).reshape(-1)
    targets_a = np.asarray(targets, dtype=np.int64).reshape(-1)
    if starts_a.shape != targets_a.shape:
        raise UsageError(f"{starts_a.size} starts but {targets_a.size} targets")
    return starts_a, targets_a


def _episode_gains(
    rig: Rig, gains: PidGains | Sequence[PidGains] | None, n: int
) -> tuple[PidGains | tuple[PidGains, ...], list[PidGains]]:
    """The gains as :class:`PidResult` records them (by default :func:`tune` of ``rig``) and one
    set per episode of ``n``; UsageError for another count or another sample period [s]."""
    given: PidGains | tuple[PidGains, ...] = (
        tune(rig) if gains is None else (gains if isinstance(gains, PidGains) else tuple(gains))
    )
    each = [given] * n if isinstance(given, PidGains) else list(given)
    if len(each) != n:
        raise UsageError(f"{len(each)} sets of PID gains for {n} episodes")
    ts = rig.sample_period
    for g in each[:1] if isinstance(given, PidGains) else each:
        if abs(g.sample_period - ts) > 1e-12 * ts:
            raise UsageError(
                f"PID gains for a sample period of {g.sample_period} s, the rig samples at {ts} s"
            )
    return given, each


def _sample_count(rig: Rig, duration: float) -> int:
    """Sample periods in an episode of ``duration`` [s]; UsageError for fewer than one."""
    ts = rig.sample_period
    if not math.isfinite(duration) or round(float(duration) / ts) < 1:
        raise UsageError(
            f"PID duration must be finite and at least one sample period ({ts} s), got {duration}"
        )
    return round(float(duration) / ts)


def _traced_episodes(trace: Sequence[int], n: int) -> list[int]:
    """The episodes to trace, sorted, once each; UsageError for one outside the ``n`` run."""
    traced = sorted({int(i) for i in trace})
    if any(i < 0 or i >= n for i in traced):
        raise UsageError(f"traced episodes {traced} outside 0..{n - 1}")
    return traced


@dataclass
class _Loop:
    """The joints :func:`run_pid` still integrates and their controllers, one element each.

    Attributes
    ----------
    active : ndarray of int
        The episode of each joint.
    plant : PlantState
        Their plant state.
    target : ndarray
        Desired position [counts].
    previous : ndarray of int64
        Encoder reading at the previous sample [counts].
    integral : ndarray
        Integral term [N·m].
    rate : ndarray
        Measured velocity, low-passed [rad/s].
    command : ndarray
        Torque commanded for the last sample [N·m].
    quiet : ndarray of int64
        Samples with unchanged reading and command [-].
    kp, ki, kd : ndarray
        Gains [N·m/rad], [N·m/(rad·s)] and [N·m·s/rad].
    limit : ndarray
        Largest magnitude of the integral term [N·m].
    blend : ndarray
        Weight of a new measurement in the derivative's first-order low-pass [-].
    rows : dict of int to int
        Traced episode -> its row among the joints.
    """

    active: np.ndarray
    plant: PlantState
    target: np.ndarray
    previous: np.ndarray
    integral: np.ndarray
    rate: np.ndarray
    command: np.ndarray
    quiet: np.ndarray
    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    limit: np.ndarray
    blend: np.ndarray
    rows: dict[int, int]

    def keep(self, keep: np.ndarray) -> None:
        """Go on integrating only the joints of the mask ``keep``."""
        self.active = self.active[keep]
        self.plant = self.plant.subset(keep)
        self.target, self.previous = self.target[keep], self.previous[keep]
        self.integral, self.rate = self.integral[keep], self.rate[keep]
        self.command, self.quiet = self.command[keep], self.quiet[keep]
        self.kp, self.ki, self.kd = self.kp[keep], self.ki[keep], self.kd[keep]
        self.limit, self.blend = self.limit[keep], self.blend[keep]
        position = {int(e): r for r, e in enumerate(self.active)}
        self.rows = {i: position[i] for i in self.rows if i in position}


@dataclass
class _Record:
    """What :func:`run_pid` records of every episode.

    Attributes
    ----------
    targets : ndarray of int64
        Desired position of each episode [counts].
    final : ndarray of int64
        Error at the end of each episode [counts].
    rest_time : ndarray
        Time each joint was found stalled, NaN until then [s].
    inside_since : ndarray
        Time since which the error has stayed within the deadzone, NaN outside [s].
    torque : dict of int to ndarray
        Command every sample of each traced episode [N·m].
    position : dict of int to ndarray of int64
        Encoder reading every sample of each traced episode [counts].
    done : int
        Episodes that have ended [-].
    """

    targets: np.ndarray
    final: np.ndarray
    rest_time: np.ndarray
    inside_since: np.ndarray
    torque: dict[int, np.ndarray]
    position: dict[int, np.ndarray]
    done: int = 0


def _start_loop(
    rig: Rig,
    state: PlantState,
    each: Sequence[PidGains],
    starts: np.ndarray,
    targets: np.ndarray,
    traced: Sequence[int],
) -> _Loop:
    """Every joint integrated, from ``state`` at ``starts`` [counts] towards ``targets``
    [counts], with its gains of ``each``, no integral, no command."""
    n = starts.size
    ts = rig.sample_period
    tau = _per_episode(each, "derivative_time_constant")
    return _Loop(
        active=np.arange(n),
        plant=PlantState(
            state.theta, state.velocity, state.bristle, state.torque, state.friction_scale
        ),
        target=targets.astype(np.float64),
        previous=starts.copy(),
        integral=np.zeros(n),
        rate=np.zeros(n),
        command=np.zeros(n),
        quiet=np.zeros(n, dtype=np.int64),
        kp=_per_episode(each, "kp"),
        ki=_per_episode(each, "ki"),
        kd=_per_episode(each, "kd"),
        limit=_per_episode(each, "integral_limit"),
        blend=ts / (tau + ts),  # first-order derivative low-pass
        rows={i: i for i in traced},
    )


def _start_record(
    starts: np.ndarray, targets: np.ndarray, traced: Sequence[int], total: int, deadzone: int
) -> _Record:
    """The record before the first sample: the traced positions at ``starts`` [counts], the
    episodes that start within ``deadzone`` [counts] of their target in position from 0."""
    n = starts.size
    position = {i: np.zeros(total + 1, dtype=np.int64) for i in traced}
    for i in traced:
        position[i][0] = starts[i]
    return _Record(
        targets=targets,
        final=np.empty(n, dtype=np.int64),
        rest_time=np.full(n, np.nan),
        inside_since=np.where(np.abs(targets - starts) <= deadzone, 0.0, np.nan),
        torque={i: np.zeros(total) for i in traced},
        position=position,
    )


def _close_loop(
    plant: Plant,
    loop: _Loop,
    record: _Record,
    total: int,
    deadzone: int,
    stop_at_rest: bool,
    progress: Callable[[int, int], None] | None,
) -> None:
    """Run ``total`` samples of the loop, or until every joint is stalled for good with
    ``stop_at_rest``, recording the episodes (in position within ``deadzone`` [counts])."""
    rig = plant.rig
    ts = rig.sample_period
    rest_speed = REST_SPEED * rig.count_angle
    targets = record.targets
    for k in range(total):
        reading = encoder_reading(rig, loop.plant.theta)
        _control(rig, loop, reading)
        for i, row in loop.rows.items():
            record.torque[i][k] = loop.command[row]
        s = loop.plant
        s.theta, s.velocity, s.bristle, s.torque = plant.integrate_sample(
            s.theta, s.velocity, s.bristle, s.torque, s.friction_scale, loop.command
        )
        after = encoder_reading(rig, s.theta)
        for i, row in loop.rows.items():
            record.position[i][k + 1] = after[row]
        _note_in_position(record, loop.active, after, deadzone, (k + 1) * ts)
        if k == total - 1:
            record.final[loop.active] = targets[loop.active] - after
            break
        if not stop_at_rest:
            continue
        stalled = (
            (loop.quiet >= REST_SAMPLES) & (np.abs(s.velocity) < rest_speed) & (after == reading)
        )
        if stalled.any():
            _end_stalled(loop, record, stalled, after, k, ts)
            if progress is not None:
                progress(record.done, targets.size)
            if loop.active.size == 0:
                break


def _control(rig: Rig, loop: _Loop, reading: np.ndarray) -> None:
    """The command of each joint for the next sample from its encoder ``reading`` [counts],
    with its integral (clamping anti-windup), derivative and quiet samples updated."""
    ts = rig.sample_period
    top = rig.max_torque
    gain = rig.encoder_direction * rig.count_angle  # counts -> motor-frame angle [rad]
    error = (loop.target - reading) * gain
    measured = (reading - loop.previous) * (gain / ts)
    loop.rate += loop.blend * (measured - loop.rate)
    # derivative on the measurement: for a fixed target d(error)/dt = -d(position)/dt
    wanted = loop.kp * error + loop.integral - loop.kd * loop.rate
    new = np.clip(wanted, -top, top)
    # clamping anti-windup: no integration while saturated in the direction of the error
    winding = (wanted != new) & (np.sign(error) == np.sign(wanted))
    loop.integral = np.where(
        winding,
        loop.integral,
        np.clip(loop.integral + loop.ki * ts * error, -loop.limit, loop.limit),
    )
    same = (reading == loop.previous) & (np.abs(new - loop.command) <= 1e-12 * top)
    loop.quiet = np.where(same, loop.quiet + 1, 0)
    loop.previous = reading
    loop.command = new


def _note_in_position(
    record: _Record, active: np.ndarray, after: np.ndarray, deadzone: int, time: float
) -> None:
    """Note at ``time`` [s] which ``active`` episodes are within ``deadzone`` [counts] of their
    target with the readings ``after`` [counts]: since when, or NaN for those outside."""
    inside = np.abs(record.targets[active] - after) <= deadzone
    since = record.inside_since[active]
    record.inside_since[active] = np.where(inside, np.where(np.isnan(since), time, since), np.nan)


def _end_stalled(
    loop: _Loop, record: _Record, stalled: np.ndarray, after: np.ndarray, k: int, ts: float
) -> None:
    """End the episodes of the ``stalled`` joints after sample ``k``: their final errors from
    the readings ``after`` [counts], rest times (sample period ``ts`` [s]), traces held to the
    end; then stop integrating them."""
    idx = loop.active[stalled]
    record.final[idx] = record.targets[idx] - after[stalled]
    record.rest_time[idx] = (k + 1) * ts
    for i in np.flatnonzero(stalled):
        episode = int(loop.active[i])
        if episode in record.position:
            record.position[episode][k + 2 :] = after[i]
            record.torque[episode][k + 1 :] = loop.command[i]
    loop.keep(~stalled)
    record.done += int(stalled.sum())


@dataclass(frozen=True)
class PidSearch:
    """The result of :func:`search`: the gains chosen and every candidate's figures.

    Parameters
    ----------
    gains : PidGains
        The best candidate, its ``rule`` naming the search.
    candidates : tuple of dict
        Per candidate: ``bandwidth_fraction`` and ``integral_scale`` [-], and the final |error|
        ``p95``, ``max``, ``mean`` [counts] and ``time_to_position`` mean [s] (None when an
        episode ended outside the deadzone), in search order.
    budget : float
        Length of each tuning episode [s].
    episodes : int
        Tuning episodes per candidate.
    objective : str
        The objective, in words.
    """

    gains: PidGains
    candidates: tuple[dict[str, float | None], ...]
    budget: float
    episodes: int
    objective: str

    def to_dict(self) -> dict[str, object]:
        """The search as a plain dictionary (for the JSON summary)."""
        return {
            "budget": self.budget,
            "episodes": self.episodes,
            "objective": self.objective,
            "candidates": [dict(c) for c in self.candidates],
        }


def search(
    rig: Rig,
    budget: float,
    *,
    targets: int,
    deadzone: int = 0,
    episodes: int = SEARCH_EPISODES,
    seed: int = SEARCH_SEED,
    bandwidths: Sequence[float] = SEARCH_BANDWIDTHS,
    integral_scales: Sequence[float] = SEARCH_INTEGRAL_SCALES,
) -> PidSearch:
    """The PID gains that position best within a time budget, by a search over :func:`tune`.

    Every pair of bandwidth (a fraction of the sampling rate) and integral scale runs the same
    tuning episodes (starts over one revolution, targets within ±``targets`` counts, drawn from
    ``seed``; the same sub-count starts and friction drifts for every candidate), all in one
    lockstep run of :func:`run_pid` for ``budget``. The objective, smallest first: the 95th
    percentile of the final |error|, then its maximum, then its mean, then the mean time to
    position (a candidate with an episode ending outside the deadzone ranks after those without).

    Parameters
    ----------
    rig : Rig
        The rig the gains are tuned on.
    budget : float
        Length of each tuning episode, the time the PID is given [s].
    targets : int
        Largest |target − start| of the tuning episodes [counts].
    deadzone : int
        Error counted as in position, for the time to position [counts].
    episodes : int
        Tuning episodes per candidate.
    seed : int
        Seed of the tuning episodes.
    bandwidths : sequence of float
        Bandwidths to try, as fractions of the sampling rate [-].
    integral_scales : sequence of float
        Factors on the pole-placement integral gain to try [-].

    Returns
    -------
    PidSearch

    Raises
    ------
    UsageError
        For no candidates, fewer than one episode or a bad budget.
    """
    pairs = [(f, m) for f in bandwidths for m in integral_scales]
    if not pairs or episodes < 1:
        raise UsageError("the PID search needs at least one candidate and one episode")
    ts = rig.sample_period
    rng = np.random.default_rng([int(seed), 0x9D])
    starts = rng.integers(0, rig.counts_per_rev, size=episodes, dtype=np.int64)
    goals = starts + rng.integers(-targets, targets + 1, size=episodes, dtype=np.int64)
    fraction, scale = _start_draws(rig, episodes, seed)
    c = len(pairs)
    state = PlantState.at_rest(rig, np.tile(starts, c), np.tile(fraction, c), np.tile(scale, c))
    candidates = [tune(rig, bandwidth=2.0 * math.pi * f / ts, integral_scale=m) for f, m in pairs]
    res = run_pid(
        rig,
        np.tile(starts, c),
        np.tile(goals, c),
        [g for g in candidates for _ in range(episodes)],
        duration=budget,
        deadzone=deadzone,
        state=state,
    )
    final = np.abs(res.final_errors).reshape(c, episodes).astype(np.float64)
    reach = res.time_to_position.reshape(c, episodes)
    figures = []
    for (f, m), e, t in zip(pairs, final, reach, strict=True):
        figures.append(
            {
                "bandwidth_fraction": f,
                "integral_scale": m,
                "p95": float(np.percentile(e, 95, method="inverted_cdf")),
                "max": float(e.max()),
                "mean": float(e.mean()),
                "time_to_position": None if np.isnan(t).any() else float(t.mean()),
            }
        )

    def rank(i: int) -> tuple[float, float, float, bool, float]:
        fig = figures[i]
        t = fig["time_to_position"]
        return (fig["p95"], fig["max"], fig["mean"], t is None, t or 0.0)

    best = min(range(c), key=rank)
    objective = (
        f"p95 of the final |error| after {res.duration:g} s, then max, mean and time to "
        f"position within {deadzone} counts, on {episodes} tuning episodes (seed {seed}, "
        f"targets within ±{targets} counts)"
    )
    f, m = pairs[best]
    chosen = candidates[best]
    chosen = replace(
        chosen,
        rule=(
            f"searched over {len(bandwidths)} bandwidths x {len(integral_scales)} integral "
            f"scales ({objective}): {chosen.rule}"
        ),
    )
    return PidSearch(
        gains=chosen,
        candidates=tuple(figures),
        budget=res.duration,
        episodes=episodes,
        objective=objective,
    )
