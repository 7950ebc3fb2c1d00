"""Tests of toolkit.verify.compare: controllers side by side on the same episodes."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from toolkit.certify import certify, plan_validation
from toolkit.controller import ControllerTable, load_controller
from toolkit.errors import UsageError
from toolkit.sim import load_rig, read_plan, simulate_campaign
from toolkit.verify import verify
from toolkit.verify.compare import COLUMNS, compare

ROOT = Path(__file__).resolve().parent.parent
TABLE2 = ROOT / "sample_data" / "paper_table2.json"
TOOLKIT = [sys.executable, "-m", "toolkit"]


def _faster(table: ControllerTable) -> ControllerTable:
    """Table 2 with 20 ms between pulses and a deadzone of 6: another table, same nodes."""
    doc = copy.deepcopy(table.to_dict())
    doc["pulse_period"] = 0.02
    doc["deadzone"] = 6
    doc["max_pulses"] = 5
    return ControllerTable(doc)


@pytest.mark.slow
def test_rows_are_each_tables_own_verification_on_the_same_episodes() -> None:
    paper = load_controller(TABLE2)
    other = _faster(paper)
    c = compare(
        {"faster": other, "table 2": paper}, episodes=12, seed=3, targets=60, baselines="pid"
    )
    assert [r["controller"] for r in c.rows] == ["faster", "table 2", "PID"]
    for row, table in zip(c.rows, (other, paper), strict=False):
        v = verify(table, runtimes="reference", episodes=12, seed=3, targets=60, pid=False)
        f = v.runs["reference"].figures
        final = np.abs(v.runs["reference"].final_errors)
        assert row["nodes"] == len(table.displacements) == 11
        assert row["deadzone_design"] == table.deadzone and row["deadzone_certified"] is None
        assert (row["max_pulses"], row["pulse_period"]) == (table.max_pulses, table.pulse_period)
        assert row["pulses_mean"] == pytest.approx(f["pulses"]["mean"])
        assert row["pulses_max"] == f["pulses"]["max"]
        assert (row["final_mean"], row["final_max"]) == (pytest.approx(final.mean()), final.max())
        assert row["within"] == pytest.approx(np.mean(final <= 4))
        assert row["time_max"] == pytest.approx(f["pulses"]["max"] * table.pulse_period)
    # the PID once, with the first table's budget, on the same episodes
    v = verify(other, runtimes="reference", episodes=12, seed=3, targets=60)
    assert c.settings["pid_duration"] == pytest.approx(other.max_pulses * other.pulse_period)
    pid = c.rows[-1]
    assert pid["nodes"] is None and pid["pulses_mean"] is None
    assert pid["final_max"] == np.abs(v.pid.final_errors).max()
    assert pid["within"] == pytest.approx(np.mean(np.abs(v.pid.final_errors) <= 4))
    text = c.to_markdown()
    lines = text.splitlines()
    assert lines[0].count("|") == len(COLUMNS) + 1 and "within ±4" in lines[0]
    assert [line.split("|")[1].strip() for line in lines[2:5]] == ["faster", "table 2", "PID"]
    assert all(line.count("|") == len(COLUMNS) + 1 for line in lines[:5])
    assert "12 episodes on rig paper (seed 3, targets within ±60 counts)" in text
    assert json.loads(c.to_json())["rows"][0]["controller"] == "faster"


def test_certified_tables_show_both_deadzones(tmp_path: Path) -> None:
    """A certified table's row has its design deadzone and the one certification kept."""
    table = load_controller(TABLE2)
    plan_validation(table, repeats=2).write(tmp_path / "plan.parquet")
    log = simulate_campaign(load_rig("paper"), read_plan(tmp_path / "plan.parquet"), reps=2, seed=5)
    certified = certify(table, log, max_deadzone=60).table
    oos = certified.to_dict()["out_of_sample"]
    c = compare([TABLE2, certified], episodes=5, baselines="none")
    assert [r["controller"] for r in c.rows] == ["paper_table2", "table 2"]
    assert c.rows[1]["deadzone_design"] == oos["design_deadzone"] == 4
    assert c.rows[1]["deadzone_certified"] == oos["deadzone"] == certified.deadzone
    assert c.settings["pid_duration"] is None and "PID" not in c.to_markdown()
    with pytest.raises(UsageError, match="at least one"):
        compare({})


def test_cli(tmp_path: Path) -> None:
    args = [*TOOLKIT, "compare", str(TABLE2), str(TABLE2), "--episodes", "5", "--baseline", "none"]
    run = subprocess.run([*args, "--names", "a,b", "--json"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert [r["controller"] for r in json.loads(run.stdout)["rows"]] == ["a", "b"]
    run = subprocess.run([*args, "--names", "a"], capture_output=True, text=True)
    assert run.returncode == 2
    assert run.stderr.strip() == "error: --names gives 1 distinct names for 2 controllers"
