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
        (["--range", "100000"], "range"),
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
