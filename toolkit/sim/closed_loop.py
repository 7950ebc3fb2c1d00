"""Closed-loop pulse control on the bundled rig: episodes in lockstep, one pulse per pulse period.

This is the loop of the paper's section 2.2 and equation (6): at each pulse period the controller
gets the error (desired minus measured position, in counts), returns a pulse shape, the rig is
driven through the pulse and left to settle until the next period. An episode ends when the
controller returns no pulse (the error is inside its deadzone) or after ``max_pulses`` pulses.
The physics is the same code path as an identification experiment (``Plant.run_pulses``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from toolkit.errors import UsageError
from toolkit.sim.plant import Plant, PlantState
from toolkit.sim.rig import Rig

__all__ = ["ClosedLoopResult", "Controller", "Episode", "run_episodes"]

Controller = Callable[[np.ndarray], Sequence[np.ndarray]]
"""A pulse controller: errors [counts] of the active episodes -> torque samples per episode [N·m],
one 1-D array per error (sampled at the rig's sample period); an empty array means no pulse.
A controller with state per episode (one that adapts, :mod:`toolkit.sim.peers`) instead has a
method ``pulses(errors, episodes)``, given the episodes' indices as well."""


@dataclass(frozen=True)
class Episode:
    """The record of one closed-loop episode.

    Parameters
    ----------
    start : int
        Encoder reading at the start [counts].
    target : int
        Desired position [counts].
    pulses : int
        Pulses applied [-].
    errors : tuple of int
        Error (target - reading) before the first pulse and after every pulse [counts].
    final_error : int
        Error at the end [counts].
    converged : bool
        True when the episode ended because the controller returned no pulse (inside its
        deadzone), False when it ran out of pulses.
    torque : ndarray or None
        Commanded torque every sample period over the episode (traces only) [N·m].
    position : ndarray of int64 or None
        Encoder reading every sample period over the episode, element 0 at the start (traces
        only) [counts].
    """

    start: int
    target: int
    pulses: int
    errors: tuple[int, ...]
    final_error: int
    converged: bool
    torque: np.ndarray | None = None
    position: np.ndarray | None = None


@dataclass(frozen=True)
class ClosedLoopResult:
    """Episodes of a closed-loop run, with the rig and timing they ran on.

    Parameters
    ----------
    episodes : tuple of Episode
        One record per episode, in the order of the starts given.
    rig : Rig
        The rig.
    pulse_period : float
        Time between pulses, T in the paper [s].
    """

    episodes: tuple[Episode, ...]
    rig: Rig
    pulse_period: float

    @property
    def pulses(self) -> np.ndarray:
        """Pulses per episode [-]."""
        return np.array([e.pulses for e in self.episodes], dtype=np.int64)

    @property
    def final_errors(self) -> np.ndarray:
        """Final error per episode [counts]."""
        return np.array([e.final_error for e in self.episodes], dtype=np.int64)

    @property
    def converged(self) -> np.ndarray:
        """Whether each episode ended inside the controller's deadzone."""
        return np.array([e.converged for e in self.episodes], dtype=bool)


def run_episodes(
    rig: Rig,
    starts: Sequence[int] | np.ndarray,
    targets: Sequence[int] | np.ndarray,
    controller: Controller,
    *,
    max_pulses: int = 20,
    pulse_period: float | None = None,
    seed: int = 0,
    traces: bool = False,
    state: PlantState | None = None,
) -> ClosedLoopResult:
    """Run closed-loop episodes on the simulated rig, all episodes in lockstep.

    Parameters
    ----------
    rig : Rig
        The rig (perhaps ``rig.with_perturbation(...)``).
    starts : sequence of int
        Encoder reading at the start of each episode, the joint at rest [counts].
    targets : sequence of int
        Desired position of each episode [counts].
    controller : callable
        ``controller(errors) -> list of arrays``: ``errors`` an int64 array (desired - measured,
        one per active episode); returns one torque array per error, sampled at
        ``rig.sample_period`` [N·m]; an empty array for no pulse. Commands beyond the amplifier's
        saturation are clipped by the amplifier. An object with a method
        ``pulses(errors, episodes)`` is called that way instead, ``episodes`` the indices of the
        active episodes into ``starts``.
    max_pulses : int
        Pulses after which an episode stops even outside the deadzone [-].
    pulse_period : float, optional
        Time between pulses, at least the longest pulse; default ``rig.record_length`` [s].
    seed : int
        Seed of where within its count each start lies, and of each episode's friction drift.
    traces : bool
        Keep the torque and position traces of every episode (for plots).
    state : PlantState, optional
        The joints at rest at ``starts``, instead of those ``seed`` draws (a search gives every
        candidate the same).

    Returns
    -------
    ClosedLoopResult

    Raises
    ------
    UsageError
        For mismatched starts and targets, a bad period, or a controller that returns the wrong
        number of pulses, non-finite torques or a pulse longer than the pulse period.
    """
    starts_a = np.asarray(starts, dtype=np.int64).reshape(-1)
    targets_a = np.asarray(targets, dtype=np.int64).reshape(-1)
    if starts_a.shape != targets_a.shape:
        raise UsageError(f"{starts_a.size} starts but {targets_a.size} targets")
    if isinstance(max_pulses, bool) or int(max_pulses) != max_pulses or max_pulses < 0:
        raise UsageError(f"max_pulses must be a non-negative integer, got {max_pulses!r}")
    period = rig.record_length if pulse_period is None else float(pulse_period)
    samples_per_period = period / rig.sample_period
    if (
        not math.isfinite(period)
        or period <= 0
        or abs(samples_per_period - round(samples_per_period)) > 1e-9
    ):
        raise UsageError(
            f"pulse period {period} s must be a positive multiple of the sample period "
            f"{rig.sample_period} s"
        )
    n_period = round(samples_per_period)
    n = starts_a.size
    if state is None:
        rng = np.random.default_rng([int(seed), 0xC1])
        fraction = rng.uniform(0.0, 1.0, size=n)
        scale = 1.0 + rig.drift * rng.uniform(-1.0, 1.0, size=n)
        state = PlantState.at_rest(rig, starts_a, fraction, scale)
    plant = Plant(rig)
    reading = starts_a.copy()
    errors: list[list[int]] = [[int(t - s)] for s, t in zip(starts_a, targets_a, strict=True)]
    pulses = np.zeros(n, dtype=np.int64)
    converged = np.zeros(n, dtype=bool)
    torque_trace: list[list[np.ndarray]] = [[] for _ in range(n)]
    position_trace: list[list[np.ndarray]] = [[np.array([s])] for s in starts_a]
    active = np.arange(n)
    while active.size:
        err = targets_a[active] - reading[active]
        pulses_of = getattr(controller, "pulses", None)
        commands = controller(err.copy()) if pulses_of is None else pulses_of(err, active.copy())
        if len(commands) != active.size:
            raise UsageError(
                f"the controller returned {len(commands)} pulses for {active.size} errors"
            )
        arrays = [np.asarray(c, dtype=np.float64).reshape(-1) for c in commands]
        lengths = np.array([a.size for a in arrays], dtype=np.int64)
        quiet = lengths == 0
        converged[active[quiet]] = True
        out_of_pulses = (~quiet) & (pulses[active] >= max_pulses)
        go = ~(quiet | out_of_pulses)
        if not go.any():
            break
        idx = active[go]
        go_arrays = [arrays[i] for i in np.flatnonzero(go)]
        width = int(lengths[go].max())
        if width > n_period:
            raise UsageError(
                f"a pulse of {width} samples is longer than the pulse period ({n_period} samples)"
            )
        matrix = np.zeros((idx.size, width))
        for row, a in enumerate(go_arrays):
            if not np.isfinite(a).all():
                raise UsageError("the controller returned a non-finite torque")
            matrix[row, : a.size] = a
        run = plant.run_pulses(
            state.subset(idx),
            matrix,
            lengths[go],
            horizon=period,
            record_samples=n_period if traces else 0,
        )
        state.assign(idx, run.state)
        reading[idx] = run.reading
        pulses[idx] += 1
        for row, e in enumerate(idx):
            errors[e].append(int(targets_a[e] - reading[e]))
            if traces:
                padded = np.zeros(n_period)
                padded[: go_arrays[row].size] = go_arrays[row]
                torque_trace[e].append(padded)
                assert run.position is not None
                position_trace[e].append(run.position[row, 1:])
        active = idx

    episodes = []
    for e in range(n):
        episodes.append(
            Episode(
                start=int(starts_a[e]),
                target=int(targets_a[e]),
                pulses=int(pulses[e]),
                errors=tuple(errors[e]),
                final_error=int(errors[e][-1]),
                converged=bool(converged[e]),
                torque=np.concatenate(torque_trace[e])
                if traces and torque_trace[e]
                else (np.zeros(0) if traces else None),
                position=np.concatenate(position_trace[e]) if traces else None,
            )
        )
    return ClosedLoopResult(episodes=tuple(episodes), rig=rig, pulse_period=period)
