"""Running a verification, in the steps of the method: check the inputs, build the rigs, run the
runtimes, run the PID baseline, assemble the result.

:func:`verify` holds every runtime against the guarantee the table prints (Theorem 2.1,
Corollary 2.1) on a model of the table's rig; :func:`check_agreement` runs the same episodes
only to compare the runtimes with the reference pulse for pulse, on any rig that takes the
table's pulses, and gives no verdict on the table.

The episodes (:func:`toolkit.sim.run_episodes`) start at rest at their initial error: there is
no coarse controller before the pulses. An initial error beyond the table's range is approached
by the pulse controller's own pulses (:func:`coarse_approach`), after which Corollary 2.1 gives
``max_pulses``; the episode cap allows both (:func:`episode_cap`).
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from toolkit._checks import check_fraction, check_int
from toolkit.controller import ControllerTable, as_controller
from toolkit.errors import UsageError
from toolkit.evidence import check_evidence
from toolkit.export.c import find_compiler
from toolkit.export.common import Runtime
from toolkit.sim import Rig, load_rig, run_episodes
from toolkit.sim.pid import PidSearch, run_pid, search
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
from toolkit.verify.peers import parse_baselines, run_peers
from toolkit.verify.runtimes import assign_exports, open_runtime, parse_runtimes, static_check
from toolkit.verify.verification import Agreement, EpisodeCap, PidRun, RuntimeRun, Verification

__all__ = [
    "MAX_EPISODE_PULSES",
    "PERTURBED_RIGS",
    "Progress",
    "check_agreement",
    "check_can_move",
    "coarse_approach",
    "episode_cap",
    "lowest_breakaway",
    "verify",
]

MAX_EPISODE_PULSES = 20
"""The least default episode cap: an episode may take this many pulses even when the table's
``max_pulses`` and the coarse approach need fewer, so that a table that misses its guarantee
shows by how much (``reached_rate``) [-]."""

PERTURBED_RIGS = 4
"""Rigs drawn for ``perturb > 0``; the episodes are shared out among them [-]."""


Progress = Callable[[int, int], None]
"""``progress(done, total)``: episodes finished so far over all runtimes and the PID [-]."""


# ---------------------------------------------------------------------------------------------
# Step 1: the inputs
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Inputs:
    """The checked options shared by :func:`verify` and :func:`check_agreement`."""

    table: ControllerTable
    rig: Rig
    runtimes: tuple[str, ...]
    folders: dict[str, str | os.PathLike[str]]
    episodes: int
    seed: int
    targets: int
    perturb: float
    rigs: int
    cap: EpisodeCap

    def settings(self, groups: Sequence[RigGroup]) -> dict[str, Any]:
        """The options as the result's ``settings`` report them, ``rigs`` those of the run."""
        return {
            "episodes": self.episodes,
            "seed": self.seed,
            "targets": self.targets,
            "perturb": self.perturb,
            "rigs": len(groups),
            "runtimes": list(self.runtimes),
            "max_episode_pulses": self.cap.pulses,
            "coarse_approach_pulses": self.cap.approach,
        }


def _check_inputs(
    controller: ControllerTable | Mapping[str, Any] | str | os.PathLike[str],
    rig: str | os.PathLike[str] | Rig,
    runtimes: str | Sequence[str],
    *,
    episodes: int,
    seed: int,
    targets: int,
    perturb: float,
    rigs: int,
    max_episode_pulses: int | None,
    first: str | None = None,
) -> _Inputs:
    """The table, the rig and the options, checked; ``first`` is put first among the runtimes.

    The export folders and the C compiler come later (:func:`_with_runtimes`), after the
    caller's own options.
    """
    table = as_controller(controller)
    check_evidence(table)
    the_rig = rig if isinstance(rig, Rig) else load_rig(rig)
    names = parse_runtimes(runtimes)
    if first is not None:
        names = (first, *(n for n in names if n != first))
    span = check_int(targets, "targets", 1)
    return _Inputs(
        table=table,
        rig=the_rig,
        runtimes=names,
        folders={},
        episodes=check_int(episodes, "episodes", 1),
        seed=check_int(seed, "seed", 0),
        targets=span,
        perturb=check_fraction(perturb, "perturb", interval="[0, 1)"),
        rigs=check_int(rigs, "rigs", 1),
        cap=episode_cap(table, span, max_episode_pulses),
    )


def _with_runtimes(
    inputs: _Inputs,
    exports: Sequence[str | os.PathLike[str]] | Mapping[str, str | os.PathLike[str]] | None,
) -> _Inputs:
    """The inputs with their export folders assigned, once the rig fits the table; the C
    compiler found when the C runtime is requested."""
    _check_rig(inputs.table, inputs.rig)
    folders = assign_exports(exports, inputs.runtimes)
    if "c" in inputs.runtimes:
        find_compiler()
    return replace(inputs, folders=folders)


def coarse_approach(table: ControllerTable, targets: int) -> int:
    """Pulses that bring the largest initial error within the table's range.

    The episodes have no coarse controller: an initial error beyond the range is approached by
    the pulse controller's outermost pulses. Condition (10) at the range's end moves the joint
    by at least (1 − α) × range per pulse; this counts such steps from ``targets`` down to the
    range.

    Parameters
    ----------
    table : ControllerTable
        Its range [counts] and alpha [-].
    targets : int
        Largest |target − start| of the episodes [counts].

    Returns
    -------
    int
        0 when ``targets`` is within the range, else ⌈(targets − range) / ((1 − α) range)⌉ [-].
    """
    beyond = int(targets) - table.range
    if beyond <= 0:
        return 0
    return math.ceil(beyond / ((1.0 - table.alpha) * table.range))


def episode_cap(table: ControllerTable, targets: int, given: int | None = None) -> EpisodeCap:
    """The pulses after which an episode stops even outside the deadzone.

    Parameters
    ----------
    table : ControllerTable
        Its ``max_pulses`` (Corollary 2.1) [-], range [counts] and alpha [-].
    targets : int
        Largest |target − start| of the episodes [counts].
    given : int, optional
        A cap chosen by the caller, at least ``max_pulses`` [-]. By default the cap is
        ``max_pulses`` + :func:`coarse_approach`, and at least :data:`MAX_EPISODE_PULSES`.

    Returns
    -------
    EpisodeCap

    Raises
    ------
    UsageError
        A given cap below the table's ``max_pulses``: episodes would stop before the pulses
        the guarantee allows them.
    """
    n_o = table.max_pulses
    approach = coarse_approach(table, targets)
    if given is None:
        return EpisodeCap(max(MAX_EPISODE_PULSES, n_o + approach), n_o, approach)
    cap = check_int(given, "max_episode_pulses", 1)
    if cap < n_o:
        raise UsageError(
            f"max_episode_pulses {cap} is below the table's max_pulses {n_o}: episodes would "
            f"stop before the pulses Corollary 2.1 allows them; give at least {n_o}"
        )
    return EpisodeCap(cap, n_o, approach, given=True)


def _check_rig(table: ControllerTable, rig: Rig) -> None:
    """The table's pulses are sampled as the rig samples, and fit its pulse period."""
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


def lowest_breakaway(rig: Rig) -> float:
    """The least torque that can break the rig's joint away from rest [N·m].

    Below the breakaway deflection the bristles are elastic (``toolkit.sim.plant``): the joint
    returns to where it rested. The deflection is ``breakaway_fraction`` of the static level,
    which the random surface and the drift lower by at most ``roughness`` and ``drift``; the
    lower of the two directions' static friction counts. A rig with the Dahl friction law has
    no elastic region and no static level: any torque moves it, but below the Coulomb level
    only by a bounded creep (a fraction of a count well below that level); the least torque
    that makes it slide is the lower Coulomb level, lowered likewise.

    Parameters
    ----------
    rig : Rig
        The rig.

    Returns
    -------
    float
        breakaway_fraction × (1 − roughness) × (1 − drift) × min(static friction); for a Dahl
        rig (1 − roughness) × (1 − drift) × min(Coulomb friction) [N·m].
    """
    if rig.friction_law == "dahl":
        coulomb = min(rig.coulomb_friction_positive, rig.coulomb_friction_negative)
        return (1.0 - rig.roughness) * (1.0 - rig.drift) * coulomb
    static = min(rig.static_friction_positive, rig.static_friction_negative)
    return rig.breakaway_fraction * (1.0 - rig.roughness) * (1.0 - rig.drift) * static


def check_can_move(table: ControllerTable, groups: Sequence[RigGroup]) -> None:
    """Refuse a table whose pulses cannot move the rigs at all.

    A blend is a weighted sum of two nodes with weights summing to one, so no pulse exceeds
    the largest node sample; clipped by the amplifier, it must reach the lowest breakaway torque
    of some rig (:func:`lowest_breakaway`), or every episode would end where it began.

    Parameters
    ----------
    table : ControllerTable
        The table: its nodes' torque samples [N·m].
    groups : sequence of RigGroup
        The rigs of the run.

    Raises
    ------
    UsageError
        Naming the table's largest pulse and the rig's static friction: the rig is not the
        table's; ``check_agreement`` (``verify --agreement-only``) still compares the runtimes.
    """
    largest = max((float(np.abs(t).max()) for t in table.torques if t.size), default=0.0)
    rigs = [g.rig for g in groups]
    applied = min(largest, max(r.max_torque for r in rigs))
    if any(applied >= lowest_breakaway(r) for r in rigs):
        return
    weakest = min(rigs, key=lowest_breakaway)
    level = "static"
    static = min(weakest.static_friction_positive, weakest.static_friction_negative)
    if weakest.friction_law == "dahl":
        level = "Coulomb"
        static = min(weakest.coulomb_friction_positive, weakest.coulomb_friction_negative)
    clipped = f" (clipped to the amplifier's {applied:.3g} N·m)" if applied < largest else ""
    which = "rigs' lowest" if len(rigs) > 1 else "rig's"
    raise UsageError(
        f"the table's largest pulse, {largest:.3g} N·m{clipped}, is below the {which} {level} "
        f"friction, {static:.3g} N·m, and cannot move rig {rigs[0].name} at all (nothing below "
        f"{lowest_breakaway(weakest):.3g} N·m breaks it away): this rig is not the table's rig; "
        "use --agreement-only to check the runtimes against each other"
    )


# ---------------------------------------------------------------------------------------------
# Step 2: the rigs
# ---------------------------------------------------------------------------------------------
def _rig_groups(inputs: _Inputs) -> list[RigGroup]:
    """The rigs of the run: the nominal rig, or ``rigs`` perturbed draws sharing the episodes."""
    rig, episodes, seed = inputs.rig, inputs.episodes, inputs.seed
    if inputs.perturb == 0.0:
        return [RigGroup(rig=rig, episodes=np.arange(episodes), seed=int(seed))]
    groups = []
    for k, part in enumerate(np.array_split(np.arange(episodes), min(inputs.rigs, episodes))):
        draw = int(np.random.default_rng([int(seed), 0x9E7, k]).integers(0, 2**31 - 1))
        other = rig.with_perturbation(inputs.perturb, draw)
        factors = {n: getattr(other, n) / getattr(rig, n) for n in PERTURBED}
        groups.append(RigGroup(rig=other, episodes=part, seed=draw, factors=factors))
    return groups


# ---------------------------------------------------------------------------------------------
# Step 3: the runtimes in closed loop
# ---------------------------------------------------------------------------------------------
class _Ticker:
    """Counts finished episodes over the whole run and reports them to ``progress``."""

    def __init__(self, progress: Progress | None, total: int) -> None:
        self.progress = progress
        self.total = total
        self.done = 0

    def __call__(self, k: int) -> None:
        self.done += k
        if self.progress is not None:
            self.progress(min(self.done, self.total), self.total)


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


@contextlib.contextmanager
def _workdir() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="toolkit-verify-") as tmp:
        yield Path(tmp)


def _run_runtime(
    runtime: Runtime,
    inputs: _Inputs,
    groups: list[RigGroup],
    starts: np.ndarray,
    goals: np.ndarray,
    tick: Callable[[int], None],
    trace_index: list[int] | None,
) -> tuple[RuntimeRun, list[Trace]]:
    """One runtime's episodes on every rig, its static check against the reference, and the
    traces of ``trace_index`` (none when None)."""
    table, n = inputs.table, inputs.episodes
    recorder = _Recorder(runtime, tick)
    errors: list[tuple[int, ...]] = [()] * n
    pulses = np.zeros(n, dtype=np.int64)
    traces: list[Trace] = []
    t0 = time.perf_counter()
    for g in groups:
        recorder.start(int(g.episodes.size))
        result = run_episodes(
            g.rig,
            starts[g.episodes],
            goals[g.episodes],
            recorder,
            max_pulses=inputs.cap.pulses,
            pulse_period=table.pulse_period,
            seed=g.seed,
            traces=trace_index is not None,
        )
        recorder.finish()
        for local, ep in zip(g.episodes, result.episodes, strict=True):
            errors[int(local)] = ep.errors
            pulses[int(local)] = ep.pulses
        if trace_index is not None:
            traces += pulse_traces(result, g, trace_index, inputs.rig.sample_period)
    seconds = time.perf_counter() - t0
    checked, bad = static_check(runtime, table)
    run = RuntimeRun(
        name=runtime.name,
        description=runtime.description,
        folder=None if runtime.temporary or runtime.folder is None else str(runtime.folder),
        figures=episode_figures(errors, table, table.pulse_period),
        errors=errors,
        pulses=pulses,
        final_errors=np.array([e[-1] for e in errors], dtype=np.int64),
        digests=[recorder.sequence(e, int(p)) for e, p in zip(errors, pulses, strict=True)],
        static_checked=checked,
        static_mismatches=bad[:20],
        static_mismatch_count=len(bad),
        inconsistent=len(recorder.inconsistent),
        calls=recorder.calls,
        seconds=seconds,
    )
    return run, traces


def _run_runtimes(
    inputs: _Inputs,
    groups: list[RigGroup],
    starts: np.ndarray,
    goals: np.ndarray,
    tick: Callable[[int], None],
    trace_index: list[int] | None,
) -> tuple[dict[str, RuntimeRun], list[Trace]]:
    """Every runtime on the same episodes (the first traced), each compared with the first
    episode by episode."""
    runs: dict[str, RuntimeRun] = {}
    traces: list[Trace] = []
    with _workdir() as work:
        opened = [
            open_runtime(
                name, inputs.table, rig=inputs.rig, workdir=work, folder=inputs.folders.get(name)
            )
            for name in inputs.runtimes
        ]
        try:
            for k, runtime in enumerate(opened):
                run, traced = _run_runtime(
                    runtime, inputs, groups, starts, goals, tick, trace_index if k == 0 else None
                )
                runs[runtime.name] = run
                traces += traced
        finally:
            for runtime in opened:
                runtime.close()
    first = next(iter(runs.values()))
    for r in runs.values():
        r.differing_episodes = sum(a != b for a, b in zip(first.digests, r.digests, strict=True))
    return runs, traces


# ---------------------------------------------------------------------------------------------
# Step 4: the PID baseline
# ---------------------------------------------------------------------------------------------
def _check_pid_duration(
    pid: bool, pid_duration: float | None, table: ControllerTable, rig: Rig
) -> float:
    """The PID's time per episode: by default the pulse controller's budget [s]."""
    if pid_duration is None:
        pid_duration = table.max_pulses * table.pulse_period
    if pid and not (
        isinstance(pid_duration, int | float)
        and math.isfinite(pid_duration)
        and pid_duration >= rig.sample_period
    ):
        raise UsageError(
            f"pid_duration must be at least the sample period {rig.sample_period:g} s, got "
            f"{pid_duration!r}"
        )
    return pid_duration


def _run_pid(
    inputs: _Inputs,
    groups: list[RigGroup],
    starts: np.ndarray,
    goals: np.ndarray,
    traces: list[Trace],
    duration: float,
    tick: Callable[[int], None],
    found: PidSearch,
) -> PidRun:
    """The PID baseline, its gains searched on the nominal rig for the episodes' budget
    (``found``), run on every rig of the run; the traced episodes get the PID's traces."""
    rig, table = inputs.rig, inputs.table
    gains = found.gains
    n = starts.size
    final = np.zeros(n, dtype=np.int64)
    rest = np.full(n, np.nan)
    reach = np.full(n, np.nan)
    by_episode = {t.episode: t for t in traces}
    length = duration
    for g in groups:
        local_trace = [k for k, e in enumerate(g.episodes) if int(e) in by_episode]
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
            t = by_episode[int(g.episodes[k])]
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


# ---------------------------------------------------------------------------------------------
# The stage functions
# ---------------------------------------------------------------------------------------------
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
    max_episode_pulses: int | None = None,
    peers: str | Sequence[str] = (),
) -> Verification:
    """Closed-loop Monte Carlo of a controller's runtimes on the bundled rig.

    Parameters
    ----------
    controller : ControllerTable, mapping or path
        The table (``controller.json`` or ``certified.json``), validated against its schema.
    rig : str, path or Rig
        A bundled preset (``paper``, ``benchtop``), a preset file, or a rig: a model of the
        rig the table was designed for.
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
    max_episode_pulses : int, optional
        Pulses after which an episode stops, at least the table's ``max_pulses`` [-]; by
        default ``max_pulses`` + the coarse approach, and at least :data:`MAX_EPISODE_PULSES`
        (:func:`episode_cap`).
    peers : str or sequence of str
        Peer controllers to run beside it (:mod:`toolkit.sim.peers`: ``pwc``, ``papwc``,
        ``impulse``; "all"), each tuned with the PID's search budget, on the same rigs, starts
        and targets, with the table's pulse period and episodes of ``pid_duration``
        (:func:`toolkit.verify.peers.run_peers`).

    Returns
    -------
    Verification

    Raises
    ------
    UsageError
        An unknown runtime, a bad option, a cap below ``max_pulses``, a table whose pulses
        cannot move the rig (:func:`check_can_move`), a missing C compiler, an export folder
        that is not an export or not requested.
    DataError
        A table that fails its schema, an export whose provenance differs from the table.
    """
    inputs = _check_inputs(
        controller,
        rig,
        runtimes,
        episodes=episodes,
        seed=seed,
        targets=targets,
        perturb=perturb,
        rigs=rigs,
        max_episode_pulses=max_episode_pulses,
    )
    need = check_fraction(min_success, "min_success", interval="[0, 1]")
    names = tuple(b for b in parse_baselines(peers) if b != "pid") if peers else ()
    duration = _check_pid_duration(pid or bool(names), pid_duration, inputs.table, inputs.rig)
    inputs = _with_runtimes(inputs, exports)
    groups = _rig_groups(inputs)
    check_can_move(inputs.table, groups)

    starts, goals = draw_episodes(inputs.rig, inputs.episodes, inputs.targets, inputs.seed)
    baselines = (1 if pid else 0) + len(names)
    tick = _Ticker(progress, inputs.episodes * (len(inputs.runtimes) + baselines))
    runs, traces = _run_runtimes(inputs, groups, starts, goals, tick, trace_episodes(starts, goals))
    found = None
    if pid or "impulse" in names:
        found = search(inputs.rig, duration, targets=inputs.targets, deadzone=inputs.table.deadzone)
    pid_run = None
    if pid:
        pid_run = _run_pid(inputs, groups, starts, goals, traces, duration, tick, found)
    peer_runs = {}
    if names:
        peer_runs = run_peers(
            names,
            inputs.rig,
            groups,
            starts,
            goals,
            deadzone=inputs.table.deadzone,
            pulse_period=inputs.table.pulse_period,
            duration=duration,
            targets=inputs.targets,
            gains=None if found is None else found.gains,
            tick=tick,
        )
    return Verification(
        table=inputs.table,
        rig=inputs.rig,
        groups=groups,
        runs=runs,
        pid=pid_run,
        traces=traces,
        starts=starts,
        targets=goals,
        cap=inputs.cap,
        settings={
            **inputs.settings(groups),
            "min_success": need,
            "pid": bool(pid),
            "pid_duration": duration if pid or names else None,
            "peers": list(names),
        },
        peers=peer_runs,
    )


def check_agreement(
    controller: ControllerTable | Mapping[str, Any] | str | os.PathLike[str],
    *,
    rig: str | os.PathLike[str] | Rig = "paper",
    runtimes: str | Sequence[str] = ("python",),
    episodes: int = 1000,
    seed: int = 1,
    targets: int = 100,
    perturb: float = 0.0,
    exports: Sequence[str | os.PathLike[str]] | Mapping[str, str | os.PathLike[str]] | None = None,
    progress: Progress | None = None,
    rigs: int = PERTURBED_RIGS,
    max_episode_pulses: int | None = None,
) -> Agreement:
    """Do the runtimes give the reference's pulses? The runtimes against the reference, pulse
    for pulse, on the bundled rig, with no verdict on the table.

    Each runtime is compared with the reference on every integer error around the range (the
    static check) and, on the same closed-loop episodes as :func:`verify`, pulse sequence by
    pulse sequence; the reference runs first. Neither success nor the PID baseline is computed,
    so the rig need not be the table's: any rig that samples as the table does will do, even
    one the table's pulses cannot move.

    Parameters
    ----------
    controller : ControllerTable, mapping or path
        The table (``controller.json`` or ``certified.json``), validated against its schema.
    rig : str, path or Rig
        A bundled preset (``paper``, ``benchtop``), a preset file, or a rig, with the table's
        sample period.
    runtimes : str or sequence of str
        Among ``reference``, ``python``, ``c``, ``ros1`` (``"python,c"`` is accepted); the
        reference is added first.
    episodes : int
        Episodes per runtime [-].
    seed : int
        Seed of the starts, targets, sub-count positions, drifts and perturbed rigs.
    targets : int
        Largest |target − start| [counts].
    perturb : float
        With ``perturb > 0`` the episodes run on ``rigs`` perturbed rigs, as in :func:`verify`
        [-].
    exports : sequence of paths or mapping, optional
        Export folders to run (kinds detected); runtimes without one are exported to a temporary
        folder from the table.
    progress : callable(done, total), optional
        Called as episodes finish (every runtime).
    rigs : int
        Number of perturbed rigs [-].
    max_episode_pulses : int, optional
        Pulses after which an episode stops, at least the table's ``max_pulses`` [-]; the
        default of :func:`verify` (:func:`episode_cap`).

    Returns
    -------
    Agreement
        ``agreed`` is the answer.

    Raises
    ------
    UsageError
        An unknown runtime, a bad option, a rig that samples otherwise than the table, a
        missing C compiler, an export folder that is not an export or not requested.
    DataError
        A table that fails its schema, an export whose provenance differs from the table.
    """
    inputs = _check_inputs(
        controller,
        rig,
        runtimes,
        episodes=episodes,
        seed=seed,
        targets=targets,
        perturb=perturb,
        rigs=rigs,
        max_episode_pulses=max_episode_pulses,
        first="reference",
    )
    inputs = _with_runtimes(inputs, exports)
    groups = _rig_groups(inputs)
    starts, goals = draw_episodes(inputs.rig, inputs.episodes, inputs.targets, inputs.seed)
    tick = _Ticker(progress, inputs.episodes * len(inputs.runtimes))
    runs, _ = _run_runtimes(inputs, groups, starts, goals, tick, None)
    return Agreement(
        table=inputs.table,
        rig=inputs.rig,
        groups=groups,
        runs=runs,
        starts=starts,
        targets=goals,
        cap=inputs.cap,
        settings=inputs.settings(groups),
    )
