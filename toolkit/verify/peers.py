"""The peer controllers beside the table: run on the episodes of a verification, and the figures
every controller is compared by.

:func:`run_peers` tunes each peer of :mod:`toolkit.sim.peers` on the nominal rig with the PID's
search budget (:func:`toolkit.sim.peers.search`) and runs it on every rig of the run, on the same
starts, targets, sub-count positions and drifts as the table and the PID, with the table's pulse
period and an episode as long as the PID's (``max_pulses`` pulse periods by default).
:func:`controller_figures` computes, from any controller's error sequences, the figures of the
like-for-like comparison: success (inside the table's deadzone at the end of the episode, within
the table's ``max_pulses`` for a pulse controller), the final |error| (median, p95, max), pulses
and time to settle (median, p95, max), limit cycles and overshoots.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolkit.errors import UsageError
from toolkit.sim.peers import PEERS, limit_cycles, overshoots, run_peer, search
from toolkit.sim.pid import PidGains
from toolkit.sim.rig import Rig
from toolkit.verify.episodes import RigGroup, percentile, settling_pulses

__all__ = [
    "BASELINES",
    "PeerRun",
    "controller_figures",
    "parse_baselines",
    "run_peers",
    "table_figures",
]

BASELINES = ("pid", *PEERS)
"""The baselines a verification or a comparison can put beside the table."""


def parse_baselines(text: str | Sequence[str]) -> tuple[str, ...]:
    """The baselines named: ``"all"``, ``"none"``, or names of :data:`BASELINES`, comma-separated.

    Parameters
    ----------
    text : str or sequence of str
        The names.

    Returns
    -------
    tuple of str
        In the order of :data:`BASELINES`, each once.

    Raises
    ------
    UsageError
        An unknown name.
    """
    names = [n.strip() for n in (text.split(",") if isinstance(text, str) else text)]
    names = [n for n in names if n]
    if names == ["all"]:
        return BASELINES
    if names == ["none"]:
        return ()
    unknown = [n for n in names if n not in BASELINES]
    if unknown:
        raise UsageError(
            f"unknown baseline {unknown[0]!r}; choose from {', '.join(BASELINES)}, all or none"
        )
    return tuple(b for b in BASELINES if b in names)


def _summary(values: np.ndarray) -> dict[str, float | None]:
    """Median, 95th percentile and maximum (observed values; None when empty)."""
    return {
        "median": percentile(values, 50),
        "p95": percentile(values, 95),
        "max": float(values.max()) if values.size else None,
    }


def controller_figures(
    errors: Sequence[Sequence[int]] | None,
    final: np.ndarray,
    settle_time: np.ndarray,
    pulses: np.ndarray | None,
    *,
    deadzone: int,
    success: np.ndarray | None = None,
) -> dict[str, Any]:
    """The figures of the like-for-like comparison, for any controller.

    Parameters
    ----------
    errors : sequence of sequences of int, optional
        Per episode the error at the start and after every pulse [counts]; None for a
        controller without pulses (the PID): no limit cycles or overshoots then.
    final : ndarray of int64
        Final error per episode [counts].
    settle_time : ndarray
        Time to settle inside the deadzone per episode, NaN where it did not [s].
    pulses : ndarray of int64, optional
        Pulses to settle per episode (those that did not settle are left out) [-].
    deadzone : int
        The table's deadzone [counts].
    success : ndarray of bool, optional
        Per episode whether it succeeded; by default, inside the deadzone at the end.

    Returns
    -------
    dict
        ``episodes``, ``success_rate``, ``final_error`` (median, p95, max of |e| [counts]),
        ``pulses`` (median, p95, max [-]; None without pulses), ``time_to_settle`` (median,
        p95, max [s]), ``limit_cycles`` and ``overshoots`` (episodes [-]; None without pulses).
    """
    final = np.abs(np.asarray(final, dtype=np.int64)).astype(np.float64)
    ok = final <= deadzone if success is None else np.asarray(success, dtype=bool)
    settled = np.isfinite(settle_time)
    return {
        "episodes": int(final.size),
        "success_rate": float(ok.mean()) if final.size else None,
        "final_error": _summary(final),
        "pulses": None if pulses is None else _summary(np.asarray(pulses, float)[settled]),
        "time_to_settle": _summary(np.asarray(settle_time, float)[settled]),
        "limit_cycles": None if errors is None else limit_cycles(errors, deadzone),
        "overshoots": None if errors is None else overshoots(errors, deadzone),
    }


def table_figures(
    errors: Sequence[Sequence[int]], deadzone: int, max_pulses: int, pulse_period: float
) -> dict[str, Any]:
    """:func:`controller_figures` of a table's episodes: success inside its ``deadzone`` within
    its ``max_pulses``, time to settle pulses × ``pulse_period``.

    Parameters
    ----------
    errors : sequence of sequences of int
        Per episode the error at the start and after every pulse [counts].
    deadzone : int
        The table's deadzone [counts].
    max_pulses : int
        Its Corollary 2.1 bound [-].
    pulse_period : float
        Time between pulses [s].

    Returns
    -------
    dict
    """
    reach = settling_pulses(errors, deadzone)
    settled = reach >= 0
    final = np.array([seq[-1] for seq in errors], dtype=np.int64)
    return controller_figures(
        errors,
        final,
        np.where(settled, reach * pulse_period, np.nan),
        np.where(settled, reach, 0),
        deadzone=deadzone,
        success=settled & (reach <= max_pulses),
    )


@dataclass(frozen=True)
class PeerRun:
    """A peer controller over every episode of a verification (all rigs).

    Attributes
    ----------
    name : str
        The controller (:data:`toolkit.sim.peers.PEERS`).
    parameters : dict
        The parameters searched on the nominal rig (amplitude [N·m], scales and gains [-]).
    search : dict
        The search (:meth:`toolkit.sim.peers.PeerSearch.to_dict`).
    duration : float
        Length of each episode [s].
    final_errors : ndarray of int64
        Error at the end of each episode [counts].
    pulses : ndarray of int64
        Pulses (impulses) each episode applied [-].
    settle_time : ndarray
        Time from which each episode stayed inside the deadzone, NaN where it did not [s].
    figures : dict
        :func:`controller_figures` of its episodes.
    """

    name: str
    parameters: dict[str, float]
    search: dict[str, Any]
    duration: float
    final_errors: np.ndarray
    pulses: np.ndarray
    settle_time: np.ndarray
    figures: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """The run as a plain dictionary (for the JSON summary)."""
        return {
            "parameters": dict(self.parameters),
            "search": self.search,
            "duration": self.duration,
            **self.figures,
        }


def run_peers(
    names: Sequence[str],
    rig: Rig,
    groups: Sequence[RigGroup],
    starts: np.ndarray,
    goals: np.ndarray,
    *,
    deadzone: int,
    pulse_period: float,
    duration: float,
    targets: int,
    gains: PidGains | None,
    tick: Callable[[int], None] = lambda done: None,
) -> dict[str, PeerRun]:
    """Tune each peer on ``rig`` and run it on every rig of ``groups``.

    Parameters
    ----------
    names : sequence of str
        Peers of :data:`toolkit.sim.peers.PEERS`.
    rig : Rig
        The nominal rig, where the parameters are searched.
    groups : sequence of RigGroup
        The rigs of the run and their episodes (and seeds).
    starts, goals : ndarray of int64
        Every episode's start and target [counts].
    deadzone : int
        The table's deadzone [counts].
    pulse_period : float
        The table's pulse period [s].
    duration : float
        Length of an episode, the PID's [s]: ``duration / pulse_period`` pulses.
    targets : int
        Largest |target − start| of the tuning episodes [counts].
    gains : PidGains or None
        The PID of the hybrid controller (the searched PID's); needed for ``impulse`` only.
    tick : callable(int)
        Called with the episodes finished.

    Returns
    -------
    dict of str to PeerRun
    """
    pulses_per_episode = max(1, round(duration / pulse_period))
    out: dict[str, PeerRun] = {}
    for name in names:
        if name not in PEERS:
            raise UsageError(f"unknown peer controller {name!r}")
        found = search(
            rig,
            name,
            targets=targets,
            deadzone=deadzone,
            pulse_period=pulse_period,
            max_pulses=pulses_per_episode,
            gains=gains,
        )
        n = starts.size
        final = np.zeros(n, dtype=np.int64)
        pulses = np.zeros(n, dtype=np.int64)
        times = np.full(n, np.nan)
        errors: list[tuple[int, ...]] = [()] * n
        for g in groups:
            res = run_peer(
                g.rig,
                name,
                found.parameters,
                starts[g.episodes],
                goals[g.episodes],
                deadzone=deadzone,
                pulse_period=pulse_period,
                max_pulses=pulses_per_episode,
                gains=gains,
                seed=g.seed,
            )
            final[g.episodes] = res.final_errors
            pulses[g.episodes] = res.pulses
            times[g.episodes] = res.time_to_position
            for k, e in enumerate(g.episodes):
                errors[int(e)] = res.errors[k]
            tick(int(g.episodes.size))
        figures = controller_figures(errors, final, times, pulses, deadzone=deadzone)
        out[name] = PeerRun(
            name,
            dict(found.parameters),
            found.to_dict(),
            pulses_per_episode * pulse_period,
            final,
            pulses,
            times,
            figures,
        )
    return out
