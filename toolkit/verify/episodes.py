"""The episodes of a verification, and their figures held against the guarantee.

Each episode: a random start over one revolution, a target within ±``targets`` counts of it
(:func:`draw_episodes`), then one pulse per pulse period until the error is inside the deadzone.
:func:`episode_figures` computes, from the error sequences alone, what Theorem 2.1 and
Corollary 2.1 promise: success within ``max_pulses``, the contraction |e(n+1)| < α|e(n)|, the
pulses, the time to position and the final errors. Two episodes are traced sample by sample, the
ones closest to the displacements of the paper's Fig. 8 and Fig. 9 (:class:`Trace`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from toolkit.condition import max_pulses as corollary_pulses
from toolkit.controller import ControllerTable
from toolkit.sim import ClosedLoopResult, Rig

__all__ = [
    "FIGURE_DISPLACEMENTS",
    "RigGroup",
    "Trace",
    "draw_episodes",
    "episode_figures",
    "histogram",
    "percentile",
    "pulse_traces",
    "settling_pulses",
    "stats",
    "trace_episodes",
]

FIGURE_DISPLACEMENTS = (8, -30)
"""Desired displacements of the paper's Fig. 8 and Fig. 9 [counts]: the traced episodes are the
ones whose initial error is closest to these."""


def draw_episodes(
    rig: Rig, episodes: int, targets: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Random starts over one revolution and targets within ±``targets`` counts of them.

    Parameters
    ----------
    rig : Rig
        The rig (its encoder resolution).
    episodes : int
        Number of episodes.
    targets : int
        Largest |target − start| [counts].
    seed : int
        Seed of the draw.

    Returns
    -------
    starts, targets : ndarray of int64
        Encoder readings [counts].
    """
    rng = np.random.default_rng([int(seed), 0x7E51])
    starts = rng.integers(0, rig.counts_per_rev, size=episodes, dtype=np.int64)
    offsets = rng.integers(-targets, targets + 1, size=episodes, dtype=np.int64)
    return starts, starts + offsets


def percentile(values: np.ndarray, q: float) -> float | None:
    """The q-th percentile as an observed value (inverted CDF), None for no values.

    Parameters
    ----------
    values : ndarray
        The sample, in its own unit.
    q : float
        Percentile, 0 to 100.

    Returns
    -------
    float or None
        One of ``values``, in their unit.
    """
    if values.size == 0:
        return None
    return float(np.percentile(values, q, method="inverted_cdf"))


def stats(values: np.ndarray) -> dict[str, float | None]:
    """Mean, 95th percentile and maximum (None when empty).

    Parameters
    ----------
    values : ndarray
        The sample, in its own unit.

    Returns
    -------
    dict
        ``mean``, ``p95`` (:func:`percentile`) and ``max``, in the unit of ``values``.
    """
    if values.size == 0:
        return {"mean": None, "p95": None, "max": None}
    return {
        "mean": float(np.mean(values)),
        "p95": percentile(values, 95),
        "max": float(np.max(values)),
    }


def histogram(values: np.ndarray) -> dict[str, int]:
    """Counts per integer value, keys sorted numerically (JSON-friendly).

    Parameters
    ----------
    values : ndarray of int
        The sample (e.g. final errors [counts]).

    Returns
    -------
    dict of str to int
        Each value present, as text, to how many times it occurs.
    """
    keys, counts = np.unique(np.asarray(values, dtype=np.int64), return_counts=True)
    return {str(int(k)): int(c) for k, c in zip(keys, counts, strict=True)}


def settling_pulses(errors: Sequence[Sequence[int]], deadzone: int) -> np.ndarray:
    """Pulses each episode applied before its error was first inside ``deadzone`` [-].

    Parameters
    ----------
    errors : sequence of sequences of int
        Per episode, the error before the first pulse and after every pulse [counts].
    deadzone : int
        The deadzone [counts].

    Returns
    -------
    ndarray of int64
        The index of the first error within the deadzone; -1 for an episode never inside.
    """
    return np.array(
        [next((k for k, e in enumerate(seq) if abs(e) <= deadzone), -1) for seq in errors],
        dtype=np.int64,
    )


def episode_figures(
    errors: Sequence[Sequence[int]], table: ControllerTable, pulse_period: float
) -> dict[str, Any]:
    """The figures of a set of episodes, computed from their error sequences alone.

    Parameters
    ----------
    errors : sequence of sequences of int
        Per episode, the error before the first pulse and after every pulse [counts].
    table : ControllerTable
        Its deadzone, alpha, range and ``max_pulses`` are the guarantee held against.
    pulse_period : float
        Time between pulses [s].

    Returns
    -------
    dict
        ``episodes``; ``success`` and ``success_rate``: episodes inside the deadzone within
        ``max_pulses`` pulses (Corollary 2.1); ``reached_rate``: inside the deadzone within the
        episode's pulse cap; ``pulses``: mean, p95, max of the pulses to reach the deadzone
        (episodes that reached it); ``over_max_pulses``; ``corollary_exceeded``: episodes with
        |e1| within the range needing more pulses than Corollary 2.1 gives for their own
        initial error; ``contraction``: of the cycles from outside the deadzone and within the
        range, the fraction with |e(n+1)| < alpha |e(n)| (Theorem 2.1, eq. 8);
        ``time_to_position`` [s]: pulses × pulse period; ``final_error`` [counts]: mean, p95,
        max of |e| and the histogram; ``initial_inside``: episodes that started in the deadzone.
    """
    dz, alpha, rng, n_o = table.deadzone, table.alpha, table.range, table.max_pulses
    n = len(errors)
    reach = settling_pulses(errors, dz)
    final = np.zeros(n, dtype=np.int64)
    exceeded = 0
    cycles = contracting = 0
    for i, seq in enumerate(errors):
        a = np.abs(np.asarray(seq, dtype=np.int64))
        final[i] = seq[-1]
        before, after = a[:-1], a[1:]
        counted = (before > dz) & (before <= rng)
        cycles += int(counted.sum())
        contracting += int((after[counted] < alpha * before[counted]).sum())
        if dz < a[0] <= rng:
            bound = corollary_pulses(alpha, dz, int(a[0]))
            if reach[i] < 0 or reach[i] > bound:
                exceeded += 1
    reached = reach >= 0
    success = reached & (reach <= n_o)
    pulses = reach[reached].astype(np.float64)
    abs_final = np.abs(final).astype(np.float64)
    return {
        "episodes": n,
        "initial_inside": int(sum(1 for s in errors if abs(s[0]) <= dz)),
        "success": int(success.sum()),
        "success_rate": float(success.mean()) if n else None,
        "reached_rate": float(reached.mean()) if n else None,
        "max_pulses": n_o,
        "pulses": stats(pulses),
        "over_max_pulses": int((reached & (reach > n_o)).sum() + (~reached).sum()),
        "corollary_exceeded": exceeded,
        "contraction": {
            "cycles": cycles,
            "contracting": contracting,
            "fraction": contracting / cycles if cycles else None,
            "alpha": alpha,
        },
        "time_to_position": stats(pulses * pulse_period),
        "final_error": {
            **stats(abs_final),
            "within_deadzone": float((abs_final <= dz).mean()) if n else None,
            "histogram": histogram(final),
        },
    }


@dataclass
class Trace:
    """Control action and displacement against time of one episode (like Fig. 8 and 9).

    Attributes
    ----------
    episode : int
        Index of the episode.
    start, target : int
        Start reading and desired position [counts].
    sample_period : float
        Time between samples [s].
    pulse_torque, pulse_position : ndarray
        Pulse controller: torque [N·m] per sample, reading [counts] per sample (element 0 at
        the start).
    pid_torque, pid_position : ndarray or None
        The PID baseline on the same episode: torque [N·m] per sample, reading [counts] per
        sample (element 0 at the start); None without the baseline.
    pid_rest_time : float or None
        When the PID's joint stalled for good; NaN if it still moved at the end [s].
    """

    episode: int
    start: int
    target: int
    sample_period: float
    pulse_torque: np.ndarray
    pulse_position: np.ndarray
    pid_torque: np.ndarray | None = None
    pid_position: np.ndarray | None = None
    pid_rest_time: float | None = None


def trace_episodes(starts: np.ndarray, goals: np.ndarray) -> list[int]:
    """The episodes whose initial error is closest to the displacements of Fig. 8 and 9.

    Parameters
    ----------
    starts : ndarray of int64
        Start reading of each episode [counts].
    goals : ndarray of int64
        Target of each episode [counts].

    Returns
    -------
    list of int
        One episode index per :data:`FIGURE_DISPLACEMENTS`, in that order, each distinct
        (fewer when there are fewer episodes).
    """
    offsets = goals - starts
    picked: list[int] = []
    for d in FIGURE_DISPLACEMENTS:
        order = np.argsort(np.abs(offsets - d), kind="stable")
        for i in order:
            if int(i) not in picked:
                picked.append(int(i))
                break
    return picked


def pulse_traces(
    result: ClosedLoopResult, group: RigGroup, wanted: list[int], sample_period: float
) -> list[Trace]:
    """The pulse controller's traces of the wanted episodes that ran on one rig.

    Parameters
    ----------
    result : ClosedLoopResult
        The episodes of ``group``, run with ``traces=True`` (:func:`toolkit.sim.run_episodes`).
    group : RigGroup
        The rig and its episodes, in the order of ``result``.
    wanted : list of int
        Episodes to trace, indices over all rigs (:func:`trace_episodes`).
    sample_period : float
        Time between samples of the traces [s].

    Returns
    -------
    list of Trace
        The wanted episodes of this rig, in the order of ``wanted``, without the PID baseline.
    """
    out = []
    for local, episode in enumerate(group.episodes):
        if int(episode) in wanted:
            ep = result.episodes[local]
            assert ep.torque is not None and ep.position is not None
            out.append(
                Trace(
                    episode=int(episode),
                    start=ep.start,
                    target=ep.target,
                    sample_period=sample_period,
                    pulse_torque=ep.torque,
                    pulse_position=ep.position,
                )
            )
    out.sort(key=lambda t: wanted.index(t.episode))
    return out


@dataclass
class RigGroup:
    """One rig of the run and the episodes on it.

    Attributes
    ----------
    rig : Rig
        The rig: the nominal one, or a perturbed draw of it.
    episodes : ndarray of int64
        Indices of the episodes that run on it, over all rigs.
    seed : int
        Seed of its episodes' sub-count positions and friction drifts, for the pulse
        controller (:func:`toolkit.sim.run_episodes`) and the PID baseline alike; for a
        perturbed rig, also the seed of its perturbation.
    factors : dict of str to float
        Perturbed rig parameter -> its value over the nominal rig's [-]; empty for the nominal
        rig.
    """

    rig: Rig
    episodes: np.ndarray
    seed: int
    factors: dict[str, float] = field(default_factory=dict)
