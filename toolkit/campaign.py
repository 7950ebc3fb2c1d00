"""The campaign loop: identify, ingest, plan, measure, design, validate, certify, until it holds.

A design is only as good as its out-of-sample certificate (:mod:`toolkit.certify`). When the
fresh repeats of the emitted pulses raise the deadzone, the validation logs are evidence like any
other: they measured exactly pulses the table emits. :func:`campaign` adds them to the logs,
designs again and validates the new table on fresh experiments, round after round, until the
certified deadzone equals the design's (the design holds on data it never saw), the experiment
budget is spent, or further rounds cannot help. The rounds of the default strategy,
``adaptive`` (:data:`STRATEGIES`)::

    identify   a coarse pass, then a focused one (toolkit.identification),
               unless logs are given                                    (experiments)
    blends     the blends worth measuring (toolkit plan)                (experiments)
    validate   design, then sequential passes of anchors and brackets
               (toolkit.validation), certify on every pass so far       (experiments)
    identify   a repair pass where the table broke (10)                 (experiments)
    validate   ... again, until certified == design

With ``grid`` the identification is the paper's grid (section 4.2) and each validation round
measures every emitted pulse ``validation_repeats`` times, certified on that round's log alone.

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
import os
import signal
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit._checks import check_alpha, check_choice, check_count, check_positive
from toolkit._version import __version__
from toolkit.brackets import anchors
from toolkit.certify import (
    Certified,
    FreshBounds,
    certify,
    fresh_bounds,
    load_validation,
    plan_validation,
)
from toolkit.controller import ControllerTable
from toolkit.design import Design, design
from toolkit.design.blends import plan_blends
from toolkit.errors import (
    InfeasibleDesign,
    Interrupted,
    RunnerError,
    ToolkitError,
    UsageError,
)
from toolkit.identification import (
    coarse_plan,
    focused_plan,
    identification_plan,
    knee_pulses,
    knee_shapes,
)
from toolkit.ingest import ingest, read_experiments
from toolkit.io import (
    content_sha256,
    data_sha256,
    input_error,
    json_text,
    write_parquet,
)
from toolkit.manifest import MANIFEST, CampaignFolder
from toolkit.plans import Plan, read_plan
from toolkit.runners import (
    RUNNER_PULSE_PERIODS_PER_EXPERIMENT,
    RUNNER_SECONDS_PER_EXPERIMENT,
    RUNNER_TIMEOUT_FLOOR,
    CommandRunner,
    RigRunner,
    check_runner_log,
    runner_timeout,
)
from toolkit.validation import first_stage, next_pulses, validation_plan

if TYPE_CHECKING:
    from toolkit.response import Response

__all__ = [
    "DEFAULT_BUDGET",
    "MANIFEST",
    "RUNNER_PULSE_PERIODS_PER_EXPERIMENT",
    "RUNNER_SECONDS_PER_EXPERIMENT",
    "RUNNER_TIMEOUT_FLOOR",
    "STRATEGIES",
    "Campaign",
    "CommandRunner",
    "RigRunner",
    "Round",
    "campaign",
    "identification_plan",
    "rig_time",
    "runner_timeout",
]

DEFAULT_BUDGET = 40_000
"""Experiments a campaign may spend, identification included [-].

The paper's grid is 4,510 experiments, a blend plan about a thousand and a validation round
about 2,800 (the pulses emitted for every d in range of 128, twenty repeats each): the budget
leaves room for about ten validation rounds.
"""

STRATEGIES = ("adaptive", "grid")
"""How a campaign spends its experiments.

``adaptive``: a coarse and a focused identification pass (:mod:`toolkit.identification`, when
no logs are given), designs that choose no node on the breakaway knee
(:func:`toolkit.identification.knee_shapes`; those shapes stay evidence for the pulses near
them), blends measured as a first stage (half the repeats: design evidence, validated afresh
anyway), and sequential validation passes of anchors and brackets with every earlier fresh
experiment carried forward (:mod:`toolkit.validation`).
``grid``: the paper's identification grid, every shape a node candidate, and every emitted
pulse ``validation_repeats`` times, afresh each round (the loop before adaptive campaigns).
"""

MAX_REPAIRS = 6
"""Most repair passes of one campaign (identification aimed where a design failed) [-]."""

MAX_VALIDATION_PASSES = 12
"""Most passes of one sequential validation [-]: two stages and the bisections of a gap."""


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
    controller : str or None
        Of the last validation round of a design: the design's file in the campaign folder
        (``roundNN_controller.json``, NN the round its validation began; its certificate is
        ``roundNN_certified.json`` beside it).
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
    controller: str | None = None

    def line(self, spent: int, budget: int, seconds: float | None = None) -> str:
        """The progress line of the round.

        Parameters
        ----------
        spent : int
            Experiments the campaign has measured so far [-].
        budget : int
            Its experiment budget [-].
        seconds : float, optional
            Rig time per experiment [s], for the estimates; left out when unknown.
        """
        time = ""
        if seconds is not None:
            time = f", {rig_time(self.experiments * seconds)} of rig time"
            time_spent = f", {rig_time(spent * seconds)}"
        else:
            time_spent = ""
        head = (
            f"round {self.index} {self.kind}: {self.experiments} experiments{time} "
            f"({spent}{time_spent} of budget {budget})"
        )
        if self.kind != "validate" or self.design_deadzone is None:
            return head
        cert = "none" if self.certified_deadzone is None else str(self.certified_deadzone)
        return (
            f"{head}: design deadzone {self.design_deadzone} ({self.nodes} nodes), certified {cert}"
        )


def rig_time(seconds: float) -> str:
    """A rig time in words: seconds, minutes or hours, three figures.

    Parameters
    ----------
    seconds : float
        The time [s].
    """
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.2f} h"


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
    experiment_seconds : float or None
        Rig time per experiment the estimates use [s]: as given, else the certified table's
        pulse period (a pulse and its settling; repositioning the joint between experiments is
        extra unless the figure given includes it).
    stopped : str or None
        Why the loop ended before converging, when further rounds could not help (the best
        table that held is kept).
    """

    folder: Path
    rounds: list[Round]
    certified: Certified | None
    converged: bool
    budget: int
    given: int
    experiment_seconds: float | None = None
    stopped: str | None = None

    @property
    def experiments(self) -> int:
        """Experiments the campaign measured [-]."""
        return sum(r.experiments for r in self.rounds)

    @property
    def rig_seconds(self) -> float | None:
        """Estimated rig time of the experiments measured [s]: experiments times
        ``experiment_seconds`` (None when unknown)."""
        if self.experiment_seconds is None:
            return None
        return self.experiments * self.experiment_seconds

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
            "experiment_seconds": self.experiment_seconds,
            "rig_seconds": self.rig_seconds,
            "stopped": self.stopped,
            "rounds": [
                {
                    **r.__dict__,
                    "rig_seconds": None
                    if self.experiment_seconds is None
                    else r.experiments * self.experiment_seconds,
                }
                for r in self.rounds
            ],
        }

    def summary(self) -> str:
        """The rounds as a table and one closing line."""
        lines = ["round  kind      experiments  design dz  certified dz"]
        for r in self.rounds:
            design_dz = "" if r.design_deadzone is None else str(r.design_deadzone)
            cert = "" if r.design_deadzone is None else str(r.certified_deadzone)
            lines.append(
                f"{r.index:>5}  {r.kind:<8}  {r.experiments:>11}  {design_dz:>9}  {cert:>12}"
            )
        if self.certified is None:
            end = "no certificate held: no table written"
        else:
            state = (
                "converged"
                if self.converged
                else ("budget spent before convergence" if self.stopped is None else self.stopped)
            )
            end = (
                f"{state}: certified deadzone {self.certified.deadzone} counts, max_pulses "
                f"{self.certified.max_pulses}, after {self.experiments} experiments"
            )
            if self.rig_seconds is not None:
                end += (
                    f" (about {rig_time(self.rig_seconds)} of rig time at "
                    f"{self.experiment_seconds:g} s an experiment)"
                )
            if self.given:
                end += f" (and {self.given} given)"
        return "\n".join([*lines, end])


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
    strategy: str = "adaptive",
    experiment_seconds: float | None = None,
) -> Campaign:
    """Run the loop identify → ingest → plan → measure → design → validate → certify.

    Parameters
    ----------
    logs : sequence of path
        Experiment logs already measured; without them the campaign identifies the joint first
        (a coarse and a focused pass; with ``strategy="grid"``, the paper's identification
        grid, :func:`identification_plan`).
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
    strategy : {"adaptive", "grid"}
        How the campaign spends experiments (:data:`STRATEGIES`): adaptive identification,
        knee-free designs and sequential validation, or the paper's grid and every emitted pulse
        ``validation_repeats`` times.
    experiment_seconds : float, optional
        Rig time one experiment takes (pulse, settling, repositioning) [s], for the estimates
        of the progress lines, the summary, ``--json`` and ``campaign.json``; the pulse period
        of the design by default.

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
    how = check_choice(strategy, "strategy", STRATEGIES)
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
    settings["strategy"] = how
    folder = CampaignFolder(Path(out), settings, given)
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
    sequential = how == "adaptive"
    loop.adaptive = sequential
    if experiment_seconds is not None:
        loop.experiment_seconds = check_positive(experiment_seconds, "experiment_seconds", "s")
    if not given:
        _identify(loop, repeats, how, a, rng)
    response = _measure_blends(loop, ingest(evidence), a, rng, repeats, options)
    certified, converged, why = _validate(
        loop, response, a, rng, validation_repeats, options, sequential
    )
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
    folder: CampaignFolder, given: Sequence[Path], mapping: Mapping[str, str] | None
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
        folder: CampaignFolder,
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
        self.validation_logs: list[Path] = []  # the fresh data of every validation pass
        self.adaptive = False  # designs leave out the knee shapes (STRATEGIES)
        self.experiment_seconds: float | None = None  # given rig time per experiment [s]
        self.stopped: str | None = None  # why the loop ended before converging, if it knows
        self.repairs = 0  # repair passes measured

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
            got = check_runner_log(
                self.name, index, read_plan(plan_path), measured, self.period, shown
            )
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

    def seconds(self) -> float | None:
        """Rig time per experiment [s]: as given, else the pulse period once known."""
        return self.experiment_seconds if self.experiment_seconds is not None else self.pulse_period

    def tell(self) -> None:
        """Pass the progress line of the last round on."""
        self.say(self.rounds[-1].line(self.spent, self.budget, self.seconds()))


def _identify(loop: _Loop, repeats: int, how: str, alpha: float, rng: int) -> None:
    """Identify the joint: the paper's grid (``how="grid"``) with ``repeats`` per shape [-], or
    a coarse pass and the focused pass it plans (``"adaptive"``, :mod:`toolkit.identification`);
    UsageError when the budget does not cover a pass."""
    if how == "grid":
        passes = [identification_plan(repeats=repeats, sample_period=loop.period)]
    else:
        passes = [coarse_plan(sample_period=loop.period)]
    while passes:
        plan = passes.pop(0)
        if loop.measure("identify", plan) is None:
            raise UsageError(
                f"the budget of {loop.budget} experiments does not cover the identification "
                f"plan ({int(plan.frame['repeats'].sum())})"
            )
        loop.tell()
        if how == "adaptive" and plan.metadata.get("pass") == "coarse":
            focused = focused_plan(
                ingest(loop.evidence),
                alpha=alpha,
                range=rng,
                repeats=repeats,
                sample_period=loop.period,
            )
            if len(focused):
                passes.append(focused)


def _measure_blends(
    loop: _Loop,
    response: Response,
    alpha: float,
    rng: int,
    repeats: int,
    options: Mapping[str, Any],
) -> Response:
    """Measure the blends worth measuring on ``response`` (with ``repeats`` [-] each, towards
    the guarantee up to ``rng`` [counts]; adaptive: a first stage of them, since a blend is
    evidence for the design, and the design's validation measures it afresh); the response
    with them, or as it was when there are none or the budget is spent."""
    keys = ("deadzone", "statistics", "durations", "max_amplitude", "sample_period")
    keys += ("between", "amplitude_step", "reserve", "objective")
    blend_options = {k: options[k] for k in keys if k in options}
    if loop.adaptive:
        blend_options["exclude_nodes"] = knee_shapes(response)
        repeats = first_stage(repeats)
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
    sequential: bool,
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
    stopped: str | None = None
    worse = repaired = False  # the last design was no better than what holds; repaired since
    while True:
        try:
            # the campaign's promise rests on each round's fresh validation, never on the
            # design's own repeats: a design on few of them only costs a round
            result: Design = design(
                response,
                alpha=alpha,
                range=rng,
                allow_few_repeats=True,
                exclude_nodes=knee_shapes(response) if loop.adaptive else (),
                **options,
            )
        except InfeasibleDesign as err:
            if certified is None:
                raise InfeasibleDesign(
                    f"no design on the evidence of {len(loop.evidence)} logs: {err}"
                ) from None
            last_error = err  # the evidence of the last round left no design: keep what held
            break
        no_better = certified is not None and result.deadzone >= certified.deadzone
        if sequential and no_better and certified is not None:
            # no better than what holds: more evidence where the design fails; then one
            # validation of it (its fresh data is evidence too); then stop
            span = [d for d in range(1, result.deadzone + 1) for d in (d, -d)]
            if not repaired and _repair(loop, response, span, alpha, rng, per=4):
                repaired = True
                response = ingest(loop.evidence)
                continue
            if worse:
                stopped = (
                    f"further rounds cannot help: the designs on all the evidence have deadzone "
                    f"{result.deadzone}, no better than the {certified.deadzone} certified, after "
                    "a repair and a validation of their own"
                )
                break
            worse = True
        else:
            worse = repaired = False
        index = len(loop.rounds)
        response.write(loop.folder.file(index, "response.parquet"))
        result.write(loop.folder.file(index, "controller.json"))
        loop.pulse_period = result.table.pulse_period  # the default time limit's [s]
        r = _measure_validation(loop, result.table, response, repeats, sequential)
        if r is None:
            break
        r.design_deadzone, r.nodes = result.deadzone, len(result.nodes)
        r.controller = loop.folder.file(index, "controller.json").name
        try:
            cert = _certify_round(loop, result, r, index, sequential)
        except InfeasibleDesign as err:
            r.certified_deadzone, last_error = None, err
        else:
            last_error = None
            if certified is None or cert.deadzone <= certified.deadzone or not sequential:
                certified = cert  # sequential: the best that held is kept
                converged = cert.deadzone == result.deadzone
        loop.folder.record(r.index, loop.folder.done[r.index], loop.rounds)
        loop.tell()
        if converged:
            break
        response = ingest(loop.evidence)  # the evidence now holds the validation passes
        if sequential and r.broken and _repair(loop, response, r.broken, alpha, rng):
            response = ingest(loop.evidence)
    loop.stopped = stopped
    return certified, converged, last_error


def _repair(
    loop: _Loop,
    response: Response,
    where: list[int],
    alpha: float,
    rng: int,
    per: int = 3,
) -> bool:
    """Where a design fails (the d a validation broke, or the deadzone of a design no better
    than what holds), measure other shapes that land there: a focused pass
    (:func:`toolkit.identification.focused_plan`) aimed at those |d| [counts], thinned to steps
    of ``1 + alpha / 4``, at ``per`` durations each, so that the next design has other nodes to
    choose from. Whether anything was measured."""
    aims: dict[int, list[float]] = {}
    for d in sorted(set(where), key=abs):
        mine = aims.setdefault(1 if d > 0 else -1, [])
        if not mine or abs(d) >= mine[-1] * (1.0 + 0.25 * alpha):
            mine.append(float(abs(d)))
    if loop.repairs >= MAX_REPAIRS:
        return False
    plan = focused_plan(
        response,
        alpha=alpha,
        range=rng,
        durations_per_target=per,
        sample_period=loop.period,
        targets=aims,
    )
    if not len(plan) or loop.measure("identify", plan) is None:
        return False
    loop.repairs += 1
    loop.tell()
    return True


def _measure_validation(
    loop: _Loop, table: ControllerTable, response: Response, repeats: int, sequential: bool
) -> Round | None:
    """Measure the validation of ``table``: every emitted pulse ``repeats`` [-] times, or in
    sequential passes (:mod:`toolkit.validation`) on top of the fresh data of earlier rounds;
    the last round measured (None when the budget is spent first)."""
    if not sequential:
        return loop.measure("validate", plan_validation(table, repeats=repeats))
    anchor_set = set(anchors(table))
    knees = frozenset(knee_pulses(table, response))
    last: Round | None = None
    for _ in range(MAX_VALIDATION_PASSES):
        fresh = _fresh(loop, table)
        wanted = next_pulses(table, fresh, anchor_set, repeats, knees)
        if not wanted and last is None:  # every design gets a pass of its own anchors
            wanted = {d: first_stage(repeats) for d in sorted(anchor_set)}
        if not wanted:
            break
        if last is not None:
            loop.tell()  # the pass before: the last one's line comes with its certificate
        r = loop.measure("validate", validation_plan(table, wanted))
        if r is None:
            return None
        loop.validation_logs.append(loop.folder.path / r.log)
        last = r
    return last


def _fresh(loop: _Loop, table: ControllerTable) -> FreshBounds:
    """The fresh bounds of ``table``'s pulses on every validation log of the campaign so far."""
    if not loop.validation_logs:
        return FreshBounds.unmeasured(np.arange(-table.range, table.range + 1))
    shapes, _ = load_validation(list(loop.validation_logs), table.sample_period, "raw")
    return fresh_bounds(table, shapes, bracket=True)


def _certify_round(
    loop: _Loop, result: Design, r: Round, index: int, sequential: bool
) -> Certified:
    """Certify the design on its validation round's log (sequential: on every validation log
    of the campaign, bracketed), write the certificate beside it and note the certified
    deadzone [counts] and the broken d in the round; InfeasibleDesign when the fresh data break
    (10) beyond any deadzone."""
    folder = loop.folder
    if sequential:
        cert = certify(result.table, list(loop.validation_logs), bracket=True)
    else:
        cert = certify(result.table, folder.path / r.log)
    cert.write(folder.file(index, "certified.json"))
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
            f"({loop.spent} spent{_spent_time(loop)}){why}"
        )
    certified.write(final)
    seconds = loop.experiment_seconds
    if seconds is None:
        seconds = certified.table.pulse_period
    done = Campaign(
        loop.folder.path,
        loop.rounds,
        certified,
        converged,
        loop.budget,
        given,
        seconds,
        loop.stopped,
    )
    summary = done.to_dict()
    del summary["folder"]  # the manifest is the same wherever the folder is
    loop.folder.write_manifest(summary)
    return done


def _spent_time(loop: _Loop) -> str:
    seconds = loop.seconds()
    return "" if seconds is None else f", about {rig_time(loop.spent * seconds)} of rig time"


def _plan_sha(plan: Plan) -> str:
    """SHA-256 of a plan's content (its Arrow table and metadata)."""
    return hashlib.sha256(
        (content_sha256(plan.to_arrow()) + json_text(plan.metadata)).encode()
    ).hexdigest()
