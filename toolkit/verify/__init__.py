"""``toolkit verify``: closed-loop Monte Carlo of every runtime of a controller on the bundled rig.

The paper's evidence is Fig. 8, Fig. 9 and "generally needs no more than six pulses" (section
4.4); ours is thousands of simulated episodes through the exact code that will run on the robot,
held against the guarantee the design printed (Theorem 2.1, Corollary 2.1). Each episode: a
random start, a target within ±``targets`` counts, then one pulse per pulse period computed by
the runtime under test, applied to the rig (``toolkit.sim.run_episodes``, the loop of eq. (6));
it ends inside the deadzone or after ``MAX_EPISODE_PULSES`` pulses.

The runtimes under test (:mod:`toolkit.verify.runtimes`) are the reference and the exports
(Python, C, ROS 1), each run from the code that will run on the robot; the episodes and their
figures are in :mod:`toolkit.verify.episodes`.

Every runtime sees the same starts, targets and sub-count positions (the same seeds), so equal
pulses give equal episodes; the pulse sequences of every episode are compared between runtimes,
and every runtime is also compared with the reference on every integer error around the range.
The conventional baseline (``toolkit.sim.pid``) runs on the same rig, starts and targets.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit._checks import check_fraction, check_int
from toolkit._stage import callable_as
from toolkit.controller import ControllerTable, as_controller, table_sha256
from toolkit.errors import UsageError
from toolkit.export.c import find_compiler
from toolkit.export.common import Runtime
from toolkit.io import json_text, jsonable
from toolkit.sim import Rig, load_rig, run_episodes
from toolkit.sim.pid import run_pid, search
from toolkit.sim.rig import PERTURBED
from toolkit.verify.episodes import (
    RigGroup,
    Trace,
    draw_episodes,
    episode_figures,
    histogram,
    pulse_traces,
    stats,
    trace_episodes,
)
from toolkit.verify.runtimes import (
    RUNTIMES,
    assign_exports,
    open_runtime,
    parse_runtimes,
    static_check,
    static_errors,
)

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "MAX_EPISODE_PULSES",
    "PERTURBED_RIGS",
    "RUNTIMES",
    "PidRun",
    "RigGroup",
    "RuntimeRun",
    "Verification",
    "draw_episodes",
    "episode_figures",
    "open_runtime",
    "parse_runtimes",
    "static_errors",
    "verify",
]

MAX_EPISODE_PULSES = 20
"""An episode stops after this many pulses even outside the deadzone [-]."""

PERTURBED_RIGS = 4
"""Rigs drawn for ``perturb > 0``; the episodes are shared out among them [-]."""


Progress = Callable[[int, int], None]


def _digest(pulses: Sequence[bytes]) -> bytes:
    """A digest of a pulse sequence (each pulse's float64 bytes, with its length)."""
    h = hashlib.blake2b(digest_size=16)
    for p in pulses:
        h.update(len(p).to_bytes(4, "little"))
        h.update(p)
    return h.digest()


class _Recorder:
    """Wraps a runtime as the closed-loop callback: records each error's pulse, checks that the
    runtime is a function of the error, and reports progress."""

    def __init__(self, runtime: Runtime, tick: Callable[[int], None]) -> None:
        self.runtime = runtime
        self.seen: dict[int, bytes] = {}
        self.inconsistent: set[int] = set()
        self.calls = 0
        self._tick = tick
        self._active: int | None = None

    def start(self, n: int) -> None:
        self._active = n

    def __call__(self, errors: np.ndarray) -> list[np.ndarray]:
        if self._active is not None and errors.size < self._active:
            self._tick(self._active - errors.size)
        self._active = errors.size
        out = []
        for e in errors:
            key = int(e)
            p = self.runtime.pulse(key)
            raw = p.tobytes()
            old = self.seen.setdefault(key, raw)
            if old != raw:
                self.inconsistent.add(key)
            out.append(p)
        self.calls += 1
        return out

    def finish(self) -> None:
        if self._active:
            self._tick(self._active)
        self._active = None

    def sequence(self, errors: Sequence[int], pulses: int) -> bytes:
        """Digest of the pulses applied in an episode: those for its first ``pulses`` errors."""
        return _digest([self.seen[int(e)] for e in errors[:pulses]])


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


# ---------------------------------------------------------------------------------------------
# The verification
# ---------------------------------------------------------------------------------------------
class Verification:
    """The result of :func:`verify`: per-runtime figures, agreement, the PID baseline.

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
    traces : list of Trace
        Episodes for the Fig. 8/9-like figure.
    starts, targets : ndarray of int64
        The episodes [counts].
    settings : dict
        The options of the run: episodes, seed, targets [counts], min_success, perturb, rigs,
        runtimes, max_episode_pulses, pid, pid_duration [s].
    """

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
        settings: dict[str, Any],
    ) -> None:
        self.table = table
        self.rig = rig
        self.groups = groups
        self.runs = runs
        self.pid = pid
        self.traces = traces
        self.starts = starts
        self.targets = targets
        self.settings = settings

    min_success = property(lambda self: float(self.settings["min_success"]))
    primary = property(lambda self: next(iter(self.runs)), doc="The first runtime requested.")

    @property
    def agreed(self) -> bool:
        """True when every runtime gave the same pulse sequence in every episode and matched
        the reference on every error of the static check."""
        return all(
            r.differing_episodes == 0 and r.static_mismatch_count == 0 and r.inconsistent == 0
            for r in self.runs.values()
        )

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
        """The figures as text for the terminal."""
        t = self.table
        lines = [
            f"verify on rig {self.rig.name}"
            + (
                f" perturbed ±{self.settings['perturb']:g} ({len(self.groups)} rigs)"
                if self.settings["perturb"]
                else ""
            )
            + f": {self.settings['episodes']} episodes, targets within ±{self.settings['targets']}"
            f" counts, seed {self.settings['seed']}; deadzone {t.deadzone} counts, alpha "
            f"{t.alpha:g}, max_pulses {t.max_pulses}, pulse period {t.pulse_period:g} s",
        ]
        for r in self.runs.values():
            f = r.figures
            p, tt, fe, c = f["pulses"], f["time_to_position"], f["final_error"], f["contraction"]
            lines.append(
                f"  {r.name:<9} success {f['success_rate']:.2%} within {f['max_pulses']} pulses "
                f"(reached {f['reached_rate']:.2%} within {self.settings['max_episode_pulses']}); "
                f"pulses mean {_fmt(p['mean'])} p95 {_fmt(p['p95'])} max {_fmt(p['max'])}; "
                f"time p95 {_fmt(tt['p95'], 's')}; contraction "
                f"{_fmt(c['fraction'], '%')} of {c['cycles']} cycles; final |e| mean "
                f"{_fmt(fe['mean'])} p95 {_fmt(fe['p95'])} max {_fmt(fe['max'])} counts"
            )
        first = self.primary
        for r in self.runs.values():
            lines.append(
                f"  agreement {r.name:<9} {r.differing_episodes} of {len(r.digests)} episodes "
                f"differ from {first}; {r.static_mismatch_count} of {r.static_checked} errors "
                "differ from the reference"
                + (f"; {r.inconsistent} errors gave varying pulses" if r.inconsistent else "")
            )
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
        runtimes = {}
        for r in self.runs.values():
            runtimes[r.name] = {
                "description": r.description,
                "export": r.folder,
                **r.figures,
                "agreement": {
                    "compared_with": self.primary,
                    "differing_episodes": r.differing_episodes,
                    "static_checked": r.static_checked,
                    "static_mismatches": r.static_mismatch_count,
                    "static_mismatch_errors": r.static_mismatches,
                    "inconsistent_errors": r.inconsistent,
                },
            }
        out: dict[str, Any] = {
            "schema_version": 1,
            "passed": self.passed,
            "agreed": self.agreed,
            "settings": dict(self.settings),
            "table": {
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
            },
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
        return out

    def to_json(self) -> str:
        """:meth:`to_dict` as text (sorted keys, two-space indents)."""
        return json_text(jsonable(self.to_dict()))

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


def _fmt(value: float | None, unit: str = "") -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if unit == "%":
        return f"{value:.2%}"
    if unit == "s":
        return f"{value:.3g} s"
    return f"{value:.3g}"


def _rig_groups(rig: Rig, episodes: int, perturb: float, rigs: int, seed: int) -> list[RigGroup]:
    """The rigs of the run: the nominal rig, or ``rigs`` perturbed draws sharing the episodes."""
    if perturb == 0.0:
        return [RigGroup(rig=rig, episodes=np.arange(episodes), seed=int(seed))]
    groups = []
    names = PERTURBED
    for k, part in enumerate(np.array_split(np.arange(episodes), min(rigs, episodes))):
        draw = int(np.random.default_rng([int(seed), 0x9E7, k]).integers(0, 2**31 - 1))
        other = rig.with_perturbation(perturb, draw)
        factors = {n: getattr(other, n) / getattr(rig, n) for n in names}
        groups.append(RigGroup(rig=other, episodes=part, seed=draw, factors=factors))
    return groups


def _check_rig(table: ControllerTable, rig: Rig) -> None:
    if abs(table.sample_period - rig.sample_period) > 1e-9 * rig.sample_period:
        raise UsageError(
            f"the table's pulses are sampled every {table.sample_period:g} s, rig {rig.name} "
            f"every {rig.sample_period:g} s: verify on the rig the table was designed for"
        )
    longest = table.capacity * table.sample_period
    if longest > table.pulse_period * (1 + 1e-9):
        raise UsageError(
            f"pulses of {longest:g} s do not fit the table's pulse period {table.pulse_period:g} s"
        )


@contextlib.contextmanager
def _workdir() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="toolkit-verify-") as tmp:
        yield Path(tmp)


def verify(
    controller: ControllerTable | Mapping[str, Any] | str | os.PathLike[str],
    *,
    rig: str | os.PathLike[str] | Rig = "paper",
    runtimes: str | Sequence[str] = ("python",),
    episodes: int = 1000,
    seed: int = 1,
    targets: int = 100,
    min_success: float = 0.99,
    perturb: float = 0.0,
    exports: Sequence[str | os.PathLike[str]] | Mapping[str, str | os.PathLike[str]] | None = None,
    progress: Progress | None = None,
    pid: bool = True,
    rigs: int = PERTURBED_RIGS,
    pid_duration: float | None = None,
    max_episode_pulses: int = MAX_EPISODE_PULSES,
) -> Verification:
    """Closed-loop Monte Carlo of a controller's runtimes on the bundled rig.

    Parameters
    ----------
    controller : ControllerTable, mapping or path
        The table (``controller.json`` or ``certified.json``), validated against its schema.
    rig : str, path or Rig
        A bundled preset (``paper``, ``benchtop``), a preset file, or a rig.
    runtimes : str or sequence of str
        Among ``reference``, ``python``, ``c``, ``ros1`` (``"python,c"`` is accepted).
    episodes : int
        Episodes per runtime [-].
    seed : int
        Seed of the starts, targets, sub-count positions, drifts and perturbed rigs.
    targets : int
        Largest |target − start| [counts].
    min_success : float
        Success rate (deadzone within ``max_pulses``) every runtime must reach to pass [-].
    perturb : float
        With ``perturb > 0`` the episodes run on ``rigs`` rigs whose inertia and friction levels
        are each drawn within ±perturb of the preset's (``Rig.with_perturbation``) [-].
    exports : sequence of paths or mapping, optional
        Export folders to run (kinds detected); runtimes without one are exported to a temporary
        folder from the table.
    progress : callable(done, total), optional
        Called as episodes finish (every runtime and the PID baseline).
    pid : bool
        Run the PID baseline on the same rigs, starts and targets.
    rigs : int
        Number of perturbed rigs [-].
    pid_duration : float, optional
        Length of a PID episode, the time the PID is given [s]; by default the pulse
        controller's budget, ``max_pulses`` × ``pulse_period`` of the table. The PID's gains
        are searched for it (:func:`toolkit.sim.pid.search`).
    max_episode_pulses : int
        Pulses after which an episode stops [-].

    Returns
    -------
    Verification

    Raises
    ------
    UsageError
        An unknown runtime, a bad option, a missing C compiler, an export folder that is not
        an export or not requested.
    DataError
        A table that fails its schema, an export whose provenance differs from the table.
    """
    table = as_controller(controller)
    the_rig = rig if isinstance(rig, Rig) else load_rig(rig)
    names = parse_runtimes(runtimes)
    n = check_int(episodes, "episodes", 1)
    span = check_int(targets, "targets", 1)
    seed_i = check_int(seed, "seed", 0)
    cap = check_int(max_episode_pulses, "max_episode_pulses", 1)
    n_rigs = check_int(rigs, "rigs", 1)
    need = check_fraction(min_success, "min_success", interval="[0, 1]")
    perturbation = check_fraction(perturb, "perturb", interval="[0, 1)")
    if pid_duration is None:
        pid_duration = table.max_pulses * table.pulse_period
    if pid and not (
        isinstance(pid_duration, int | float)
        and math.isfinite(pid_duration)
        and pid_duration >= the_rig.sample_period
    ):
        raise UsageError(
            f"pid_duration must be at least the sample period {the_rig.sample_period:g} s, got "
            f"{pid_duration!r}"
        )
    _check_rig(table, the_rig)
    folders = assign_exports(exports, names)
    if "c" in names:
        find_compiler()

    starts, goals = draw_episodes(the_rig, n, span, seed_i)
    groups = _rig_groups(the_rig, n, perturbation, n_rigs, seed_i)
    total = n * (len(names) + (1 if pid else 0))
    done = [0]

    def tick(k: int) -> None:
        done[0] += k
        if progress is not None:
            progress(min(done[0], total), total)

    period = table.pulse_period
    runs: dict[str, RuntimeRun] = {}
    traces: list[Trace] = []
    trace_index = trace_episodes(starts, goals)
    with _workdir() as work:
        opened = [
            open_runtime(name, table, rig=the_rig, workdir=work, folder=folders.get(name))
            for name in names
        ]
        try:
            for k, runtime in enumerate(opened):
                recorder = _Recorder(runtime, tick)
                errors: list[tuple[int, ...]] = [()] * n
                pulses = np.zeros(n, dtype=np.int64)
                t0 = time.perf_counter()
                for g in groups:
                    recorder.start(int(g.episodes.size))
                    result = run_episodes(
                        g.rig,
                        starts[g.episodes],
                        goals[g.episodes],
                        recorder,
                        max_pulses=cap,
                        pulse_period=period,
                        seed=g.seed,
                        traces=k == 0,
                    )
                    recorder.finish()
                    for local, ep in zip(g.episodes, result.episodes, strict=True):
                        errors[int(local)] = ep.errors
                        pulses[int(local)] = ep.pulses
                    if k == 0:
                        traces += pulse_traces(result, g, trace_index, the_rig.sample_period)
                seconds = time.perf_counter() - t0
                checked, bad = static_check(runtime, table)
                runs[runtime.name] = RuntimeRun(
                    name=runtime.name,
                    description=runtime.description,
                    folder=None
                    if runtime.temporary or runtime.folder is None
                    else str(runtime.folder),
                    figures=episode_figures(errors, table, period),
                    errors=errors,
                    pulses=pulses,
                    final_errors=np.array([e[-1] for e in errors], dtype=np.int64),
                    digests=[
                        recorder.sequence(e, int(p)) for e, p in zip(errors, pulses, strict=True)
                    ],
                    static_checked=checked,
                    static_mismatches=bad[:20],
                    static_mismatch_count=len(bad),
                    inconsistent=len(recorder.inconsistent),
                    calls=recorder.calls,
                    seconds=seconds,
                )
        finally:
            for runtime in opened:
                runtime.close()
    first = next(iter(runs.values()))
    for r in runs.values():
        r.differing_episodes = sum(a != b for a, b in zip(first.digests, r.digests, strict=True))

    pid_run = None
    if pid:
        pid_run = _run_pid(
            the_rig, groups, starts, goals, trace_index, traces, pid_duration, tick, table, span
        )
    settings = {
        "episodes": n,
        "seed": seed_i,
        "targets": span,
        "min_success": need,
        "perturb": perturbation,
        "rigs": len(groups),
        "runtimes": list(names),
        "max_episode_pulses": cap,
        "pid": bool(pid),
        "pid_duration": pid_duration if pid else None,
    }
    return Verification(
        table=table,
        rig=the_rig,
        groups=groups,
        runs=runs,
        pid=pid_run,
        traces=traces,
        starts=starts,
        targets=goals,
        settings=settings,
    )


def _run_pid(
    rig: Rig,
    groups: list[RigGroup],
    starts: np.ndarray,
    goals: np.ndarray,
    trace_index: list[int],
    traces: list[Trace],
    duration: float,
    tick: Callable[[int], None],
    table: ControllerTable,
    targets: int,
) -> PidRun:
    """The PID baseline, its gains searched on the nominal rig for the episodes' budget, run on
    every rig of the run."""
    found = search(rig, duration, targets=targets, deadzone=table.deadzone)
    gains = found.gains
    n = starts.size
    final = np.zeros(n, dtype=np.int64)
    rest = np.full(n, np.nan)
    reach = np.full(n, np.nan)
    by_episode = {t.episode: t for t in traces}
    length = duration
    for g in groups:
        local_trace = [k for k, e in enumerate(g.episodes) if int(e) in trace_index]
        reported = [0]

        def on_progress(d: int, total: int, reported: list[int] = reported) -> None:
            tick(d - reported[0])
            reported[0] = d

        res = run_pid(
            g.rig,
            starts[g.episodes],
            goals[g.episodes],
            gains,
            duration=duration,
            seed=g.seed,
            deadzone=table.deadzone,
            trace=local_trace,
            progress=on_progress,
        )
        length = res.duration
        final[g.episodes] = res.final_errors
        rest[g.episodes] = res.rest_time
        reach[g.episodes] = res.time_to_position
        for k in local_trace:
            t = by_episode.get(int(g.episodes[k]))
            if t is not None:
                t.pid_torque = res.torque[k]
                t.pid_position = res.position[k]
                t.pid_rest_time = float(res.rest_time[k])
    abs_final = np.abs(final).astype(np.float64)
    figures = {
        "episodes": n,
        "final_error": {
            **stats(abs_final),
            "within_deadzone": float((abs_final <= table.deadzone).mean()),
            "histogram": histogram(final),
        },
        "time_to_position": stats(reach[np.isfinite(reach)]),
    }
    return PidRun(
        final_errors=final,
        rest_time=rest,
        time_to_position=reach,
        duration=length,
        gains=gains.to_dict(),
        search=found.to_dict(),
        stall_band=gains.stall_band(rig),
        figures=figures,
    )


callable_as(__name__, verify)  # toolkit.verify(...) is toolkit.verify.verify(...)
