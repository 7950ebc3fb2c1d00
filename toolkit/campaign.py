"""The campaign loop: identify, ingest, plan, measure, design, validate, certify, until it holds.

A design is only as good as its out-of-sample certificate (:mod:`toolkit.certify`). When the
fresh repeats of the emitted pulses raise the deadzone, the validation log is evidence like any
other: it measured exactly the pulses the table emits, twenty times each. :func:`campaign` adds it
to the logs, designs again and validates the new table on fresh experiments, round after round,
until the certified deadzone equals the design's (the design holds on data it never saw) or the
experiment budget is spent. The rounds::

    identify   the paper's grid (section 4.2), unless logs are given   (experiments)
    blends     the blends worth measuring (toolkit plan)                (experiments)
    validate   design, its validation plan, fresh experiments, certify  (experiments)
    validate   ... again with the last validation log as evidence, until certified == design

Every round's plan, experiments, response, controller and certificate stay in the campaign
folder; ``campaign.json`` records the settings (written before the first runner starts) and the
rounds, so a campaign resumes where it was interrupted, in its first round too: a round whose
plan is the same as before and whose experiments file is intact is not measured again.
``certified.json`` is the final table, written only when a certificate holds.

Measurements go through a runner (:mod:`toolkit.runners`): the bundled rig (:class:`RigRunner`)
or any command line (:class:`CommandRunner`) with the placeholders ``{plan}`` (the plan to
measure, Parquet), ``{out}`` (the experiments file it must write) and ``{round}``; that is how a
real rig plugs in (docs/runner.md is the runner's contract). The runner writes
``roundNN_KIND_runner.parquet`` (or ``.csv``); it becomes the round's log ``roundNN_KIND.parquet``
once checked against the plan.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import pyarrow as pa

from toolkit._checks import check_alpha, check_count
from toolkit._version import __version__
from toolkit.certify import Certified, certify, plan_validation
from toolkit.controller import strip_trailing_zeros
from toolkit.design import Design, design
from toolkit.design.blends import plan_blends
from toolkit.errors import (
    InfeasibleDesign,
    Interrupted,
    RunnerError,
    ToolkitError,
    UsageError,
)
from toolkit.ingest import ingest, read_experiments
from toolkit.io import (
    content_sha256,
    data_sha256,
    file_sha256,
    input_error,
    json_text,
    write_json,
    write_parquet,
)
from toolkit.plans import Plan, read_plan
from toolkit.runners import (
    RUNNER_PULSE_PERIODS_PER_EXPERIMENT,
    RUNNER_SECONDS_PER_EXPERIMENT,
    RUNNER_TIMEOUT_FLOOR,
    CommandRunner,
    RigRunner,
    runner_timeout,
)
from toolkit.sim.shapes import grid_shapes

if TYPE_CHECKING:
    from toolkit.response import Response

__all__ = [
    "DEFAULT_BUDGET",
    "MANIFEST",
    "RUNNER_PULSE_PERIODS_PER_EXPERIMENT",
    "RUNNER_SECONDS_PER_EXPERIMENT",
    "RUNNER_TIMEOUT_FLOOR",
    "Campaign",
    "CommandRunner",
    "RigRunner",
    "Round",
    "campaign",
    "identification_plan",
    "runner_timeout",
]

DEFAULT_BUDGET = 40_000
"""Experiments a campaign may spend, identification included [-].

The paper's grid is 4,510 experiments, a blend plan about a thousand and a validation round
about 2,800 (the pulses emitted for every d in range of 128, twenty repeats each): the budget
leaves room for about ten validation rounds.
"""

MANIFEST = "campaign.json"
"""The record of a campaign's rounds in its folder."""


Runner = Callable[[Path, Path, int], None]


@dataclass
class Round:
    """One measurement of a campaign and what came of it.

    Attributes
    ----------
    index : int
        The round number, from 0 [-].
    kind : {"identify", "blends", "validate"}
        What was measured.
    experiments : int
        Experiments measured in this round [-].
    plan : str
        The plan's file name in the campaign folder.
    log : str
        The experiments' file name in the campaign folder.
    log_sha256 : str
        SHA-256 of the experiments file, as measured.
    design_deadzone, certified_deadzone : int or None
        Of a validation round: the design's deadzone and the certified one (None: the fresh
        data broke (10) beyond any deadzone) [counts].
    nodes : int or None
        Of a validation round: the design's node count [-].
    broken : list of int
        Of a validation round: the d where the fresh data broke (10) [counts].
    """

    index: int
    kind: str
    experiments: int
    plan: str
    log: str
    log_sha256: str
    design_deadzone: int | None = None
    certified_deadzone: int | None = None
    nodes: int | None = None
    broken: list[int] = field(default_factory=list)

    def line(self, spent: int, budget: int) -> str:
        """The progress line of the round.

        Parameters
        ----------
        spent : int
            Experiments the campaign has measured so far [-].
        budget : int
            Its experiment budget [-].
        """
        head = (
            f"round {self.index} {self.kind}: {self.experiments} experiments "
            f"({spent} of budget {budget})"
        )
        if self.kind != "validate":
            return head
        cert = "none" if self.certified_deadzone is None else str(self.certified_deadzone)
        return (
            f"{head}: design deadzone {self.design_deadzone} ({self.nodes} nodes), certified {cert}"
        )


@dataclass
class Campaign:
    """The outcome of :func:`campaign`.

    Attributes
    ----------
    folder : pathlib.Path
        The campaign folder.
    rounds : list of Round
        Every round, in order.
    certified : Certified or None
        The final certified table (``certified.json``), None when no certificate held.
    converged : bool
        The certified deadzone equals the final design's.
    budget : int
        The experiment budget [-].
    given : int
        Experiments in the logs given at the start (not counted against the budget) [-].
    """

    folder: Path
    rounds: list[Round]
    certified: Certified | None
    converged: bool
    budget: int
    given: int

    @property
    def experiments(self) -> int:
        """Experiments the campaign measured [-]."""
        return sum(r.experiments for r in self.rounds)

    def to_dict(self) -> dict[str, Any]:
        """The summary as plain data (``--json``)."""
        c = self.certified
        return {
            "folder": str(self.folder),
            "converged": self.converged,
            "experiments": self.experiments,
            "given_experiments": self.given,
            "budget": self.budget,
            "certified_deadzone": None if c is None else c.deadzone,
            "max_pulses": None if c is None else c.max_pulses,
            "rounds": [r.__dict__ for r in self.rounds],
        }

    def summary(self) -> str:
        """The rounds as a table and one closing line."""
        lines = ["round  kind      experiments  design dz  certified dz"]
        for r in self.rounds:
            design_dz = "" if r.design_deadzone is None else str(r.design_deadzone)
            cert = "" if r.kind != "validate" else str(r.certified_deadzone)
            lines.append(
                f"{r.index:>5}  {r.kind:<8}  {r.experiments:>11}  {design_dz:>9}  {cert:>12}"
            )
        if self.certified is None:
            end = "no certificate held: no table written"
        else:
            state = "converged" if self.converged else "budget spent before convergence"
            end = (
                f"{state}: certified deadzone {self.certified.deadzone} counts, max_pulses "
                f"{self.certified.max_pulses}, after {self.experiments} experiments"
            )
            if self.given:
                end += f" (and {self.given} given)"
        return "\n".join([*lines, end])


def identification_plan(*, repeats: int = 10, sample_period: float | None = None) -> Plan:
    """The paper's identification grid (section 4.2) as a plan for any runner.

    Parameters
    ----------
    repeats : int
        Experiments per pulse shape [-].
    sample_period : float, optional
        The rig's control sample period [s], written into the plan: a runner given the plan as
        JSON (``{plan_json}``) gets each pulse's samples from it. Unknown (NaN) by default.

    Returns
    -------
    Plan
        Rectangular pulses, -20..20 N·m in steps of 1 N·m times 0..10 ms in steps of 1 ms.
    """
    shapes = grid_shapes("paper")
    n = len(shapes)
    frame = pd.DataFrame(
        {
            "amplitude": [float(s.amplitude) for s in shapes],
            "duration": [float(s.duration) for s in shapes],
            "torque": [None] * n,
            "sample_period": pd.Series(
                [np.nan if sample_period is None else float(sample_period)] * n,
                dtype=np.float64,
            ),
            "repeats": pd.Series([repeats] * n, dtype=np.int64),
        }
    )
    meta = {"kind": "identification", "grid": "paper", "toolkit_version": __version__}
    return Plan(frame, meta)


def _shape_keys(table: pa.Table, period: float | None) -> list[tuple]:
    """A comparable key per row: the torque samples (trailing zeros cut), rounded to 1e-6 N·m.

    Rectangular rows (amplitude, duration) are turned into samples at ``period`` when it is
    known, so that a runner may log either form; without it they compare as (amplitude,
    duration)."""
    cols = table.column_names
    torque = table.column("torque").to_pylist() if "torque" in cols else [None] * table.num_rows
    amp = table.column("amplitude").to_pylist() if "amplitude" in cols else [None] * len(torque)
    dur = table.column("duration").to_pylist() if "duration" in cols else [None] * len(torque)
    keys = []
    for t, a, d in zip(torque, amp, dur, strict=True):
        if t is None and period is not None and a is not None and d is not None:
            t = [a] * round(d / period)
        if t is not None:
            v = strip_trailing_zeros(np.round(np.asarray(t, dtype=np.float64), 6))
            keys.append(("torque", tuple(v.tolist())))
        else:
            keys.append(("rect", round(float(a), 6), round(float(d), 9)))
    return keys


def _check_log(
    runner_name: str,
    index: int,
    plan: Plan,
    log: Path,
    period: float | None,
    shown: Path | None = None,
) -> int:
    """The runner's experiments are the plan's: every shape, its repeats, nothing else. The
    messages name ``shown``, the file the runner was told to write (its CSV, read into ``log``),
    or ``log``."""
    where = f"{runner_name}, round {index}"
    if not log.exists():
        raise RunnerError(f"{where}: wrote no experiments file {shown or log}")
    try:
        exp = read_experiments([log])
    except ToolkitError as err:
        raise RunnerError(f"{where}: {err}") from None
    named = shown or log
    table = exp.table
    if period is None:
        periods = [p for p in plan.frame["sample_period"] if pd.notna(p)]
        if not periods and "sample_period" in table.column_names:
            periods = [p for p in table.column("sample_period").to_pylist() if p is not None]
        period = float(periods[0]) if periods else None
    want: dict[tuple, int] = {}
    for key, reps in zip(
        _shape_keys(plan.to_arrow(), period), plan.frame["repeats"].tolist(), strict=True
    ):
        want[key] = want.get(key, 0) + int(reps)
    got: dict[tuple, int] = {}
    for key in _shape_keys(table, period):
        got[key] = got.get(key, 0) + 1
    foreign = [k for k in got if k not in want]
    if foreign:
        raise RunnerError(
            f"{where}: {named} holds {sum(got[k] for k in foreign)} experiments of pulse shapes "
            f"the plan does not ask for (first: {_describe(foreign[0])})"
        )
    short = [k for k, n in want.items() if got.get(k, 0) < n]
    if short:
        k = short[0]
        raise RunnerError(
            f"{where}: {named} has {got.get(k, 0)} of the {want[k]} experiments the plan asks for "
            f"of {_describe(k)} ({len(short)} shapes short)"
        )
    return int(table.num_rows)


def _describe(key: tuple) -> str:
    if key[0] == "rect":
        return f"amplitude {key[1]:g} N·m for {key[2] * 1e3:g} ms"
    samples = key[1]
    head = ", ".join(f"{x:g}" for x in samples[:4]) + (", ..." if len(samples) > 4 else "")
    return f"torque [{head}] N·m ({len(samples)} samples)"


def _hashed_by_bytes(old: Any, new: dict[str, Any], logs: Sequence[Path]) -> bool:
    """Whether ``old`` are the settings ``new`` as recorded before logs were hashed by their
    content (:func:`toolkit.io.data_sha256`): by the SHA-256 of their bytes. A campaign begun then
    resumes, its measured rounds kept, rather than being refused as another campaign's."""
    if not isinstance(old, dict) or {**old, "logs": new["logs"]} != new:
        return False
    return old.get("logs") == [{"name": p.name, "sha256": file_sha256(p)} for p in logs]


class _Folder:
    """The campaign folder: its manifest, and the files of each round."""

    def __init__(self, path: Path, settings: dict[str, Any], logs: Sequence[Path] = ()) -> None:
        self.path = path
        self.settings = settings
        self.done: list[dict[str, Any]] = []
        manifest = path / MANIFEST
        if manifest.exists():
            try:
                old = json.loads(manifest.read_text(encoding="utf-8"))
            except ValueError:
                raise UsageError(f"{manifest}: not a campaign manifest (JSON)") from None
            if old.get("settings") != settings and not _hashed_by_bytes(
                old.get("settings"), settings, logs
            ):
                raise UsageError(
                    f"{path} holds a campaign with other settings ({manifest}); resume it with "
                    "the same options or choose another --out"
                )
            self.done = list(old.get("rounds", []))
        elif path.exists() and any(path.iterdir()):
            raise UsageError(
                f"{path} exists and holds no campaign ({MANIFEST}); choose another --out"
            )
        path.mkdir(parents=True, exist_ok=True)

    def file(self, index: int, what: str) -> Path:
        return self.path / f"round{index:02d}_{what}"

    def begin(self) -> None:
        """Write the manifest, without rounds, before a runner first measures in the folder:
        from then on it is this campaign's, and resumes with the same options wherever it was
        stopped, in its first round too."""
        if not (self.path / MANIFEST).exists():
            self.write_manifest([])

    def reusable(self, index: int, plan_sha: str) -> dict[str, Any] | None:
        """The recorded round ``index`` when its plan is the same and its log intact."""
        if index >= len(self.done):
            return None
        rec = self.done[index]
        log = self.path / rec["log"]
        if rec.get("plan_sha256") != plan_sha or not log.exists():
            return None
        recorded = rec["log_sha256"]  # its content, or its bytes (see _hashed_by_bytes)
        return rec if recorded == data_sha256(log) or recorded == file_sha256(log) else None

    def record(self, index: int, rec: dict[str, Any], rounds: list[Round]) -> None:
        """Write round ``index`` into the manifest; the later rounds stay only if it is the
        round recorded before (a resumed campaign), else they are of another history."""
        if index < len(self.done) and self.done[index] != rec:
            del self.done[index:]
        if index < len(self.done):
            self.done[index] = rec
        else:
            self.done.append(rec)
        self.write_manifest([r.__dict__ for r in rounds])

    def write_manifest(self, summary: Any) -> None:
        """Write the manifest: the settings, the rounds recorded and the campaign's ``summary``."""
        write_json(
            {"settings": self.settings, "rounds": self.done, "summary": summary},
            self.path / MANIFEST,
        )


def campaign(
    logs: Sequence[str | os.PathLike[str]] = (),
    *,
    mapping: Mapping[str, str] | None = None,
    alpha: float,
    range: int,
    out: str | os.PathLike[str],
    runner: Runner | None = None,
    budget: int = DEFAULT_BUDGET,
    repeats: int = 10,
    validation_repeats: int = 20,
    design_options: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> Campaign:
    """Run the loop identify → ingest → plan → measure → design → validate → certify.

    Parameters
    ----------
    logs : sequence of path
        Experiment logs already measured; without them the first round measures the paper's
        identification grid (:func:`identification_plan`).
    mapping : mapping, optional
        Canonical column name -> the name the given logs use (as ``toolkit ingest --map``); the
        logs are kept in the schema's names in the campaign folder (``given00_NAME.parquet``).
        The runner writes the schema's names.
    alpha : float
        Convergence rate of condition (10), 0 < alpha < 1 [-].
    range : int
        Θ*, the largest error the guarantee covers [counts].
    out : path
        The campaign folder: every round's files, ``campaign.json`` and ``certified.json``.
    runner : callable(plan, out, round), optional
        Measures a plan into an experiments file (:class:`RigRunner` of the paper rig by
        default, :class:`CommandRunner` for a real rig; a CommandRunner is also given the
        round's pulse period, for its default time limit).
    budget : int
        Experiments the campaign may measure [-]; the logs given do not count.
    repeats : int
        Experiments per shape of the identification grid and the blend plan [-].
    validation_repeats : int
        Experiments per emitted pulse of each validation round [-].
    design_options : dict, optional
        Keyword arguments of :func:`toolkit.design.design` (``deadzone``, ``objective``,
        ``reserve``, ``max_nodes``, ``sample_period``, ``pulse_period``, ...); the deadzone is
        ``"auto"`` unless given.
    progress : callable(str), optional
        Called with a line per round.

    Returns
    -------
    Campaign

    Raises
    ------
    RunnerError
        The runner failed, ran past its time limit or wrote something else than the plan's
        experiments; the files of earlier rounds stay as they were (exit 2).
    Interrupted
        SIGINT or SIGTERM while the runner measured: the runner was ended first, and the
        same call resumes at that round (the CLI exits 130 or 143).
    InfeasibleDesign
        No design exists on the evidence (a range beyond the rig's reach included), or none
        held on fresh data within the budget: the message carries the diagnosis; no
        ``certified.json`` is written (exit 1). When a later round's evidence leaves no design,
        the last table that held is kept and the campaign ends unconverged.
    """
    a = check_alpha(alpha)
    rng = check_count(range, "range", minimum=1)
    budget = check_count(budget, "budget", minimum=1)
    repeats = check_count(repeats, "repeats", minimum=1)
    validation_repeats = check_count(validation_repeats, "validation_repeats", minimum=1)
    options = dict(design_options or {})
    options.setdefault("deadzone", "auto")
    run = runner if runner is not None else RigRunner()
    name = getattr(run, "name", repr(run))
    given = _given_logs(logs)
    settings = _settings(a, rng, given, mapping, name, budget, repeats, validation_repeats, options)
    folder = _Folder(Path(out), settings, given)
    evidence, given_count = _read_given(folder, given, mapping)
    loop = _Loop(
        folder,
        run,
        name,
        budget,
        evidence,
        options.get("sample_period"),
        progress,
        options.get("pulse_period"),
    )
    if not given:
        _identify(loop, repeats)
    response = _measure_blends(loop, ingest(evidence), a, rng, repeats, options)
    certified, converged, why = _validate(loop, response, a, rng, validation_repeats, options)
    return _conclude(loop, certified, converged, why, given_count)


def _given_logs(logs: Sequence[str | os.PathLike[str]]) -> list[Path]:
    """The logs given to a campaign as paths; MissingFileError for one that does not exist (a
    FileSystemError for a symbolic link loop)."""
    given = [Path(p) for p in logs]
    for p in given:
        if not p.exists():
            raise input_error(p, "experiments log")
    return given


def _settings(
    alpha: float,
    rng: int,
    given: Sequence[Path],
    mapping: Mapping[str, str] | None,
    runner: str,
    budget: int,
    repeats: int,
    validation_repeats: int,
    options: Mapping[str, Any],
) -> dict[str, Any]:
    """The settings of a campaign as its manifest records them: a campaign resumes only with
    the same (``rng``, the range [counts], ``budget`` [-], the logs by their content, the runner's
    name, the design options sorted)."""
    return {
        "alpha": alpha,
        "range": rng,
        "logs": [{"name": p.name, "sha256": data_sha256(p)} for p in given],
        "mapping": dict(sorted((mapping or {}).items())),
        "runner": runner,
        "budget": budget,
        "repeats": repeats,
        "validation_repeats": validation_repeats,
        "design": {k: options[k] for k in sorted(options)},
        "toolkit_version": __version__,
    }


def _read_given(
    folder: _Folder, given: Sequence[Path], mapping: Mapping[str, str] | None
) -> tuple[list[Path], int]:
    """The evidence of the given logs and how many experiments they hold [-]: each log read
    once, and under a mapping copied into the folder in the schema's names, so that every
    round reads alike."""
    evidence: list[Path] = []
    count = 0
    for k, p in enumerate(given):
        table = read_experiments([p], mapping=mapping).table
        count += table.num_rows
        if mapping:
            copy = folder.path / f"given{k:02d}_{p.stem}.parquet"
            write_parquet(table, copy)
            evidence.append(copy)
        else:
            evidence.append(p)
    return evidence, count


class _Loop:
    """The rounds of a campaign: each plan measured (or its recorded round reused) within the
    budget, its log added to the evidence, the manifest kept up to date."""

    def __init__(
        self,
        folder: _Folder,
        run: Runner,
        name: str,
        budget: int,
        evidence: list[Path],
        period: float | None,
        progress: Callable[[str], None] | None,
        pulse_period: float | None = None,
    ) -> None:
        self.folder = folder
        self.run = run
        self.name = name
        self.budget = budget
        self.evidence = evidence
        self.period = period  # of the rectangular pulses, when the design options give it [s]
        self.pulse_period = pulse_period  # given, or of the design being validated [s]
        self.say = progress or (lambda _line: None)
        self.rounds: list[Round] = []
        self.spent = 0

    def measure(self, kind: str, plan: Plan) -> Round | None:
        """Measure a plan (or reuse the recorded round); None when the budget is spent.

        Parameters
        ----------
        kind : {"identify", "blends", "validate"}
            What the plan is.
        plan : Plan
            The pulses to measure.
        """
        index = len(self.rounds)
        n = int(plan.frame["repeats"].sum())
        log_path = self.folder.file(index, f"{kind}.parquet")
        plan_sha = _plan_sha(plan)
        rec = self.folder.reusable(index, plan_sha)
        if rec is None:
            if self.spent + n > self.budget:
                return None
            rec = self._run(index, kind, plan, plan_sha, log_path)
        r = Round(index, kind, int(rec["experiments"]), rec["plan"], rec["log"], rec["log_sha256"])
        self.spent += r.experiments
        self.rounds.append(r)
        self.folder.record(index, rec, self.rounds)
        self.evidence.append(log_path)
        return r

    def _run(
        self, index: int, kind: str, plan: Plan, plan_sha: str, log_path: Path
    ) -> dict[str, Any]:
        """Have the runner measure round ``index``'s plan into the round's runner file
        (``roundNN_KIND_runner.parquet``, or its CSV), check it against the plan and put it in
        place as ``log_path``; the round's record. The runner's file stays when it fails the
        check, for its messages name it; the next run of the round starts afresh."""
        plan_path = self.folder.file(index, f"{kind}_plan.parquet")
        plan.write(plan_path)
        measured = self.folder.file(index, f"{kind}_runner.parquet")
        measured.unlink(missing_ok=True)
        command = self.run if isinstance(self.run, CommandRunner) else None
        told = command.wrote(measured) if command is not None else measured
        self.folder.begin()
        try:
            if command is not None:
                command(plan_path, measured, index, pulse_period=self.pulse_period)
            else:
                self.run(plan_path, measured, index)
            shown = told if told != measured else None
            got = _check_log(self.name, index, read_plan(plan_path), measured, self.period, shown)
        except RunnerError:
            raise
        except ToolkitError as err:
            raise RunnerError(f"{self.name}, round {index}: {err}") from None
        except KeyboardInterrupt as err:
            signum = err.signum if isinstance(err, Interrupted) else signal.SIGINT
            raise Interrupted(
                signum,
                f"{self.name}, round {index}: stopped by {signal.Signals(signum).name} while "
                f"it measured {plan_path} (the runner was ended); run the same command again to "
                f"resume at round {index}",
            ) from None
        os.replace(measured, log_path)
        if told != measured:
            told.unlink(missing_ok=True)
        return {
            "index": index,
            "kind": kind,
            "plan": plan_path.name,
            "plan_sha256": plan_sha,
            "log": log_path.name,
            "log_sha256": data_sha256(log_path),
            "experiments": got,
        }

    def tell(self) -> None:
        """Pass the progress line of the last round on."""
        self.say(self.rounds[-1].line(self.spent, self.budget))


def _identify(loop: _Loop, repeats: int) -> None:
    """Measure the paper's identification grid with ``repeats`` per shape [-]; UsageError when
    the budget does not cover it."""
    plan = identification_plan(repeats=repeats, sample_period=loop.period)
    if loop.measure("identify", plan) is None:
        raise UsageError(
            f"the budget of {loop.budget} experiments does not cover the identification grid "
            f"({int(plan.frame['repeats'].sum())})"
        )
    loop.tell()


def _measure_blends(
    loop: _Loop,
    response: Response,
    alpha: float,
    rng: int,
    repeats: int,
    options: Mapping[str, Any],
) -> Response:
    """Measure the blends worth measuring on ``response`` (with ``repeats`` [-] each, towards
    the guarantee up to ``rng`` [counts]); the response with them, or as it was when there are
    none or the budget is spent."""
    keys = ("deadzone", "statistics", "durations", "max_amplitude", "sample_period")
    keys += ("between", "amplitude_step", "reserve", "objective")
    blend_options = {k: options[k] for k in keys if k in options}
    blends = plan_blends(response, alpha=alpha, range=rng, repeats=repeats, **blend_options)
    if len(blends) and loop.measure("blends", blends) is not None:
        loop.tell()
        response = ingest(loop.evidence)
    return response


def _validate(
    loop: _Loop,
    response: Response,
    alpha: float,
    rng: int,
    repeats: int,
    options: Mapping[str, Any],
) -> tuple[Certified | None, bool, InfeasibleDesign | None]:
    """Design, validate on fresh experiments (``repeats`` per emitted pulse [-]) and certify,
    round after round, the evidence growing by each validation log, until the certified
    deadzone is the design's, the budget is spent or the evidence leaves no design.

    Returns
    -------
    tuple
        The last certificate that held (None: none did), whether it converged, and why the last
        round has no certificate (None when it has).

    Raises
    ------
    InfeasibleDesign
        No design on the evidence before any certificate held.
    """
    certified: Certified | None = None
    converged = False
    last_error: InfeasibleDesign | None = None
    while True:
        try:
            # the campaign's promise rests on each round's fresh validation, never on the
            # design's own repeats: a design on few of them only costs a round
            result: Design = design(
                response, alpha=alpha, range=rng, allow_few_repeats=True, **options
            )
        except InfeasibleDesign as err:
            if certified is None:
                raise InfeasibleDesign(
                    f"no design on the evidence of {len(loop.evidence)} logs: {err}"
                ) from None
            last_error = err  # the evidence of the last round left no design: keep what held
            break
        index = len(loop.rounds)
        response.write(loop.folder.file(index, "response.parquet"))
        result.write(loop.folder.file(index, "controller.json"))
        loop.pulse_period = result.table.pulse_period  # the default time limit's [s]
        r = loop.measure("validate", plan_validation(result.table, repeats=repeats))
        if r is None:
            break
        r.design_deadzone, r.nodes = result.deadzone, len(result.nodes)
        try:
            cert = _certify_round(loop.folder, result, r)
        except InfeasibleDesign as err:
            r.certified_deadzone, last_error = None, err
        else:
            certified, last_error = cert, None
            converged = cert.deadzone == result.deadzone
        loop.folder.record(index, loop.folder.done[index], loop.rounds)
        loop.tell()
        if converged:
            break
        response = ingest(loop.evidence)
    return certified, converged, last_error


def _certify_round(folder: _Folder, result: Design, r: Round) -> Certified:
    """Certify the design on its validation round's log, write the certificate beside it and
    note the certified deadzone [counts] and the broken d in the round; InfeasibleDesign when
    the fresh data break (10) beyond any deadzone."""
    cert = certify(result.table, folder.path / r.log)
    cert.write(folder.file(r.index, "certified.json"))
    r.certified_deadzone, r.broken = cert.deadzone, list(cert.broken)
    return cert


def _conclude(
    loop: _Loop,
    certified: Certified | None,
    converged: bool,
    last_error: InfeasibleDesign | None,
    given: int,
) -> Campaign:
    """Write ``certified.json`` and the manifest's summary; the campaign, with ``given``
    experiments in the logs given [-]. InfeasibleDesign (and no table) when no certificate
    held, with ``last_error``, why the last round had none."""
    final = loop.folder.path / "certified.json"
    if certified is None:
        final.unlink(missing_ok=True)
        why = f": {last_error}" if last_error is not None else ""
        raise InfeasibleDesign(
            f"no certificate held on fresh data within the budget of {loop.budget} experiments "
            f"({loop.spent} spent){why}"
        )
    certified.write(final)
    done = Campaign(loop.folder.path, loop.rounds, certified, converged, loop.budget, given)
    summary = done.to_dict()
    del summary["folder"]  # the manifest is the same wherever the folder is
    loop.folder.write_manifest(summary)
    return done


def _plan_sha(plan: Plan) -> str:
    """SHA-256 of a plan's content (its Arrow table and metadata)."""
    return hashlib.sha256(
        (content_sha256(plan.to_arrow()) + json_text(plan.metadata)).encode()
    ).hexdigest()
