"""The command line: design, plan and certify parse, call, print, and map errors to exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from tests.toy import synthetic_response
from toolkit.cli import app
from toolkit.schemas import RESPONSE

runner = CliRunner()


@pytest.fixture(scope="module")
def response_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "response.parquet"
    pq.write_table(pa.Table.from_pandas(synthetic_response(), schema=RESPONSE), path)
    return path


def test_design_writes_table_and_plot(response_file: Path, tmp_path: Path) -> None:
    out, png = tmp_path / "controller.json", tmp_path / "margin.png"
    args = ["design", str(response_file), "--alpha", "0.5", "--range", "128"]
    result = runner.invoke(app, [*args, "--out", str(out), "--plot", str(png)])
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert doc["alpha"] == 0.5 and doc["range"] == 128
    assert result.output.splitlines()[0].startswith("Node")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("options", "expected"),
    [
        (["--alpha", "1.5"], "alpha"),
        (["--alpha", "0"], "alpha"),
        (["--deadzone", "-3"], "deadzone"),
        (["--deadzone", "2.5"], "deadzone"),
        (["--range", "-4"], "range"),
        (["--statistics", "best"], "statistics"),
    ],
)
def test_design_usage_errors_exit_2_and_write_nothing(
    response_file: Path, tmp_path: Path, options: list[str], expected: str
) -> None:
    out = tmp_path / "controller.json"
    result = runner.invoke(app, ["design", str(response_file), "--out", str(out), *options])
    assert result.exit_code == 2, result.output
    assert expected in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_design_of_a_file_that_is_not_a_response_exits_2(tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.parquet"
    pq.write_table(pa.table({"x": [1, 2]}), bogus)
    out = tmp_path / "controller.json"
    result = runner.invoke(app, ["design", str(bogus), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert "bogus.parquet" in result.stderr
    assert not out.exists()


def test_a_range_beyond_reach_exits_1(response_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "controller.json"
    result = runner.invoke(
        app, ["design", str(response_file), "--out", str(out), "--range", "100000"]
    )
    assert result.exit_code == 1 and "beyond what any measured pulse reaches" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not out.exists()


def test_infeasible_design_exits_1_with_a_diagnosis(response_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "controller.json"
    args = ["design", str(response_file), "--alpha", "0.1", "--deadzone", "3", "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 1, result.output
    assert "alpha" in result.stderr
    assert not out.exists()


def test_plan_validate_then_certify_roundtrip(response_file: Path, tmp_path: Path) -> None:
    from tests.toy import measure_pulses
    from toolkit.plans import read_plan

    controller = tmp_path / "controller.json"
    args = ["design", str(response_file), "--deadzone", "4", "--out", str(controller)]
    assert runner.invoke(app, args).exit_code == 0
    plan = tmp_path / "validation_plan.parquet"
    result = runner.invoke(app, ["plan", str(controller), "--validate", "--out", str(plan)])
    assert result.exit_code == 0, result.output
    frame = read_plan(plan).frame
    assert (frame["repeats"] == 20).all()
    fresh = measure_pulses(list(frame["torque"]), reps=20, seed=7)
    validation = tmp_path / "validation.parquet"
    pq.write_table(pa.Table.from_pandas(fresh, schema=RESPONSE), validation)
    certified = tmp_path / "certified.json"
    args = ["certify", str(controller), str(validation), "--out", str(certified)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "out-of-sample certificate" in result.output
    doc = json.loads(certified.read_text())
    assert doc["deadzone"] >= 4
    assert len(doc["out_of_sample"]["lhs"]) == 2 * 128 + 1


# ---------------------------------------------------------------------------------------------
# Help: every option's unit survives the rendering
# ---------------------------------------------------------------------------------------------
LIBRARY = {
    "simulate": ("toolkit.sim.campaign", "simulate"),
    "ingest": ("toolkit.ingest", "ingest"),
    "design": ("toolkit.design", "design"),
    "plan": ("toolkit.design.blends", "plan_blends"),
    "certify": ("toolkit.certify", "certify"),
    "export": ("toolkit.export", "export"),
    "verify": ("toolkit.verify", "verify"),
}
"""The library function each command calls, whose docstring gives each parameter's unit."""


def _commands() -> dict:
    import typer.main

    return typer.main.get_command(app).commands


def _blocks(text: str) -> dict[str, str]:
    """Option flag -> its help text as rendered (continuation lines joined)."""
    blocks: dict[str, list[str]] = {}
    current: list[str] | None = None
    for line in text.splitlines():
        stripped = line.strip()
        if line.startswith("  -"):
            current = [stripped]
            for flag in stripped.split("  ")[0].replace("/", ",").split(","):
                blocks[flag.strip().split(" ")[0]] = current
        elif current is not None and line.startswith("    ") and stripped:
            current.append(stripped)
        else:
            current = None
    return {flag: " ".join(lines) for flag, lines in blocks.items()}


def _rendered(name: str) -> dict[str, str]:
    result = runner.invoke(app, [name, "--help"], env={"COLUMNS": "100"})
    assert result.exit_code == 0, result.output
    return _blocks(result.output)


@pytest.mark.parametrize("name", sorted(LIBRARY))
def test_help_shows_every_unit_and_no_metavar_on_flags(name: str) -> None:
    import re

    blocks = _rendered(name)
    checked = 0
    for param in _commands()[name].params:
        if not getattr(param, "opts", None) or param.param_type_name != "option":
            continue
        flag = param.opts[0]
        assert flag in blocks, f"{name} --help lost the option {flag}"
        for unit in re.findall(r"\[[^\]]+\]", param.help or ""):
            assert unit in blocks[flag], f"{name} {flag}: {unit} is not shown: {blocks[flag]!r}"
            checked += 1
        if param.is_flag:
            assert "<" not in blocks[flag].split("  ")[0], f"{name} {flag} shows a metavar"
    assert name == "simulate" or checked, f"{name}: no unit in any option's help"


def test_help_gives_the_unit_the_library_documents() -> None:
    import importlib

    from tests.test_docstrings import UNIT, documented, is_physical

    compared = 0
    for name, (module, function) in LIBRARY.items():
        doc = getattr(importlib.import_module(module), function).__doc__
        entries = documented(doc, "Parameters")
        blocks = _rendered(name)
        for param in _commands()[name].params:
            key = param.name.rstrip("_")
            if param.param_type_name != "option" or key not in entries:
                continue
            units = [u for u in UNIT.findall(entries[key]) if u != "[-]"]  # dimensionless
            if not (is_physical(key, entries[key]) and units):
                continue
            compared += 1
            shown = blocks[param.opts[0]]
            assert any(u in shown for u in units), (
                f"{name} {param.opts[0]}: {units} not in {shown!r}"
            )
    assert compared >= 15, f"only {compared} options compared with the library"


# ---------------------------------------------------------------------------------------------
# A missing input: one error class, exit 2, "error: FILE: no such file"
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("command", "what"),
    [
        (["ingest", "{missing}.parquet", "--out", "{tmp}/r.parquet"], "file or directory"),
        (["design", "{missing}.parquet", "--out", "{tmp}/c.json"], "file"),
        (["plan", "{missing}.parquet", "--out", "{tmp}/p.parquet"], "file"),
        (["plan", "{missing}.json", "--validate", "--out", "{tmp}/p.parquet"], "file"),
        (["certify", "{missing}.json", "{missing}.parquet", "--out", "{tmp}/c.json"], "file"),
        (
            ["export", "{missing}.json", "--uncertified", "--target", "c", "--out", "{tmp}/e"],
            "file",
        ),
        (["verify", "{missing}.json", "--runtime", "reference"], "file"),
        (["simulate", "--plan", "{missing}.parquet", "--out", "{tmp}/x.parquet"], "file"),
        (["simulate", "--rig", "{missing}.toml", "--out", "{tmp}/x.parquet"], "file"),
    ],
)
def test_a_missing_input_is_one_error_line_and_exit_2(
    command: list[str], what: str, tmp_path: Path
) -> None:
    missing = tmp_path / "absent"
    args = [a.format(missing=missing, tmp=tmp_path) for a in command]
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    first = next(a for a in args if str(missing) in a)  # the first input named is reported
    assert result.stderr.strip().splitlines() == [f"error: {first}: no such {what}"]
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------
# certify --keep: shrink the range instead of raising the deadzone
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ends_broken_files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, list[int]]:
    """A designed controller.json and a validation log breaking (10) only at the range ends."""
    import numpy as np

    from tests.test_certify import _experiments, break_the_ends, fresh_broken
    from tests.toy import toy_measure
    from toolkit.certify import plan_validation
    from toolkit.design import design

    folder = tmp_path_factory.mktemp("keep")
    table = design(synthetic_response(seed=6), alpha=0.5, range=128).table
    controller = folder / "controller.json"
    table.write(controller)
    plan = plan_validation(table, repeats=20)
    rng = np.random.default_rng(123)
    draws = [toy_measure(t, 20, rng) for t in plan.frame["torque"]]
    log = break_the_ends(plan, _experiments(plan, draws))
    validation = folder / "validation.parquet"
    pq.write_table(log, validation)
    return controller, validation, fresh_broken(plan, log)


def test_certify_keep_range_shrinks_the_range(ends_broken_files, tmp_path: Path) -> None:
    controller, validation, broken = ends_broken_files
    r = min(abs(d) for d in broken) - 1
    out = tmp_path / "certified.json"
    args = ["certify", str(controller), str(validation), "--out", str(out)]
    result = runner.invoke(app, [*args, "--keep", "range"])
    assert result.exit_code == 0, result.output
    assert "kept: range" in result.output and f"wrote {out}" in result.output
    doc = json.loads(out.read_text())
    assert doc["range"] == r and len(doc["certificate"]["lhs"]) == 2 * r + 1
    assert doc["out_of_sample"]["kept"] == "range"
    # the default keeps the deadzone, which would have to cover the range: exit 1, nothing written
    again = tmp_path / "default.json"
    result = runner.invoke(app, ["certify", str(controller), str(validation), "--out", str(again)])
    assert result.exit_code == 1, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "--keep range" in lines[0]
    assert not again.exists()


def test_certify_keep_bogus_exits_2_and_writes_nothing(ends_broken_files, tmp_path: Path) -> None:
    controller, validation, _ = ends_broken_files
    out = tmp_path / "certified.json"
    args = ["certify", str(controller), str(validation), "--out", str(out), "--keep", "bogus"]
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "keep" in lines[0]
    assert not out.exists()


@pytest.mark.parametrize(
    ("with_period", "option", "rest"),
    [(False, "--sample-period", "--pulse-period"), (True, "--pulse-period", "--sample-period")],
)
def test_a_rectangular_log_without_periods_names_the_option(
    tmp_path: Path, with_period: bool, option: str, rest: str
) -> None:
    """A log of amplitude, duration and positions only: design names the option it needs."""
    import numpy as np

    from toolkit.sim import simulate

    log = simulate("paper", "paper", reps=3, seed=1)  # no trajectories: no settling time
    period = np.full(log.num_rows, 0.001) if with_period else None
    log = log.set_column(
        log.column_names.index("sample_period"),
        "sample_period",
        pa.array(period if period is not None else [None] * log.num_rows, type=pa.float64()),
    )
    pq.write_table(log, tmp_path / "log.parquet")
    response = tmp_path / "response.parquet"
    assert (
        runner.invoke(
            app, ["ingest", str(tmp_path / "log.parquet"), "--out", str(response)]
        ).exit_code
        == 0
    )
    out = tmp_path / "c.json"
    result = runner.invoke(
        app, ["design", str(response), "--alpha", "0.8", "--range", "60", "--out", str(out)]
    )
    assert result.exit_code == 2 and option in result.output and not out.exists()
    given = ["--sample-period", "0.001"] if not with_period else ["--pulse-period", "0.1"]
    given.append("--allow-few-repeats")  # three repeats a shape
    result = runner.invoke(
        app, ["design", str(response), "--alpha", "0.8", "--range", "60", "--out", str(out), *given]
    )
    if with_period:  # nothing to check the pulse period against: the summary says so
        assert result.exit_code == 0, result.output
        assert result.output.splitlines()[-2] == (
            "warning: pulse period 0.1 s given and not checked: the response table has no "
            "settling times (the log has no trajectories), so nothing shows the joint at rest "
            "before the next pulse; log the position records (trajectories) to check it"
        )
    else:  # the sample period given, the pulse period is the next thing named
        assert result.exit_code == 2 and rest in result.output


@pytest.mark.parametrize(
    "extra",
    [
        ["design", "--sample-period", "1e-9"],
        ["design", "--sample-period", "1e-9", "--deadzone", "4", "--nodes", "{nodes}"],
        ["plan", "--sample-period", "1e-9"],
    ],
    ids=["design", "design-nodes", "plan"],
)
def test_an_absurd_sample_period_fails_fast_naming_the_limit(
    response_file: Path, tmp_path: Path, extra: list[str]
) -> None:
    """Issue 26: ``design --sample-period 1e-9`` ran past 120 s. The installed command, with a
    timeout only as a safety net: exit 2, one line naming the limit, nothing written."""
    import subprocess
    import sys

    nodes = tmp_path / "nodes.csv"
    nodes.write_text("amplitude,duration,displacement\n-12,0.005,34\n", encoding="utf-8")
    out = tmp_path / "out.json"
    command, *options = (a.format(nodes=nodes) for a in extra)
    toolkit = Path(sys.executable).parent / "toolkit"
    args = [str(toolkit), command, str(response_file), *options, "--out", str(out)]
    result = subprocess.run(args, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr
    assert result.stderr.splitlines() == [
        "error: --sample-period 1e-09 s makes the 0.01 s pulses 1e+07 samples long, beyond the "
        "10000 samples a pulse may last (MAX_PULSE_SAMPLES): give the control sample period in "
        "seconds (the paper's: 0.001)"
    ]
    assert not out.exists()


# ---------------------------------------------------------------------------------------------
# The wrong artefact given to a stage: one line naming it and what to run, exit 2
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def stage_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """An experiments log, a response table, a controller table and a plan, as written."""
    import numpy as np

    from tests.conftest import synthetic_experiments
    from toolkit.certify import plan_validation
    from toolkit.design import design

    folder = tmp_path_factory.mktemp("stages")
    files = {
        "experiments": folder / "experiments.parquet",
        "response": folder / "response.parquet",
        "controller": folder / "controller.json",
        "plan": folder / "plan.parquet",
    }
    log = synthetic_experiments(np.array([-9.0, 9.0]), np.array([0.002]), reps=2)
    pq.write_table(log, files["experiments"])
    response = synthetic_response(seed=6)
    pq.write_table(pa.Table.from_pandas(response, schema=RESPONSE), files["response"])
    table = design(response, alpha=0.5, range=128).table
    table.write(files["controller"])
    plan_validation(table, repeats=3).write(files["plan"])
    return files


RESPONSE_NOT_CONTROLLER = (
    "{response} is a response table (Parquet); {stage} expects a controller table (JSON): "
    "run toolkit design first"
)


@pytest.mark.parametrize(
    ("command", "message"),
    [
        (
            ["export", "{response}", "--uncertified", "--target", "c", "--out", "{tmp}/export"],
            RESPONSE_NOT_CONTROLLER.replace("{stage}", "export"),
        ),
        (
            ["certify", "{response}", "{experiments}", "--out", "{tmp}/certified.json"],
            RESPONSE_NOT_CONTROLLER.replace("{stage}", "certify"),
        ),
        (
            ["plan", "--validate", "{response}", "--out", "{tmp}/plan.parquet"],
            RESPONSE_NOT_CONTROLLER.replace("{stage}", "plan --validate"),
        ),
        (
            ["verify", "{response}", "--runtime", "reference", "--report", "{tmp}/report"],
            RESPONSE_NOT_CONTROLLER.replace("{stage}", "verify"),
        ),
        (
            ["design", "{experiments}", "--out", "{tmp}/controller.json"],
            "{experiments} is an experiments log (Parquet); design expects a response table "
            "(Parquet): run toolkit ingest first",
        ),
        (
            ["design", "{controller}", "--out", "{tmp}/controller.json"],
            "{controller} is a controller table (JSON); design expects a response table "
            "(Parquet): toolkit ingest writes one",
        ),
        (
            ["design", "{plan}", "--out", "{tmp}/controller.json"],
            "{plan} is a plan (Parquet); design expects a response table (Parquet): measure it "
            "(toolkit simulate --plan, or the rig), then run toolkit ingest",
        ),
        (
            ["plan", "{controller}", "--out", "{tmp}/plan.parquet"],
            "{controller} is a controller table (JSON); plan expects a response table (Parquet): "
            "give --validate to plan the validation of a controller table",
        ),
        (
            ["simulate", "--plan", "{controller}", "--out", "{tmp}/experiments.parquet"],
            "{controller} is a controller table (JSON); simulate expects a plan (Parquet): "
            "run toolkit plan --validate first",
        ),
        (
            ["simulate", "--plan", "{response}", "--out", "{tmp}/experiments.parquet"],
            "{response} is a response table (Parquet); simulate expects a plan (Parquet): "
            "run toolkit plan first",
        ),
        (
            ["simulate", "--plan", "{experiments}", "--out", "{tmp}/experiments.parquet"],
            "{experiments} is an experiments log (Parquet); simulate expects a plan (Parquet): "
            "toolkit plan writes one",
        ),
        (
            [
                "export",
                "{experiments}",
                "--uncertified",
                "--target",
                "python",
                "--out",
                "{tmp}/export",
            ],
            "{experiments} is an experiments log (Parquet); export expects a controller table "
            "(JSON): run toolkit ingest, then toolkit design, first",
        ),
    ],
)
def test_the_wrong_artefact_is_one_line_naming_it_and_exit_2(
    stage_files: dict[str, Path], tmp_path: Path, command: list[str], message: str
) -> None:
    names = {k: str(v) for k, v in stage_files.items()}
    before = {k: v.read_bytes() for k, v in stage_files.items()}
    args = [a.format(tmp=tmp_path, **names) for a in command]
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert result.stderr.strip().splitlines() == ["error: " + message.format(**names)]
    assert list(tmp_path.iterdir()) == []
    assert {k: v.read_bytes() for k, v in stage_files.items()} == before


def test_the_wrong_artefact_from_the_installed_command(stage_files: dict[str, Path]) -> None:
    """As a user types it: no traceback (it was a UnicodeDecodeError, exit 1)."""
    import subprocess
    import sys

    toolkit = Path(sys.executable).parent / "toolkit"
    command = [str(toolkit), "export", str(stage_files["response"]), "--target", "c"]
    done = subprocess.run(
        [*command, "--out", str(stage_files["response"].parent / "never")],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr == (
        "error: "
        + RESPONSE_NOT_CONTROLLER.format(response=stage_files["response"], stage="export")
        + "\n"
    )
    assert not (stage_files["response"].parent / "never").exists()


# ---------------------------------------------------------------------------------------------
# An output is never one of the inputs
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("command", "option", "output"),
    [
        (["simulate", "--plan", "{plan}", "--out", "{plan}"], "--out", "{plan}"),
        (["simulate", "--grid", "{plan}", "--out", "{plan}"], "--out", "{plan}"),
        (["ingest", "{experiments}", "--out", "{experiments}"], "--out", "{experiments}"),
        (["ingest", "{folder}", "--out", "{folder}/response.parquet"], "--out", None),
        (["design", "{response}", "--out", "{response}"], "--out", "{response}"),
        (
            ["design", "{response}", "--out", "{tmp}/c.json", "--plot", "{response}"],
            "--plot",
            "{response}",
        ),
        (["plan", "{response}", "--out", "{response}"], "--out", "{response}"),
        (["plan", "{controller}", "--validate", "--out", "{controller}"], "--out", "{controller}"),
        (
            ["certify", "{controller}", "{experiments}", "--out", "{controller}"],
            "--out",
            "{controller}",
        ),
        (
            ["certify", "{controller}", "{experiments}", "--out", "{experiments}"],
            "--out",
            "{experiments}",
        ),
        (["campaign", "{experiments}", "--out", "{experiments}"], "--out", "{experiments}"),
        (
            ["export", "{controller}", "--uncertified", "--target", "c", "--out", "{controller}"],
            "--out",
            "{controller}",
        ),
        (
            [
                "export",
                "{controller}",
                "--uncertified",
                "--target",
                "c",
                "--out",
                "{folder}",
                "--force",
            ],
            None,
            None,
        ),
        (["verify", "{controller}", "--report", "{folder}", "--force"], None, None),
    ],
)
def test_an_output_that_is_an_input_is_refused_and_the_input_untouched(
    stage_files: dict[str, Path],
    tmp_path: Path,
    command: list[str],
    option: str | None,
    output: str | None,
) -> None:
    folder = stage_files["response"].parent
    names = {k: str(v) for k, v in stage_files.items()}
    fill = {"tmp": tmp_path, "folder": folder, **names}
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in folder.iterdir()}
    result = runner.invoke(app, [a.format(**fill) for a in command])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    if output is not None:
        expected = f"error: {option} {output.format(**fill)} is also an input; "
        assert lines[0] == expected + "write the output elsewhere"
    elif command[0] == "ingest":
        assert lines[0] == (
            f"error: --out {folder}/response.parquet is inside the input folder {folder}; "
            "write the output elsewhere"
        )
    else:
        option = "--out" if command[0] == "export" else "--report"
        assert lines[0] == (
            f"error: {option} {folder} contains the input {stage_files['controller']}; write "
            "the output elsewhere"
        )
    after = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in folder.iterdir()}
    assert after == before
    assert list(tmp_path.iterdir()) == []


def test_the_same_file_under_another_name_is_the_same_input(
    stage_files: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    link = tmp_path / "link.parquet"
    link.symlink_to(stage_files["response"])
    monkeypatch.chdir(stage_files["response"].parent)
    result = runner.invoke(app, ["design", "response.parquet", "--out", str(link)])
    assert result.exit_code == 2, result.output
    assert result.stderr.strip() == (
        f"error: --out {link} is also an input; write the output elsewhere"
    )
    assert link.is_symlink() and link.resolve() == stage_files["response"]


# ---------------------------------------------------------------------------------------------
# --version, -h, and an unknown grid
# ---------------------------------------------------------------------------------------------
def test_version_prints_the_installed_version() -> None:
    import subprocess
    import sys

    from toolkit._version import __version__

    result = runner.invoke(app, ["--version"], prog_name="toolkit")
    assert result.exit_code == 0 and result.output == f"toolkit {__version__}\n"
    toolkit = Path(sys.executable).parent / "toolkit"
    for command in ([str(toolkit)], [sys.executable, "-m", "toolkit"]):
        done = subprocess.run([*command, "--version"], capture_output=True, text=True)
        assert done.returncode == 0 and done.stdout == f"toolkit {__version__}\n", done.stderr


@pytest.mark.parametrize("name", [None, *sorted(_commands())])
def test_dash_h_is_help_for_the_root_and_every_command(name: str | None) -> None:
    args = [] if name is None else [name]
    short = runner.invoke(app, [*args, "-h"], env={"COLUMNS": "100"})
    long = runner.invoke(app, [*args, "--help"], env={"COLUMNS": "100"})
    assert short.exit_code == 0 and long.exit_code == 0, short.output
    assert short.output == long.output
    assert short.output.startswith("Usage: ") and "-h, --help" in short.output


def test_an_unknown_grid_is_named_with_the_known_ones(tmp_path: Path) -> None:
    out = tmp_path / "experiments.parquet"
    result = runner.invoke(app, ["simulate", "--grid", "coarse", "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert result.stderr.strip().splitlines() == [
        "error: unknown grid 'coarse' (paper, fine), or a plan file"
    ]
    assert not out.exists()


def test_a_controller_given_as_the_validation_log_is_named(
    response_file: Path, tmp_path: Path
) -> None:
    table = tmp_path / "controller.json"
    assert (
        runner.invoke(
            app, ["design", str(response_file), "--out", str(table), "--range", "60"]
        ).exit_code
        == 0
    )
    out = tmp_path / "certified.json"
    result = runner.invoke(app, ["certify", str(table), str(table), "--out", str(out)])
    assert result.exit_code == 2 and not out.exists()
    assert f"{table} is a controller table (JSON); certify expects" in result.stderr
