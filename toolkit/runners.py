"""How a campaign measures a plan: on the bundled rig, or through any command line.

A runner is called with the plan to measure (Parquet), the experiments file to write and the
round's number. :class:`RigRunner` measures on the simulator; :class:`CommandRunner` runs a rig's
own command line (docs/runner.md is its contract) in a process group of its own, bounded in time
(:func:`runner_timeout`), ended with the campaign, its output kept to a tail for the messages
(:mod:`toolkit._process`).
"""

from __future__ import annotations

import shlex
import signal
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from toolkit._checks import check_positive
from toolkit._process import run_command
from toolkit.controller import strip_trailing_zeros
from toolkit.errors import RunnerError, ToolkitError, UsageError
from toolkit.ingest import read_experiments
from toolkit.io import write_parquet
from toolkit.plans import Plan, read_plan
from toolkit.sim import Rig, simulate

__all__ = [
    "RUNNER_PULSE_PERIODS_PER_EXPERIMENT",
    "RUNNER_SECONDS_PER_EXPERIMENT",
    "RUNNER_TIMEOUT_FLOOR",
    "CommandRunner",
    "RigRunner",
    "check_runner_log",
    "runner_timeout",
]


@dataclass(frozen=True)
class RigRunner:
    """Measure plans on the bundled simulated rig.

    Attributes
    ----------
    rig : str or Rig
        A preset name or TOML file (:func:`toolkit.sim.rig.load_rig`), or a rig.
    seed : int
        The campaign's seed; round k measures with seed ``1000 * seed + k``.
    """

    rig: str | Rig = "paper"
    seed: int = 1

    @property
    def name(self) -> str:
        """How the runner is named in messages."""
        return f"rig {self.rig.name if isinstance(self.rig, Rig) else self.rig}"

    def __call__(self, plan: Path, out: Path, round: int) -> None:
        """Measure the plan (with trajectories) and write the experiments to ``out``."""
        table = simulate(self.rig, plan, seed=1000 * self.seed + round, trajectories=True)
        write_parquet(table, out)


RUNNER_TIMEOUT_FLOOR = 300.0
"""The time a runner gets for any round, besides its experiments' (start-up, homing) [s]."""

RUNNER_SECONDS_PER_EXPERIMENT = 2.0
"""The least time a runner gets per experiment of a round's plan [s]: ten times the README's
0.2 s for a pulse, the rest after it and a move to a new start."""

RUNNER_PULSE_PERIODS_PER_EXPERIMENT = 20
"""Pulse periods a runner gets per experiment, where that is longer than
:data:`RUNNER_SECONDS_PER_EXPERIMENT` [-]."""


def runner_timeout(experiments: int, pulse_period: float | None = None) -> float:
    """The default time limit of a command runner's round: generous, so that only a hung one
    meets it.

    :data:`RUNNER_TIMEOUT_FLOOR` plus, per experiment of the plan, the longer of
    :data:`RUNNER_SECONDS_PER_EXPERIMENT` and :data:`RUNNER_PULSE_PERIODS_PER_EXPERIMENT` pulse
    periods: 300 s + experiments × max(2 s, 20 × pulse period). The paper's identification grid
    (4,510 experiments) gets 9,320 s, a validation round of 2,800 experiments 5,900 s.

    Parameters
    ----------
    experiments : int
        Experiments of the round's plan (the sum of its repeats) [-].
    pulse_period : float, optional
        The time between pulses [s], when the round knows it (``--pulse-period``, or the
        validated design's); without it the per-experiment least applies.

    Returns
    -------
    float
        The time limit [s].
    """
    per = RUNNER_SECONDS_PER_EXPERIMENT
    if pulse_period is not None:
        per = max(per, RUNNER_PULSE_PERIODS_PER_EXPERIMENT * float(pulse_period))
    return RUNNER_TIMEOUT_FLOOR + int(experiments) * per


def _seconds(t: float) -> str:
    """A time limit as messages write it [s]."""
    return f"{t:.0f}" if t >= 100 else f"{t:g}"


def _ended(returncode: int) -> str:
    """How a shell ended, in words: its exit code, or the signal that ended it."""
    if returncode >= 0:
        return f"exit code {returncode}"
    try:
        return f"ended by {signal.Signals(-returncode).name}"
    except ValueError:
        return f"ended by signal {-returncode}"


@dataclass(frozen=True)
class CommandRunner:
    """Measure plans with any command line: the plan, the log to write and the round filled in.

    The command runs in a shell (pipes and redirections work), with the paths quoted. It gets the
    plan as ``{plan}`` (Parquet) or ``{plan_json}`` (the same plan as JSON, for runners without
    pyarrow, such as the experiment runner of the ROS 1 export), and writes the experiments to
    ``{out}`` (Parquet) or ``{out_csv}`` (CSV in the experiments schema, read as ``toolkit
    ingest`` reads CSV, into ``{out}``). It must exit 0 and write exactly the plan's pulses.
    ``{round}`` is the round's number. The CSV is left in place (a campaign removes it once the
    round's log is checked), so a runner that resumes its output (the ROS 1 runner does) resumes
    a round the campaign was stopped in.

    The command runs in a session of its own, stdin empty, and everything it started is ended
    with it (SIGTERM, SIGKILL after :data:`toolkit._process.GRACE`): when it exits, when it runs
    past ``timeout``, and when the caller is interrupted, fails or dies (docs/runner.md says
    what is guaranteed). Of its stdout and stderr the last 64 KiB are kept, for the message.

    Attributes
    ----------
    command : str
        The command line, e.g. ``"python my_rig.py --plan {plan} --log {out}"`` or ``"rosrun
        pulse_controller pulse_controller_runner _plan:={plan_json} _out:={out_csv}"``.
    timeout : float, optional
        The time limit of a round [s]; by default :func:`runner_timeout` of the plan's
        experiments and the pulse period the round knows: 300 s + experiments × max(2 s, 20 ×
        pulse period).
    """

    command: str
    timeout: float | None = None

    def __post_init__(self) -> None:
        for one_of in (("{plan}", "{plan_json}"), ("{out}", "{out_csv}")):
            if not any(p in self.command for p in one_of):
                raise UsageError(
                    f"--runner {self.command!r} needs the placeholder {' or '.join(one_of)}"
                )
        try:
            self.command.format(plan="p", plan_json="j", out="o", out_csv="c", round=0)
        except (KeyError, IndexError, ValueError) as err:
            raise UsageError(
                f"--runner {self.command!r}: only {{plan}}, {{plan_json}}, {{out}}, {{out_csv}} "
                f"and {{round}} may be filled in ({err!r})"
            ) from None
        object.__setattr__(self, "timeout", check_positive(self.timeout, "--runner-timeout", "s"))

    @property
    def name(self) -> str:
        """How the runner is named in messages."""
        return f"runner {self.command!r}"

    def wrote(self, out: Path) -> Path:
        """The file the command is told to write for ``out``: its CSV with ``{out_csv}``.

        Parameters
        ----------
        out : pathlib.Path
            The experiments file (Parquet) the runner is to produce.
        """
        if "{out_csv}" not in self.command:
            return out
        csv = out.with_suffix(".csv")
        return csv if csv != out else out.with_name(f"{out.name}.csv")

    def __call__(
        self, plan: Path, out: Path, round: int, *, pulse_period: float | None = None
    ) -> None:
        """Run the command; a non-zero exit or the time limit is a RunnerError with the
        command's last words.

        Parameters
        ----------
        plan : pathlib.Path
            The plan to measure (Parquet).
        out : pathlib.Path
            The experiments file to write (Parquet).
        round : int
            The round's number [-].
        pulse_period : float, optional
            The time between pulses [s], for the default time limit (:func:`runner_timeout`).
        """
        plan_json = plan.with_suffix(".json")
        if "{plan_json}" in self.command:
            read_plan(plan).write(plan_json)
        out_csv = self.wrote(out)
        line = self.command.format(
            plan=shlex.quote(str(plan)),
            plan_json=shlex.quote(str(plan_json)),
            out=shlex.quote(str(out)),
            out_csv=shlex.quote(str(out_csv)),
            round=round,
        )
        limit = self.timeout
        if limit is None:
            limit = runner_timeout(int(read_plan(plan).frame["repeats"].sum()), pulse_period)
        done = run_command(line, limit)
        said = done.last_line()
        if done.timed_out:
            last = f" (its last line: {said})" if said else ""
            raise RunnerError(
                f"{self.name}, round {round}: ran past its time limit of {_seconds(limit)} s "
                f"measuring {plan} and was stopped{last}; if the rig needs longer, give "
                f"--runner-timeout SECONDS (more than {_seconds(limit)}) and run again"
            )
        if done.returncode != 0:
            raise RunnerError(
                f"{self.name}, round {round}: {_ended(done.returncode)} measuring {plan} "
                f"({said or 'no output'})"
            )
        if "{out_csv}" in self.command:
            if not out_csv.is_file():
                raise RunnerError(f"{self.name}, round {round}: it wrote no {out_csv}")
            write_parquet(read_experiments(out_csv).table, out)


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


def check_runner_log(
    runner_name: str,
    index: int,
    plan: Plan,
    log: Path,
    period: float | None,
    shown: Path | None = None,
) -> int:
    """The runner's experiments are the plan's: every shape, its repeats, nothing else.

    Parameters
    ----------
    runner_name : str
        The runner, as messages name it.
    index : int
        The campaign round [-].
    plan : Plan
        The plan the runner measured.
    log : path
        The experiments file it wrote (Parquet).
    period : float or None
        The control sample period [s] at which rectangular rows compare with sampled ones; from
        the plan or the log when None.
    shown : path, optional
        The file the runner was told to write (its CSV, read into ``log``), for the messages.

    Returns
    -------
    int
        The experiments in the log [-].

    Raises
    ------
    RunnerError
        No file, a file that breaks the experiments contract, shapes the plan does not ask
        for, or fewer repeats of a shape than it asks for.
    """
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
            f"of {_describe(k)} ({len(short)} shape{'' if len(short) == 1 else 's'} short)"
        )
    return int(table.num_rows)


def _describe(key: tuple) -> str:
    if key[0] == "rect":
        return f"amplitude {key[1]:g} N·m for {key[2] * 1e3:g} ms"
    samples = key[1]
    head = ", ".join(f"{x:g}" for x in samples[:4]) + (", ..." if len(samples) > 4 else "")
    return f"torque [{head}] N·m ({len(samples)} samples)"
