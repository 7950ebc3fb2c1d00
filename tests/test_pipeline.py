"""The whole pipeline on the committed sample campaigns, through the command line.

simulate (sample_data/) -> ingest -> plan -> simulate --plan -> ingest (all logs) -> design ->
plan --validate -> simulate --plan -> certify, with the acceptance figures of the design issue:
at alpha 0.5 and range 128 with ``--deadzone auto``, deadzone <= 4 and an out-of-sample
(certified) deadzone <= 5, each held to figures computed in the test (brute force over the smaller
deadzones, Corollary 2.1 by hand, condition (10) from the bounds and from the raw validation log).
``toolkit campaign`` (tests/test_campaign.py) is the loop around these steps.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from tests.conftest import corollary_2_1
from toolkit.cli import app
from toolkit.controller import load_controller, pulse
from toolkit.design import design
from toolkit.errors import InfeasibleDesign
from toolkit.ingest import ingest
from toolkit.plans import read_plan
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
    design_args = ("--alpha", "0.5", "--range", "128")  # --deadzone auto, the default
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


def test_deadzone_auto_is_the_smallest_that_has_a_design(pipeline: dict[str, Path]) -> None:
    """Held to figures computed here: every smaller deadzone fails, Corollary 2.1 by hand, and
    condition (10) recomputed from the certificate's own bounds."""
    doc = json.loads(pipeline["controller.json"].read_text())
    assert doc["alpha"] == 0.5 and doc["range"] == 128
    dz = doc["deadzone"]
    assert dz <= 4  # the acceptance figure
    for smaller in range(dz):  # brute force over the deadzones below the one found
        with pytest.raises(InfeasibleDesign):
            design(pipeline["response.parquet"], alpha=0.5, range=128, deadzone=smaller)
    fixed = design(pipeline["response.parquet"], alpha=0.5, range=128, deadzone=dz)
    assert [n["displacement"] for n in fixed.table.to_dict()["nodes"]] == [
        n["displacement"] for n in doc["nodes"]
    ]
    assert doc["max_pulses"] == corollary_2_1(0.5, dz, 128)
    cert = doc["certificate"]
    for d, lhs, lo, hi in zip(
        cert["displacement"], cert["lhs"], cert["lower"], cert["upper"], strict=True
    ):
        if abs(d) <= dz:
            assert lhs is None
            continue
        assert lhs == pytest.approx(max(hi - d, d - lo) / abs(d), rel=1e-12)
        assert lhs < 0.5 * (1 - 0.1)  # the reserve the table says it kept
    assert cert["objective"]["name"] == "reserve" and cert["objective"]["reserve"] == 0.1


def test_blends_were_measured_and_used(pipeline: dict[str, Path]) -> None:
    response = read_response(pipeline["response.parquet"]).to_frame()
    general = set(response.loc[response["kind"] == "general", "shape_id"])
    rect = read_response(pipeline["response_rect.parquet"]).to_frame()
    assert general and (rect["kind"] == "general").sum() == 0  # the blends came from the plan
    doc = json.loads(pipeline["controller.json"].read_text())
    cited = [e for e in doc["certificate"]["evidence"] if e in general]
    assert cited, "no d is served by a measured blend"
    table = load_controller(pipeline["controller.json"])
    shapes = response.set_index("shape_id")
    for d, e in zip(
        doc["certificate"]["displacement"], doc["certificate"]["evidence"], strict=True
    ):
        if e in general:  # the blend emitted at d is the measured one, sample for sample
            emitted = np.trim_zeros(np.asarray(pulse(table, d), dtype=np.float64), "b")
            np.testing.assert_allclose(emitted, shapes.at[e, "torque"], atol=1e-6)


def test_certified_deadzone_holds_out_of_sample(pipeline: dict[str, Path]) -> None:
    """The fresh certificate recomputed here from the validation log's raw displacements."""
    doc = json.loads(pipeline["certified.json"].read_text())
    assert doc["deadzone"] <= 5
    table = load_controller(pipeline["controller.json"])
    log = pq.read_table(pipeline["validation.parquet"]).to_pandas()
    moved = (log["final_position"] - log["initial_position"]).to_numpy()
    keys = [tuple(np.round(np.trim_zeros(np.asarray(t), "b"), 6)) for t in log["torque"]]
    oos = doc["out_of_sample"]
    broken = []
    for d, lhs in zip(oos["displacement"], oos["lhs"], strict=True):
        if abs(d) <= table.deadzone:
            continue
        key = tuple(np.round(np.trim_zeros(np.asarray(pulse(table, d), np.float64), "b"), 6))
        x = moved[[k == key for k in keys]]
        assert x.size >= 20, d  # every emitted pulse measured twenty times afresh
        mine = max(x.max() - d, d - x.min()) / abs(d)
        assert lhs == pytest.approx(mine, rel=1e-12)
        if mine >= 0.5:
            broken.append(d)
    assert broken == oos["broken"]
    assert all(abs(d) <= doc["deadzone"] for d in broken)


def test_certified_table_emits_the_validated_pulses(pipeline: dict[str, Path]) -> None:
    table = load_controller(pipeline["certified.json"])
    plan = read_plan(pipeline["validation_plan.parquet"])
    assert len(pulse(table, 0)) == 0 and len(pulse(table, table.deadzone)) == 0
    served = {}
    for torque, ds in zip(plan.frame["torque"], plan.metadata["desired"], strict=True):
        for d in ds:
            served[d] = np.asarray(torque, dtype=np.float64)
    design_dz = json.loads(pipeline["controller.json"].read_text())["deadzone"]
    assert sorted(served) == [d for d in range(-128, 129) if abs(d) > design_dz]
    for d, torque in served.items():  # inside a raised deadzone the certified table is silent
        emitted = np.trim_zeros(np.asarray(pulse(table, d), dtype=np.float64), "b")
        np.testing.assert_array_equal(emitted, torque if abs(d) > table.deadzone else [])
