"""The whole pipeline on the committed sample campaigns, through the command line.

simulate (sample_data/) -> ingest -> plan -> simulate --plan -> ingest (all logs) -> design ->
plan --validate -> simulate --plan -> certify, with the acceptance figures of the design issue:
at alpha 0.5 and range 128, deadzone <= 4, max_pulses <= 6, within the reserve objective's node
budget, and an out-of-sample (certified) deadzone <= 5. ``toolkit campaign``
(tests/test_campaign.py) is the loop around these steps.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from toolkit.cli import app
from toolkit.controller import load_controller, pulse
from toolkit.ingest import ingest
from toolkit.response import read_response

SAMPLE = Path(__file__).resolve().parent.parent / "sample_data"
runner = CliRunner()


def _run(*args: str) -> str:
    result = runner.invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output + (result.stderr or "")
    return result.output


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("pipeline")
    paper, fine = SAMPLE / "paper_campaign.parquet", SAMPLE / "fine_campaign.parquet"
    files = {name: out / name for name in (
        "response_rect.parquet", "blend_plan.parquet", "blends.parquet", "response.parquet",
        "controller.json", "validation_plan.parquet", "validation.parquet", "certified.json",
    )}  # fmt: skip
    _run("ingest", paper, fine, "--out", files["response_rect.parquet"])
    design_args = ("--alpha", "0.5", "--range", "128", "--deadzone", "4")
    _run("plan", files["response_rect.parquet"], *design_args, "--out", files["blend_plan.parquet"])
    _run("simulate", "--plan", files["blend_plan.parquet"], "--seed", "3", "--trajectories",
         "--out", files["blends.parquet"])  # fmt: skip
    _run("ingest", paper, fine, files["blends.parquet"], "--out", files["response.parquet"])
    _run("design", files["response.parquet"], *design_args, "--out", files["controller.json"])
    _run("plan", files["controller.json"], "--validate", "--out", files["validation_plan.parquet"])
    _run("simulate", "--plan", files["validation_plan.parquet"], "--seed", "4",
         "--out", files["validation.parquet"])  # fmt: skip
    _run("certify", files["controller.json"], files["validation.parquet"],
         "--out", files["certified.json"])  # fmt: skip
    return files


def test_sample_campaigns_are_the_paper_grid_and_the_fine_grid() -> None:
    paper = ingest(SAMPLE / "paper_campaign.parquet", fit=False).to_frame()
    assert len(paper) == 451 and (paper["n"] == 10).all()
    fine = ingest(SAMPLE / "fine_campaign.parquet", fit=False).to_frame()
    assert len(fine) == 136 and (fine["n"] == 10).all()


def test_design_meets_the_paper_figures(pipeline: dict[str, Path]) -> None:
    doc = json.loads(pipeline["controller.json"].read_text())
    assert doc["alpha"] == 0.5 and doc["range"] == 128
    assert doc["deadzone"] <= 4
    assert doc["max_pulses"] <= 6
    assert len(doc["nodes"]) <= doc["certificate"]["objective"]["max_nodes"] == 32
    lhs = [v for v in doc["certificate"]["lhs"] if v is not None]
    assert len(lhs) == 2 * (128 - doc["deadzone"]) and max(lhs) < 0.5


def test_blends_were_measured_and_used(pipeline: dict[str, Path]) -> None:
    response = read_response(pipeline["response.parquet"]).to_frame()
    assert (response["kind"] == "general").sum() > 0
    rect = read_response(pipeline["response_rect.parquet"]).to_frame()
    assert (rect["kind"] == "general").sum() == 0


def test_certified_deadzone_holds_out_of_sample(pipeline: dict[str, Path]) -> None:
    doc = json.loads(pipeline["certified.json"].read_text())
    assert doc["deadzone"] <= 5
    oos = doc["out_of_sample"]
    fresh = [
        v for d, v in zip(oos["displacement"], oos["lhs"], strict=True) if abs(d) > doc["deadzone"]
    ]
    assert fresh and max(fresh) < doc["alpha"]


def test_certified_table_emits_the_validated_pulses(pipeline: dict[str, Path]) -> None:
    table = load_controller(pipeline["certified.json"])
    assert len(pulse(table, 0)) == 0
    assert len(pulse(table, table.deadzone + 1)) > 0
    assert len(pulse(table, -table.range)) > 0
