"""The results of a verification: per-runtime episodes, their agreement, the PID baseline.

:class:`Agreement` is what :func:`toolkit.verify.check_agreement` returns: whether every runtime
gives the reference's pulses, on every error of the static check and pulse for pulse in closed
loop, with no verdict on the table. :class:`Verification` is what :func:`toolkit.verify.verify`
returns: the same agreement, the figures of every runtime held against the guarantee (Theorem
2.1, Corollary 2.1), the PID baseline and the verdict; it draws its figures and writes its report
through :mod:`toolkit.report`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit.controller import ControllerTable, table_sha256
from toolkit.io import json_text, jsonable
from toolkit.sim import Rig
from toolkit.verify.episodes import RigGroup, Trace

if TYPE_CHECKING:
    import pandas as pd

    from toolkit.verify.peers import PeerRun

__all__ = ["Agreement", "EpisodeCap", "PidRun", "RuntimeRun", "Verification"]


@dataclass(frozen=True)
class EpisodeCap:
    """The pulses after which an episode stops even outside the deadzone, and why that many.

    Attributes
    ----------
    pulses : int
        The cap [-].
    max_pulses : int
        The table's n_o, the pulses Corollary 2.1 promises from within the range [-].
    approach : int
        Coarse approach: pulses to bring the largest initial error within the range before the
        guarantee applies; 0 when every target is within the range [-].
    given : bool
        The cap was given by the caller rather than the default.
    """

    pulses: int
    max_pulses: int
    approach: int
    given: bool = False

    @property
    def text(self) -> str:
        """The cap and its parts, as the summary states them."""
        parts = f"max_pulses {self.max_pulses} + coarse approach {self.approach}"
        need = self.max_pulses + self.approach
        if self.given:
            return f"episode cap {self.pulses} pulses, as given ({parts} = {need})"
        if self.pulses == need:
            return f"episode cap {self.pulses} pulses = {parts}"
        return f"episode cap {self.pulses} pulses, the least default ({parts} = {need})"


@dataclass
class RuntimeRun:
    """The episodes of one runtime and their figures.

    Attributes
    ----------
    name : str
        The runtime.
    description : str
        What ran (file, symbol, compiler).
    folder : str or None
        The export folder given; None for the reference or a temporary export.
    figures : dict
        :func:`episode_figures` of every episode.
    errors : list of tuple of int
        Per episode, the errors before and after every pulse [counts].
    pulses : ndarray of int64
        Pulses applied per episode [-].
    final_errors : ndarray of int64
        Error at the end of each episode [counts].
    digests : list of bytes
        Per episode, a digest of its pulse sequence.
    static_checked : int
        Errors on which the runtime was compared with the reference, outside the episodes.
    static_mismatches : list of int
        Those errors where it differed (the first 20).
    static_mismatch_count : int
        How many errors differed.
    inconsistent : int
        Errors for which the runtime returned different pulses at different calls.
    calls : int
        Controller calls (pulse periods in lockstep).
    seconds : float
        Wall time of the episodes [s] (not in the JSON summary: not reproducible).
    differing_episodes : int
        Episodes whose pulse sequence differs from the first runtime's (0 until compared).
    """

    name: str
    description: str
    folder: str | None
    figures: dict[str, Any]
    errors: list[tuple[int, ...]]
    pulses: np.ndarray
    final_errors: np.ndarray
    digests: list[bytes]
    static_checked: int
    static_mismatches: list[int]
    static_mismatch_count: int
    inconsistent: int
    calls: int
    seconds: float
    differing_episodes: int = 0

    @property
    def success_rate(self) -> float:
        """Fraction of episodes inside the deadzone within ``max_pulses`` pulses."""
        return float(self.figures["success_rate"] or 0.0)


@dataclass
class PidRun:
    """The PID baseline over every episode (all rigs).

    Attributes
    ----------
    final_errors : ndarray of int64
        Error (target − reading) at the end of each episode [counts].
    rest_time : ndarray
        Time at which each joint was found stalled for good; NaN when it still moved at the end
        of the episode [s].
    time_to_position : ndarray
        Time from which each episode's error stayed within the deadzone; NaN when it ended
        outside [s].
    duration : float
        Length of each episode: by default the pulse controller's budget, max_pulses × pulse
        period [s].
    gains : dict
        The gains searched on the nominal rig (:meth:`toolkit.sim.pid.PidGains.to_dict`).
    search : dict
        The search (:meth:`toolkit.sim.pid.PidSearch.to_dict`): budget, objective, candidates.
    stall_band : float
        Error below which proportional torque and integral limit cannot break static friction
        on the nominal rig; 0 when the integral may exceed it [counts].
    figures : dict
        ``episodes``; ``final_error``: mean, p95, max of |e| [counts], the fraction within the
        deadzone and the histogram of the signed final errors; ``time_to_position``: mean, p95,
        max [s] over the episodes that ended in the deadzone.
    """

    final_errors: np.ndarray
    rest_time: np.ndarray
    time_to_position: np.ndarray
    duration: float
    gains: dict[str, Any]
    search: dict[str, Any]
    stall_band: float
    figures: dict[str, Any]


class Agreement:
    """The result of :func:`toolkit.verify.check_agreement`: do the runtimes give the
    reference's pulses? No success rate, no PID, no verdict on the table.

    Attributes
    ----------
    table : ControllerTable
        The controller under test.
    rig : Rig
        The nominal rig.
    groups : list of RigGroup
        The rigs the episodes ran on (one, or the perturbed rigs).
    runs : dict of str to RuntimeRun
        Per runtime, in the order run; the first is the one the others are compared with
        episode by episode.
    starts, targets : ndarray of int64
        The episodes [counts].
    cap : EpisodeCap
        The pulses after which an episode stopped.
    settings : dict
        The options of the run: episodes, seed, targets [counts], perturb, rigs, runtimes,
        max_episode_pulses, coarse_approach_pulses.
    """

    agreement_only = True
    """The run checked agreement only (:class:`Verification` also checks success)."""

    def __init__(
        self,
        *,
        table: ControllerTable,
        rig: Rig,
        groups: list[RigGroup],
        runs: dict[str, RuntimeRun],
        starts: np.ndarray,
        targets: np.ndarray,
        cap: EpisodeCap,
        settings: dict[str, Any],
    ) -> None:
        self.table = table
        self.rig = rig
        self.groups = groups
        self.runs = runs
        self.starts = starts
        self.targets = targets
        self.cap = cap
        self.settings = settings

    primary = property(lambda self: next(iter(self.runs)), doc="The first runtime run.")

    @property
    def agreed(self) -> bool:
        """True when every runtime gave the same pulse sequence in every episode and matched
        the reference on every error of the static check."""
        return all(
            r.differing_episodes == 0 and r.static_mismatch_count == 0 and r.inconsistent == 0
            for r in self.runs.values()
        )

    def _header(self, what: str) -> str:
        """The first lines of the summary: the rig, the episodes, the table and the cap."""
        t = self.table
        perturbed = (
            f" perturbed ±{self.settings['perturb']:g} ({len(self.groups)} rigs)"
            if self.settings["perturb"]
            else ""
        )
        return (
            f"{what} on rig {self.rig.name}{perturbed}: {self.settings['episodes']} episodes, "
            f"targets within ±{self.settings['targets']} counts, seed {self.settings['seed']}; "
            f"deadzone {t.deadzone} counts, alpha {t.alpha:g}, max_pulses {t.max_pulses}, pulse "
            f"period {t.pulse_period:g} s; "
            + (
                "out-of-sample certificate (toolkit certify)"
                if t.out_of_sample is not None
                else "design only — not certified"
            )
            + f"\n  {self.cap.text}"
        )

    def _agreement_lines(self) -> list[str]:
        """One line per runtime: episodes that differ from the first, errors that differ from
        the reference."""
        first = self.primary
        return [
            f"  agreement {r.name:<9} {r.differing_episodes} of {len(r.digests)} episodes "
            f"differ from {first}; {r.static_mismatch_count} of {r.static_checked} errors "
            "differ from the reference"
            + (f"; {r.inconsistent} errors gave varying pulses" if r.inconsistent else "")
            for r in self.runs.values()
        ]

    def summary(self) -> str:
        """The agreement as text for the terminal, ending in AGREED or DISAGREED."""
        lines = [self._header("agreement only"), *self._agreement_lines()]
        differ = [
            r.name
            for r in self.runs.values()
            if r.differing_episodes or r.static_mismatch_count or r.inconsistent
        ]
        scope = (
            "agreement only: no success rate, no PID baseline, no verdict on the table or "
            f"on rig {self.rig.name}"
        )
        if differ:
            verb = "differs" if len(differ) == 1 else "differ"
            lines.append(f"DISAGREED: {', '.join(differ)} {verb} from the reference ({scope})")
        else:
            lines.append(f"AGREED: every runtime gave the reference's pulses ({scope})")
        return "\n".join(lines)

    def _table_dict(self) -> dict[str, Any]:
        t = self.table
        return {
            "sha256": table_sha256(t),
            "input_sha256": t.provenance.get("input_sha256"),
            "alpha": t.alpha,
            "range": t.range,
            "deadzone": t.deadzone,
            "max_pulses": t.max_pulses,
            "sample_period": t.sample_period,
            "pulse_period": t.pulse_period,
            "nodes": len(t.torques),
            "certified": t.out_of_sample is not None,
        }

    def _agreement_dict(self, run: RuntimeRun) -> dict[str, Any]:
        return {
            "compared_with": self.primary,
            "differing_episodes": run.differing_episodes,
            "static_checked": run.static_checked,
            "static_mismatches": run.static_mismatch_count,
            "static_mismatch_errors": run.static_mismatches,
            "inconsistent_errors": run.inconsistent,
        }

    def to_dict(self) -> dict[str, Any]:
        """The JSON summary: the agreement of every runtime, no timestamps, no temporary paths."""
        return {
            "schema_version": 1,
            "agreement_only": True,
            "agreed": self.agreed,
            "settings": dict(self.settings),
            "table": self._table_dict(),
            "rig": {
                "name": self.rig.name,
                "rigs": [
                    {"name": g.rig.name, "episodes": int(g.episodes.size), "factors": g.factors}
                    for g in self.groups
                ],
            },
            "runtimes": {
                r.name: {
                    "description": r.description,
                    "export": r.folder,
                    "agreement": self._agreement_dict(r),
                }
                for r in self.runs.values()
            },
        }

    def to_json(self) -> str:
        """:meth:`to_dict` as text (sorted keys, two-space indents)."""
        return json_text(jsonable(self.to_dict()))

    def __repr__(self) -> str:
        return f"Agreement({', '.join(self.runs)}; agreed={self.agreed})"


class Verification(Agreement):
    """The result of :func:`toolkit.verify.verify`: per-runtime figures, agreement, the PID
    baseline.

    Attributes
    ----------
    table : ControllerTable
        The controller under test.
    rig : Rig
        The nominal rig.
    groups : list of RigGroup
        The rigs the episodes ran on (one, or the perturbed rigs).
    runs : dict of str to RuntimeRun
        Per runtime, in the order requested.
    pid : PidRun or None
        The conventional baseline.
    peers : dict of str to PeerRun
        The peer controllers run beside it (:mod:`toolkit.verify.peers`), by name.
    traces : list of Trace
        Episodes for the Fig. 8/9-like figure.
    starts, targets : ndarray of int64
        The episodes [counts].
    cap : EpisodeCap
        The pulses after which an episode stopped.
    settings : dict
        The options of the run: episodes, seed, targets [counts], min_success, perturb, rigs,
        runtimes, max_episode_pulses, coarse_approach_pulses, pid, pid_duration [s].
    """

    agreement_only = False

    def __init__(
        self,
        *,
        table: ControllerTable,
        rig: Rig,
        groups: list[RigGroup],
        runs: dict[str, RuntimeRun],
        pid: PidRun | None,
        traces: list[Trace],
        starts: np.ndarray,
        targets: np.ndarray,
        cap: EpisodeCap,
        settings: dict[str, Any],
        peers: dict[str, PeerRun] | None = None,
    ) -> None:
        super().__init__(
            table=table,
            rig=rig,
            groups=groups,
            runs=runs,
            starts=starts,
            targets=targets,
            cap=cap,
            settings=settings,
        )
        self.pid = pid
        self.peers = dict(peers or {})
        self.traces = traces

    min_success = property(lambda self: float(self.settings["min_success"]))
    primary = property(lambda self: next(iter(self.runs)), doc="The first runtime requested.")

    @property
    def passed(self) -> bool:
        """Every runtime reaches the deadzone within ``max_pulses`` in at least ``min_success``
        of the episodes, and the runtimes agree (:attr:`agreed`)."""
        return self.agreed and all(r.success_rate >= self.min_success for r in self.runs.values())

    @property
    def pid_ratio(self) -> dict[str, float | None]:
        """PID final |error| over the pulse controller's (first runtime): mean and p95, each
        denominator at least one count (the encoder's resolution)."""
        if self.pid is None:
            return {"mean": None, "p95": None}
        mine = self.runs[self.primary].figures["final_error"]
        theirs = self.pid.figures["final_error"]
        return {
            k: (
                theirs[k] / max(mine[k], 1.0)
                if theirs[k] is not None and mine[k] is not None
                else None
            )
            for k in ("mean", "p95")
        }

    def to_frame(self) -> pd.DataFrame:
        """Per-runtime figures, one row each, and a ``pid`` row with the baseline's final error.

        Columns: runtime, episodes, success_rate, reached_rate, max_pulses, pulses_mean,
        pulses_p95, pulses_max, contraction, time_mean, time_p95, time_max [s], final_mean,
        final_p95, final_max [counts, |e|], within_deadzone, differing_episodes,
        static_mismatches.
        """
        import pandas as pd

        rows = []
        for r in self.runs.values():
            f = r.figures
            rows.append(
                {
                    "runtime": r.name,
                    "episodes": f["episodes"],
                    "success_rate": f["success_rate"],
                    "reached_rate": f["reached_rate"],
                    "max_pulses": f["max_pulses"],
                    "pulses_mean": f["pulses"]["mean"],
                    "pulses_p95": f["pulses"]["p95"],
                    "pulses_max": f["pulses"]["max"],
                    "contraction": f["contraction"]["fraction"],
                    "time_mean": f["time_to_position"]["mean"],
                    "time_p95": f["time_to_position"]["p95"],
                    "time_max": f["time_to_position"]["max"],
                    "final_mean": f["final_error"]["mean"],
                    "final_p95": f["final_error"]["p95"],
                    "final_max": f["final_error"]["max"],
                    "within_deadzone": f["final_error"]["within_deadzone"],
                    "differing_episodes": r.differing_episodes,
                    "static_mismatches": r.static_mismatch_count,
                }
            )
        if self.pid is not None:
            fe = self.pid.figures["final_error"]
            tt = self.pid.figures["time_to_position"]
            rows.append(
                {
                    "runtime": "pid",
                    "episodes": self.pid.figures["episodes"],
                    "time_mean": tt["mean"],
                    "time_p95": tt["p95"],
                    "time_max": tt["max"],
                    "final_mean": fe["mean"],
                    "final_p95": fe["p95"],
                    "final_max": fe["max"],
                    "within_deadzone": fe["within_deadzone"],
                }
            )
        return pd.DataFrame(rows)

    def summary(self) -> str:
        """The figures as text for the terminal, ending in PASSED or FAILED."""
        lines = [self._header("verify")]
        cap = self.settings["max_episode_pulses"]
        for r in self.runs.values():
            f = r.figures
            p, tt, fe, c = f["pulses"], f["time_to_position"], f["final_error"], f["contraction"]
            lines.append(
                f"  {r.name:<9} success {f['success_rate']:.2%} within {f['max_pulses']} pulses "
                f"(reached {f['reached_rate']:.2%} within {cap}); "
                f"pulses mean {_fmt(p['mean'])} p95 {_fmt(p['p95'])} max {_fmt(p['max'])}; "
                f"time p95 {_fmt(tt['p95'], 's')}; contraction "
                f"{_fmt(c['fraction'], '%')} of {c['cycles']} cycles; final |e| mean "
                f"{_fmt(fe['mean'])} p95 {_fmt(fe['p95'])} max {_fmt(fe['max'])} counts"
            )
        lines += self._agreement_lines()
        if self.pid is not None:
            fe = self.pid.figures["final_error"]
            tt = self.pid.figures["time_to_position"]
            g = self.pid.gains
            ratio = self.pid_ratio
            lines.append(
                f"  pid       {self.pid.duration:g} s per episode, searched gains (bandwidth "
                f"{g['bandwidth'] * g['sample_period'] / (2 * math.pi):.3g} of the sampling rate, "
                f"integral x{g['integral_scale']:g}); within the deadzone "
                f"{_fmt(fe['within_deadzone'], '%')}; time p95 {_fmt(tt['p95'], 's')}; final |e| "
                f"mean {_fmt(fe['mean'])} p95 {_fmt(fe['p95'])} max {_fmt(fe['max'])} counts: "
                f"{_fmt(ratio['mean'])}x the pulse controller's mean, {_fmt(ratio['p95'])}x its p95"
            )
        for p in self.peers.values():
            f = p.figures
            fe, pu = f["final_error"], f["pulses"]
            lines.append(
                f"  {p.name:<9} {p.duration:g} s per episode, searched ({_params(p.parameters)}); "
                f"within the deadzone {_fmt(f['success_rate'], '%')}; pulses median "
                f"{_fmt(pu['median'])} p95 {_fmt(pu['p95'])} max {_fmt(pu['max'])}; final |e| "
                f"median {_fmt(fe['median'])} p95 {_fmt(fe['p95'])} max {_fmt(fe['max'])} "
                f"counts; limit cycles {f['limit_cycles']}, overshoots {f['overshoots']}"
            )
        verdict = "PASSED" if self.passed else "FAILED"
        why = []
        low = [r.name for r in self.runs.values() if r.success_rate < self.min_success]
        if low:
            why.append(f"success below {self.min_success:.2%} for {', '.join(low)}")
        if not self.agreed:
            why.append("runtimes disagree")
        lines.append(
            f"{verdict}"
            + (f": {'; '.join(why)}" if why else f" (min success {self.min_success:.2%})")
        )
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """The JSON summary: every figure, no timestamps, no temporary paths."""
        t = self.table
        runtimes = {
            r.name: {
                "description": r.description,
                "export": r.folder,
                **r.figures,
                "agreement": self._agreement_dict(r),
            }
            for r in self.runs.values()
        }
        out: dict[str, Any] = {
            "schema_version": 1,
            "passed": self.passed,
            "agreed": self.agreed,
            "settings": dict(self.settings),
            "table": self._table_dict(),
            "rig": {
                "name": self.rig.name,
                "rigs": [
                    {
                        "name": g.rig.name,
                        "episodes": int(g.episodes.size),
                        "factors": g.factors,
                        "success_rate": {r.name: _group_rate(r, g, t) for r in self.runs.values()},
                    }
                    for g in self.groups
                ],
            },
            "runtimes": runtimes,
            "pid": None,
        }
        if self.pid is not None:
            out["pid"] = {
                "gains": self.pid.gains,
                "stall_band": self.pid.stall_band,
                "search": self.pid.search,
                "duration": self.pid.duration,
                "stalled": int(np.isfinite(self.pid.rest_time).sum()),
                **self.pid.figures,
                "ratio_to_pulse": self.pid_ratio,
            }
        out["peers"] = {name: p.to_dict() for name, p in self.peers.items()}
        out["like_for_like"] = self.like_for_like
        return out

    @property
    def like_for_like(self) -> dict[str, dict[str, Any]]:
        """Every controller of the run by the same figures (:mod:`toolkit.verify.peers`): the
        table on its first runtime, the PID, the peers; empty without any baseline."""
        if self.pid is None and not self.peers:
            return {}
        from toolkit.verify.peers import controller_figures, table_figures

        t, run = self.table, self.runs[self.primary]
        out = {"table": table_figures(run.errors, t.deadzone, t.max_pulses, t.pulse_period)}
        if self.pid is not None:
            reach = self.pid.time_to_position
            out["pid"] = controller_figures(None, self.pid.final_errors, reach, None,
                                            deadzone=t.deadzone)  # fmt: skip
        out.update({name: p.figures for name, p in self.peers.items()})
        return out

    def plot(self, kind: str = "episodes", ax: Any = None) -> Any:
        """One of the report's figures (see :func:`toolkit.report.plot`).

        Parameters
        ----------
        kind : {"episodes", "pulses", "final_error", "contraction", "margin"}
            The figure.
        ax : matplotlib Axes, optional
            Where to draw (not for ``episodes``, which draws a whole figure).

        Returns
        -------
        matplotlib Figure or Axes
        """
        from toolkit.report import plot

        return plot(self, kind, ax=ax)

    def write_report(self, out: str | os.PathLike[str], *, force: bool = False) -> Path:
        """Write the HTML report, its PNG figures and ``summary.json`` into the folder ``out``
        (atomically); returns the path of ``index.html``.

        Parameters
        ----------
        out : path-like
            The folder; it must not exist or be empty, unless ``force``.
        force : bool
            Replace a non-empty folder.

        Returns
        -------
        Path
            ``out/index.html``.
        """
        from toolkit.report import write_report

        return write_report(self, out, force=force)

    def __repr__(self) -> str:
        rates = ", ".join(f"{r.name} {r.success_rate:.2%}" for r in self.runs.values())
        return f"Verification({rates}; passed={self.passed})"


def _group_rate(run: RuntimeRun, group: RigGroup, table: ControllerTable) -> float | None:
    """Success rate of a runtime on one rig's episodes."""
    if group.episodes.size == 0:
        return None
    ok = 0
    for i in group.episodes:
        a = np.abs(np.asarray(run.errors[int(i)]))
        inside = np.flatnonzero(a <= table.deadzone)
        ok += bool(inside.size and inside[0] <= table.max_pulses)
    return ok / group.episodes.size


def _params(parameters: dict[str, float]) -> str:
    """A peer's parameters as ``name value`` pairs."""
    return ", ".join(f"{k} {v:.3g}" for k, v in parameters.items())


def _fmt(value: float | None, unit: str = "") -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if unit == "%":
        return f"{value:.2%}"
    if unit == "s":
        return f"{value:.3g} s"
    return f"{value:.3g}"
