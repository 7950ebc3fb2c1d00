"""The ``toolkit`` command: each command parses, calls one library function and prints.

Errors of the toolkit become one line on stderr and an exit code: 2 for usage and data errors, 1
for a well-posed problem without a solution (no design at the requested alpha).
"""

from __future__ import annotations

import contextlib
import functools
import json
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from toolkit._version import __version__
from toolkit.artefacts import WrongArtefactError, check_inputs, refuse_overwrite
from toolkit.errors import ToolkitError, UsageError, file_system_error
from toolkit.io import check_output_folder

__all__ = ["app", "main"]

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    context_settings={"help_option_names": ["-h", "--help"]},
    rich_markup_mode=None,  # plain help: rich markup would eat the units ([counts], [s])
    help="Precise positioning with fuzzy-logic torque pulses: simulate, ingest, design, export, "
    "verify.",
)

F = TypeVar("F", bound=Callable[..., Any])


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"toolkit {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", is_eager=True, callback=_print_version, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """Precise positioning with fuzzy-logic torque pulses (Popović, Gorinevsky, Goldenberg)."""


def _fail(message: str, code: int) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def _handles_errors(command: F) -> F:
    """Turn the toolkit's exceptions into one line on stderr and their exit code.

    A file given to the wrong stage is named with the command that read it (``plan --validate``
    when the flag changes what the command reads); the files are checked against what the
    command reads (:func:`toolkit.artefacts.check_inputs`) before it runs. An ``OSError`` the
    library did not name (a symbolic link loop, a full disk, a read-only file system) is one line
    too, the path and what happened (:func:`toolkit.errors.file_system_error`), exit 2.
    """

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            check_inputs(command.__name__, kwargs)
            return command(*args, **kwargs)
        except WrongArtefactError as err:
            stage = command.__name__ + (" --validate" if kwargs.get("validate") else "")
            _fail(str(err if err.stage is not None else err.at(stage)), err.exit_code)
        except ToolkitError as err:
            _fail(str(err), err.exit_code)
        except OSError as err:  # what the file system refused, in words: exit 2
            _fail(str(file_system_error(err)), 2)

    return wrapper  # type: ignore[return-value]


@contextlib.contextmanager
def _progress(label: str) -> Iterator[Callable[[int, int], None] | None]:
    """A progress bar on stderr when it is a terminal: yields a callable(done, total)."""
    if not sys.stderr.isatty():
        yield None
        return
    with typer.progressbar(length=1, label=label, file=sys.stderr) as bar:

        def update(done: int, total: int) -> None:
            bar.length = total
            bar.update(done - bar.pos)

        yield update


def _file(name: str) -> Path | None:
    """A name that is an existing file (a rig TOML, a plan given as --grid), else None."""
    path = Path(name)
    return path if path.is_file() else None


def _durations(text: str | None) -> list[float] | None:
    """``--durations 0.001,0.005`` [s] as a list."""
    if not text:
        return None
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        _fail(f"--durations {text!r}: expected comma-separated seconds, e.g. 0.001,0.005", 2)
        raise  # unreachable


Alpha = Annotated[float, typer.Option(help="Convergence rate alpha of condition (10), in (0, 1).")]
VerifyRig = Annotated[str, typer.Option("--rig", help="Rig preset name or TOML path.")]
EpisodeSeed = Annotated[int, typer.Option("--seed", help="Seed of starts, targets and rig draws.")]
Targets = Annotated[
    int,
    typer.Option("--targets", help="Targets within ± this many counts of the start [counts]."),
]
Range = Annotated[int, typer.Option("--range", help="Largest error the guarantee covers [counts].")]
Baseline = Annotated[str, typer.Option(help="Baselines: pid, pwc, papwc, impulse; all or none.")]
Deadzone = Annotated[
    str, typer.Option(help="Deadzone [counts], or 'auto' for the smallest that has a design.")
]
Statistics = Annotated[
    str, typer.Option(help="Bounds used in (10): inflated (default), raw or fitted.")
]
Between = Annotated[
    str, typer.Option(help="Bounds between measured amplitudes: linear or hull (conservative).")
]
Durations = Annotated[
    str | None, typer.Option(help="Node pulse durations allowed [s], comma-separated.")
]
MaxAmplitude = Annotated[float | None, typer.Option(help="Largest node amplitude |A| [N·m].")]
# Where experiments are in a ROS bag (toolkit.ingest.bags.BagOptions).
CountsPerRev = Annotated[
    int | None,
    typer.Option(help="Bags: encoder counts per revolution, rad -> counts [counts/rev]."),
]
JointStates = Annotated[str, typer.Option(help="Bags: the sensor_msgs/JointState topic.")]
Joint = Annotated[
    str | None, typer.Option(help="Bags: the joint's name (default: the only joint).")
]
Effort = Annotated[str, typer.Option(help="Bags: the std_msgs/Float64 effort command topic [N·m].")]
AmplitudeStep = Annotated[
    float | None, typer.Option(help="With fitted statistics, candidate amplitude step [N·m].")
]
SamplePeriod = Annotated[
    float | None, typer.Option(help="Control sample period [s], if the data has none.")
]
PulsePeriod = Annotated[
    float | None,
    typer.Option(help="Time between pulses [s]; default: longest settling time rounded up."),
]
Objective = Annotated[
    str,
    typer.Option(
        help="reserve: (10) at (1 - reserve) alpha within --max-nodes, then the largest margin; "
        "fewest: the fewest nodes at alpha."
    ),
]
Reserve = Annotated[
    float | None,
    typer.Option(help="Fraction of alpha kept free on the design data (reserve objective) [-]."),
]
MaxNodes = Annotated[
    int | None,
    typer.Option(help="At most this many nodes (32 for the reserve objective), largest margin."),
]


@app.command()
@_handles_errors
def simulate(
    out: Annotated[Path, typer.Option("--out", "-o", help="The experiments table to write.")],
    rig: Annotated[str, typer.Option(help="Rig preset name (paper, benchtop) or TOML path.")] = (
        "paper"
    ),
    grid: Annotated[
        str, typer.Option(help="Identification grid: paper (451 shapes) or fine (Table 1).")
    ] = "paper",
    plan: Annotated[
        Path | None, typer.Option(help="A Parquet plan of pulse shapes instead of a grid.")
    ] = None,
    durations: Durations = None,
    reps: Annotated[int, typer.Option(help="Repeats per shape (unless the plan says).")] = 10,
    seed: Annotated[int, typer.Option(help="Seed: the same seed gives the same file.")] = 1,
    trajectories: Annotated[
        bool, typer.Option(help="Log the encoder trajectory of every experiment.")
    ] = False,
) -> None:
    """Run an identification campaign on the bundled stick-slip rig."""
    from toolkit.io import write_parquet
    from toolkit.sim import load_rig, simulate_campaign
    from toolkit.sim.campaign import campaign_shapes
    from toolkit.sim.shapes import GRIDS

    grid_plan = None if plan is not None or grid in GRIDS else _file(grid)
    refuse_overwrite("--out", out, [plan, grid_plan, _file(rig)])
    preset = load_rig(rig)
    shapes = campaign_shapes(plan or grid, durations=None if plan else _durations(durations))
    with _progress("simulating") as progress:
        table = simulate_campaign(
            preset, shapes, reps=reps, seed=seed, trajectories=trajectories, progress=progress
        )
    write_parquet(table, out)
    typer.echo(f"{table.num_rows} experiments of {len(shapes)} pulse shapes on rig {preset.name}")
    typer.echo(f"wrote {out}")


@app.command()
@_handles_errors
def ingest(
    experiments: Annotated[
        list[Path],
        typer.Argument(
            help="Parquet or CSV files of experiments, directories of them, or ROS bags (.bag, "
            "a ROS 2 bag folder, .db3, .mcap)."
        ),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="The response table to write.")],
    map_: Annotated[
        list[str] | None,
        typer.Option(
            "--map",
            help="Column mapping CANONICAL=SOURCE or CANONICAL=SOURCE:UNIT, repeatable, e.g. "
            "final_position=theta_end, duration=pulse_ms:ms (units: s, ms, us; N·m, mN·m; "
            "counts).",
        ),
    ] = None,
    centre: Annotated[
        str, typer.Option(help="Centre of the distribution: midrange, median or mean.")
    ] = "midrange",
    coverage: Annotated[
        float | None, typer.Option(help="Coverage of the inflated bounds (0..1).")
    ] = None,
    confidence: Annotated[
        float | None, typer.Option(help="Confidence of the inflated bounds (0..1).")
    ] = None,
    window: Annotated[
        int | None, typer.Option(help="Neighbouring amplitudes pooled per side for the bounds.")
    ] = None,
    bounds: Annotated[bool, typer.Option(help="Compute the inflated bounds.")] = True,
    fit: Annotated[bool, typer.Option(help="Fit monotone centre curves and envelopes.")] = True,
    amplitude_decimals: Annotated[
        int, typer.Option(help="Shapes match on amplitude [N·m] rounded to this many decimals.")
    ] = 6,
    duration_decimals: Annotated[
        int, typer.Option(help="Shapes match on duration [s] rounded to this many decimals.")
    ] = 7,
    settle_window: Annotated[
        float, typer.Option(help="A logged trajectory is at rest over its last window [s].")
    ] = 0.02,
    settle_band: Annotated[
        int, typer.Option(help="Largest spread over that window counted as rest [counts].")
    ] = 0,
    counts_per_rev: CountsPerRev = None,
    joint_states: JointStates = "/joint_states",
    joint: Joint = None,
    effort: Effort = "/effort_command",
    bag_sample_period: Annotated[
        float | None,
        typer.Option(
            "--bag-sample-period",
            help="Bags: the effort's sample period [s] (default: the median interval in pulses).",
        ),
    ] = None,
    bag_settle: Annotated[
        float,
        typer.Option(
            "--bag-settle", help="Bags: at rest = the joint at one count for this long [s]."
        ),
    ] = 0.05,
    bag_jitter: Annotated[
        float,
        typer.Option(
            "--bag-jitter",
            help="Bags: a pulse sample later than the sample period plus this is left out [s].",
        ),
    ] = 0.02,
    save_experiments: Annotated[
        Path | None,
        typer.Option(help="Also write the validated experiments (e.g. cut from bags) as Parquet."),
    ] = None,
    sample_period: Annotated[
        float | None,
        typer.Option(
            metavar="<s>",
            help="Control sample period [s] of the rows that log none; durations are checked "
            "against it.",
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
    verbose: Annotated[
        bool, typer.Option("--verbose", "-v", help="Print the statistics of every pulse shape.")
    ] = False,
) -> None:
    """Validate experiment logs and write the displacement statistics per pulse shape."""
    from toolkit.ingest import BagOptions, parse_mapping
    from toolkit.ingest import ingest as run

    refuse_overwrite("--out", out, experiments)
    if save_experiments is not None:
        refuse_overwrite("--save-experiments", save_experiments, experiments)
    bag = None
    if counts_per_rev is not None:
        bag = BagOptions(
            counts_per_rev=counts_per_rev,
            joint_states=joint_states,
            joint=joint,
            effort=effort,
            sample_period=bag_sample_period,
            settle=bag_settle,
            jitter=bag_jitter,
        )
    response = run(
        experiments,
        mapping=parse_mapping(map_ or []),
        centre=centre,
        coverage=coverage,
        confidence=confidence,
        window=window,
        bounds=bounds,
        fit=fit,
        amplitude_decimals=amplitude_decimals,
        duration_decimals=duration_decimals,
        settle_window=settle_window,
        settle_band=settle_band,
        bag=bag,
        save_experiments=save_experiments,
        sample_period=sample_period,
    )
    response.write(out)
    if as_json:
        typer.echo(json.dumps(response.to_json(), indent=2, sort_keys=True, allow_nan=False))
    else:  # the summary holds the warnings (all of them with --verbose)
        typer.echo(response.summary(verbose=verbose))
        if not verbose:
            typer.echo("the statistics of every shape: --verbose; everything as JSON: --json")
        typer.echo(f"wrote {out}")


@app.command()
@_handles_errors
def design(
    response: Annotated[Path, typer.Argument(help="The response table (toolkit ingest).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="The controller table to write.")],
    alpha: Alpha = 0.5,
    range_: Range = 128,
    deadzone: Deadzone = "auto",
    statistics: Statistics = "inflated",
    between: Between = "linear",
    durations: Durations = None,
    max_amplitude: MaxAmplitude = None,
    amplitude_step: AmplitudeStep = None,
    objective: Objective = "reserve",
    reserve: Reserve = None,
    tie_break: Annotated[
        str,
        typer.Option(help="Of --objective fewest: margin (largest worst margin) or none."),
    ] = "margin",
    max_nodes: MaxNodes = None,
    pulse_period: PulsePeriod = None,
    sample_period: SamplePeriod = None,
    allow_few_repeats: Annotated[
        bool,
        typer.Option(
            help="Design even when the bounds of the shapes the table rests on come from fewer "
            "repeats than their coverage needs (refused otherwise, exit 1)."
        ),
    ] = False,
    plot: Annotated[
        Path | None, typer.Option(help="Write the margin curve (like Fig. 7b) to this PNG.")
    ] = None,
    nodes: Annotated[
        Path | None,
        typer.Option(
            metavar="<csv>",
            help="Given nodes instead of computed ones (a hand design such as the paper's "
            "Table 2): CSV of amplitude [N·m], duration [s], displacement [counts]; needs an "
            "integer --deadzone. The table is written with its certificate on the data, which "
            "says where (10) fails or was never measured.",
        ),
    ] = None,
) -> None:
    """Compute the node set that satisfies condition (10) with a reserve, with its certificate."""
    from toolkit.design import design as run

    refuse_overwrite("--out", out, [response])
    refuse_overwrite("--plot", plot, [response])
    if nodes is not None:
        refuse_overwrite("--out", out, [nodes])
        _given(
            response,
            nodes,
            out,
            plot,
            alpha,
            range_,
            deadzone,
            statistics,
            between,
            pulse_period,
            sample_period,
        )
        return
    result = run(
        response,
        alpha=alpha,
        range=range_,
        deadzone=deadzone,
        objective=objective,
        reserve=reserve,
        statistics=statistics,
        between=between,
        durations=_durations(durations),
        max_amplitude=max_amplitude,
        amplitude_step=amplitude_step,
        tie_break=tie_break,
        max_nodes=max_nodes,
        pulse_period=pulse_period,
        sample_period=sample_period,
        allow_few_repeats=allow_few_repeats,
    )
    _write_design(result, out, plot)


def _write_design(result: Any, out: Path, plot: Path | None) -> None:
    """Write a design (computed or given) and its margin curve; print its nodes and summary."""
    result.write(out)
    if plot is not None:
        result.save_plot(plot)
    typer.echo(result.table_text())
    typer.echo(result.summary())
    typer.echo(f"wrote {out}" + (f" and {plot}" if plot is not None else ""))


def _given(
    response: Path,
    nodes: Path,
    out: Path,
    plot: Path | None,
    alpha: float,
    range_: int,
    deadzone: str,
    statistics: str,
    between: str,
    pulse_period: float | None,
    sample_period: float | None,
) -> None:
    """``toolkit design --nodes``: the table of given nodes and its certificate on the data."""
    from toolkit.design.given import given_nodes, read_nodes

    if str(deadzone).strip().lower() == "auto":
        raise UsageError("--nodes needs an integer --deadzone (no deadzone is chosen for them)")
    result = given_nodes(
        response,
        read_nodes(nodes),
        alpha=alpha,
        range=range_,
        deadzone=deadzone,
        statistics=statistics,
        between=between,
        pulse_period=pulse_period,
        sample_period=sample_period,
    )
    _write_design(result, out, plot)


@app.command()
@_handles_errors
def plan(
    source: Annotated[
        Path,
        typer.Argument(help="The response table, or with --validate the controller table."),
    ],
    out: Annotated[
        Path,
        typer.Option(
            "--out", "-o", help="The plan to write: Parquet, or JSON (for runners) by a .json name."
        ),
    ],
    validate: Annotated[
        bool,
        typer.Option(
            "--validate", help="Plan the pulses the controller emits for every d in range."
        ),
    ] = False,
    repeats: Annotated[
        int | None, typer.Option(help="Experiments per pulse shape (10; 20 with --validate).")
    ] = None,
    alpha: Alpha = 0.5,
    range_: Range = 128,
    deadzone: Deadzone = "auto",
    statistics: Statistics = "inflated",
    between: Between = "linear",
    durations: Durations = None,
    max_amplitude: MaxAmplitude = None,
    amplitude_step: AmplitudeStep = None,
    sample_period: SamplePeriod = None,
) -> None:
    """Write the pulses worth measuring: blends that allow fewer nodes, or a validation plan."""
    from toolkit.certify import plan_validation
    from toolkit.design.blends import plan_blends

    refuse_overwrite("--out", out, [source])
    if validate:
        result = plan_validation(source, repeats=20 if repeats is None else repeats)
    else:
        result = plan_blends(
            source,
            alpha=alpha,
            range=range_,
            deadzone=deadzone,
            statistics=statistics,
            between=between,
            durations=_durations(durations),
            max_amplitude=max_amplitude,
            amplitude_step=amplitude_step,
            sample_period=sample_period,
            repeats=10 if repeats is None else repeats,
        )
    typer.echo(result.summary())
    if len(result) == 0:
        typer.echo("nothing to measure: no plan written")
        return
    result.write(out)
    typer.echo(f"wrote {out}")


@app.command()
@_handles_errors
def certify(
    controller: Annotated[Path, typer.Argument(help="The designed controller table.")],
    validation: Annotated[
        list[Path],
        typer.Argument(
            help="The validation log (experiments of plan --validate) or its response; several "
            "experiments logs are pooled (a campaign's passes); with --field, an operation log "
            "(Parquet, or a ROS bag with --counts-per-rev)."
        ),
    ],
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="The certified table to write.")
    ] = None,
    field: Annotated[
        bool,
        typer.Option(
            "--field",
            help="Check the table on operation logs: (10) at every d they exercised, the gaps "
            "listed; writes no table; exit 1 when (10) breaks.",
        ),
    ] = False,
    plan_gaps: Annotated[
        Path | None,
        typer.Option(help="With --field: write the validation plan of the d never exercised."),
    ] = None,
    repeats: Annotated[
        int, typer.Option(help="With --plan-gaps: experiments per pulse shape.")
    ] = 20,
    counts_per_rev: CountsPerRev = None,
    joint_states: JointStates = "/joint_states",
    joint: Joint = None,
    effort: Effort = "/effort_command",
    statistics: Annotated[
        str, typer.Option(help="Bounds of the fresh data: raw extremes or inflated.")
    ] = "raw",
    max_deadzone: Annotated[
        int | None, typer.Option(help="Largest deadzone the certificate may raise to [counts].")
    ] = None,
    keep: Annotated[
        str,
        typer.Option(
            help="Where fresh data breaks (10): deadzone (raise it to cover the breaks) or range "
            "(keep the deadzone, shrink the range below the smallest |d| that breaks)."
        ),
    ] = "deadzone",
    bracket: Annotated[
        bool,
        typer.Option(
            help="Bound pulses the logs lack by measured ones on either side where monotone."
        ),
    ] = False,
) -> None:
    """Recompute condition (10) on a fresh log of the emitted pulses (out-of-sample)."""
    from toolkit.certify import certify as run
    from toolkit.certify import field_check
    from toolkit.ingest import BagOptions

    bag = None
    if counts_per_rev is not None:
        bag = BagOptions(
            counts_per_rev=counts_per_rev, joint_states=joint_states, joint=joint, effort=effort
        )
    log: Path | list[Path] = validation[0] if len(validation) == 1 else validation
    if field:
        if len(validation) > 1:
            raise UsageError("--field checks one operation log at a time")
        if out is not None:
            raise UsageError("--field writes no table: drop --out (or drop --field to certify)")
        if plan_gaps is not None:
            refuse_overwrite("--plan-gaps", plan_gaps, [controller, *validation])
        check = field_check(controller, validation[0], bag=bag)
        typer.echo(check.summary())
        if plan_gaps is not None:
            check.gap_plan(repeats=repeats).write(plan_gaps)
            typer.echo(f"wrote {plan_gaps} ({len(check.gaps)} displacements to measure)")
        if not check.holds:
            raise typer.Exit(1)
        return
    if out is None:
        raise UsageError("--out is required: the certified table to write")
    if plan_gaps is not None:
        raise UsageError("--plan-gaps goes with --field")
    refuse_overwrite("--out", out, [controller, *validation])
    result = run(
        controller,
        log,
        statistics=statistics,
        max_deadzone=max_deadzone,
        keep=keep,
        bag=bag,
        bracket=bracket,
    )
    result.write(out)
    typer.echo(result.summary())
    typer.echo(f"wrote {out}")


@app.command()
@_handles_errors
def campaign(
    logs: Annotated[
        list[Path] | None,
        typer.Argument(help="Experiment logs already measured (default: measure the paper grid)."),
    ] = None,
    out: Annotated[
        Path, typer.Option("--out", "-o", help="The campaign folder (resumed if it holds one).")
    ] = Path("campaign"),
    alpha: Alpha = 0.5,
    range_: Range = 128,
    rig: Annotated[str, typer.Option(help="Measure on this bundled rig preset or TOML.")] = "paper",
    runner: Annotated[
        str | None,
        typer.Option(
            help="Measure with this command line instead: {plan} (Parquet to measure) or "
            "{plan_json} (the same as JSON), {out} (experiments Parquet to write) or {out_csv} "
            "(CSV), {round}."
        ),
    ] = None,
    runner_timeout: Annotated[
        float | None,
        typer.Option(
            help="Stop a --runner that runs longer than this in a round [s]; default: 300 s + "
            "max(2 s, 20 pulse periods) per experiment of the round's plan."
        ),
    ] = None,
    budget: Annotated[int, typer.Option(help="Experiments the campaign may measure.")] = 40_000,
    seed: Annotated[int, typer.Option(help="Seed of the bundled rig's rounds.")] = 1,
    deadzone: Deadzone = "auto",
    objective: Objective = "reserve",
    reserve: Reserve = None,
    max_nodes: MaxNodes = None,
    sample_period: SamplePeriod = None,
    pulse_period: PulsePeriod = None,
    map_: Annotated[
        list[str] | None,
        typer.Option(
            "--map", help="Column mapping of the logs given, CANONICAL=SOURCE (as for ingest)."
        ),
    ] = None,
    strategy: Annotated[
        str,
        typer.Option(
            help="adaptive: coarse and focused identification, sequential validation of anchors "
            "and brackets; grid: the paper's grid and every emitted pulse validated each round."
        ),
    ] = "adaptive",
    experiment_seconds: Annotated[
        float | None,
        typer.Option(
            help="Rig time of one experiment (pulse, settling, repositioning) for the rig-time "
            "estimates [s]; default: the design's pulse period."
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Run identify, plan, measure, design, validate and certify until the certificate holds."""
    from toolkit.campaign import CommandRunner, RigRunner
    from toolkit.campaign import campaign as run
    from toolkit.errors import Interrupted

    refuse_overwrite("--out", out, [*(logs or []), _file(rig)])
    options: dict[str, Any] = {"deadzone": deadzone, "objective": objective}
    for key, value in (
        ("reserve", reserve),
        ("max_nodes", max_nodes),
        ("sample_period", sample_period),
        ("pulse_period", pulse_period),
    ):
        if value is not None:
            options[key] = value
    if runner_timeout is not None and runner is None:
        raise UsageError("--runner-timeout goes with --runner")
    measure = (
        CommandRunner(runner, timeout=runner_timeout)
        if runner is not None
        else RigRunner(rig, seed)
    )
    from toolkit.ingest import parse_mapping

    try:
        result = run(
            logs or [],
            mapping=parse_mapping(map_ or []) or None,
            alpha=alpha,
            range=range_,
            out=out,
            runner=measure,
            budget=budget,
            design_options=options,
            progress=None if as_json else typer.echo,
            strategy=strategy,
            experiment_seconds=experiment_seconds,
        )
    except Interrupted as err:
        _fail(str(err), err.exit_code)
        raise  # unreachable
    if as_json:
        typer.echo(json.dumps(result.to_dict(), sort_keys=True))
    else:
        typer.echo(result.summary())
        typer.echo(f"wrote {out / 'certified.json'}")


@app.command()
@_handles_errors
def export(
    controller: Annotated[Path, typer.Argument(help="The controller (or certified) table.")],
    target: Annotated[str, typer.Option(help="Runtime to generate: c, python, ros1 or ros2.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder (written atomically).")],
    name: Annotated[
        str | None,
        typer.Option(help="C table symbol, Python module name, or ROS package name."),
    ] = None,
    force: Annotated[
        bool,
        typer.Option(
            help="Replace an output folder the toolkit wrote (refused if it holds anything else)."
        ),
    ] = False,
    uncertified: Annotated[
        bool,
        typer.Option(
            help="Export a design that toolkit certify has not checked on fresh experiments; "
            "every generated file says it is not certified."
        ),
    ] = False,
    dac_bits: Annotated[
        int | None, typer.Option(help="C: integer DAC runtime of this width, no FPU [bits].")
    ] = None,
    dac_full_scale: Annotated[
        float | None, typer.Option(help="C: torque at the DAC's full scale [N·m].")
    ] = None,
    counts_per_rev: Annotated[
        int | None,
        typer.Option(help="ROS: encoder counts per revolution, rad -> counts [counts/rev]."),
    ] = None,
    joint_name: Annotated[str | None, typer.Option(help="ROS: the joint to control.")] = None,
    maintainer: Annotated[str | None, typer.Option(help="ROS: package maintainer.")] = None,
    maintainer_email: Annotated[
        str | None, typer.Option(help="ROS: the maintainer's e-mail.")
    ] = None,
    license_: Annotated[
        str | None, typer.Option("--license", help="ROS: the package licence.")
    ] = None,
) -> None:
    """Generate a runtime (C99, standalone Python, ROS 1 or ROS 2) from a controller table."""
    from toolkit.export import export as run

    refuse_overwrite("--out", out, [controller], folder=True)
    result = run(
        controller,
        target=target,
        out=out,
        name=name,
        force=force,
        uncertified=uncertified,
        dac_bits=dac_bits,
        dac_full_scale=dac_full_scale,
        counts_per_rev=counts_per_rev,
        joint_name=joint_name,
        maintainer=maintainer,
        maintainer_email=maintainer_email,
        license=license_,
    )
    typer.echo(result.summary)


@app.command()
@_handles_errors
def verify(
    controller: Annotated[Path, typer.Argument(help="The (certified) controller table.")],
    rig: VerifyRig = "paper",
    runtime: Annotated[
        str, typer.Option(help="Runtimes, comma-separated: reference, python, c, ros1.")
    ] = "python",
    episodes: Annotated[int, typer.Option(help="Closed-loop episodes per runtime.")] = 1000,
    seed: EpisodeSeed = 1,
    targets: Targets = 100,
    min_success: Annotated[
        float, typer.Option(help="Exit 1 when the success rate is below this.")
    ] = 0.99,
    perturb: Annotated[
        float, typer.Option(help="Draw rigs with friction and inertia within ± this fraction [-].")
    ] = 0.0,
    export: Annotated[
        list[Path] | None,
        typer.Option(
            "--export",
            metavar="<dir>",
            help="An export folder to verify, repeatable (default: export afresh).",
        ),
    ] = None,
    baseline: Baseline = "pid",
    pid_duration: Annotated[
        float | None,
        typer.Option(
            metavar="<s>",
            help="Time the PID and the peers are given per episode [s] (default: the table's "
            "max_pulses × pulse period, the pulse controller's budget), searched for it.",
        ),
    ] = None,
    report: Annotated[
        Path | None, typer.Option(help="Write the HTML report (figures, JSON) to this folder.")
    ] = None,
    force: Annotated[
        bool,
        typer.Option(
            help="Replace a report folder the toolkit wrote (refused if it holds anything else)."
        ),
    ] = False,
    agreement_only: Annotated[
        bool,
        typer.Option(
            "--agreement-only",
            help="Only check that the runtimes give the reference's pulses, on every error and "
            "pulse for pulse in closed loop, on any rig that samples as the table does: no "
            "verdict, no baseline (--min-success, --baseline, --pid-duration unused); exit 1 "
            "when they differ.",
        ),
    ] = False,
) -> None:
    """Closed-loop Monte Carlo of every runtime on the bundled rig, against the guarantee."""
    from toolkit.verify import check_agreement, parse_baselines
    from toolkit.verify import verify as run

    if agreement_only and report is not None:
        raise UsageError("--report needs the success figures: not with --agreement-only")
    refuse_overwrite("--report", report, [controller, *(export or []), _file(rig)], folder=True)
    if report is not None:
        check_output_folder(report, force=force)  # before the episodes are run
    common: dict[str, Any] = {
        "rig": rig,
        "runtimes": runtime,
        "episodes": episodes,
        "seed": seed,
        "targets": targets,
        "perturb": perturb,
        "exports": export or None,
    }
    if agreement_only:
        with _progress("checking agreement") as progress:
            agreement = check_agreement(controller, progress=progress, **common)
        typer.echo(agreement.summary())
        raise typer.Exit(0 if agreement.agreed else 1)
    with _progress("verifying") as progress:
        result = run(
            controller,
            min_success=min_success,
            progress=progress,
            pid="pid" in parse_baselines(baseline),
            peers=baseline,
            pid_duration=pid_duration,
            **common,
        )
    typer.echo(result.summary())
    if report is not None:
        typer.echo(f"report: {result.write_report(report, force=force)}")
    if not result.passed:
        raise typer.Exit(1)


@app.command()
@_handles_errors
def compare(
    controllers: Annotated[
        list[Path],
        typer.Argument(help="Controller tables to compare, the first sets the PID's budget."),
    ],
    names: Annotated[
        str | None, typer.Option(help="Their names, comma-separated (default: the file names).")
    ] = None,
    rig: VerifyRig = "paper",
    episodes: Annotated[int, typer.Option(help="Closed-loop episodes per controller.")] = 1000,
    seed: EpisodeSeed = 1,
    targets: Targets = 100,
    accuracy: Annotated[
        int, typer.Option(help="Every row is also measured within ± this many counts [counts].")
    ] = 4,
    baseline: Baseline = "all",
    as_json: Annotated[bool, typer.Option("--json", help="Print the comparison as JSON.")] = False,
) -> None:
    """Controllers side by side on the same episodes: nodes, deadzones, pulses, errors, times."""
    from toolkit.verify.compare import compare as run

    if names is None:
        tables: dict[str, Path] | list[Path] = controllers
    else:
        given = [n.strip() for n in names.split(",")]
        if len(given) != len(controllers) or len(set(given)) != len(given):
            raise UsageError(
                f"--names gives {len(given)} distinct names for {len(controllers)} controllers"
            )
        tables = dict(zip(given, controllers, strict=True))
    result = run(
        tables,
        rig=rig,
        episodes=episodes,
        seed=seed,
        targets=targets,
        accuracy=accuracy,
        baselines=baseline,
    )
    typer.echo(result.to_json() if as_json else result.to_markdown())


def main() -> None:
    """Console-script entry point."""
    app(prog_name="toolkit")


if __name__ == "__main__":
    sys.exit(main())
