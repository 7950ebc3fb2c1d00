"""The peer controllers beside the table (toolkit.verify.peers) in verify and compare."""

from __future__ import annotations

import json
import re
import subprocess

import numpy as np
import pytest

from tests.test_verify_compare import TABLE2, TOOLKIT, _faster
from toolkit.controller import load_controller
from toolkit.errors import UsageError
from toolkit.verify import BASELINES, parse_baselines, verify
from toolkit.verify.compare import LIKE_FOR_LIKE, compare
from toolkit.verify.peers import controller_figures


def test_baselines_are_named_all_none_or_in_a_list() -> None:
    assert parse_baselines("all") == BASELINES == ("pid", "pwc", "papwc", "impulse")
    assert parse_baselines("none") == ()
    assert parse_baselines("impulse, pid") == ("pid", "impulse")  # in BASELINES' order
    with pytest.raises(UsageError, match="unknown baseline 'lqr'; choose from pid, pwc"):
        parse_baselines("pid,lqr")


def test_controller_figures_from_error_sequences() -> None:
    errors = [(40, 6, -1), (30, -9, 8, -7, 9, -8), (12, 2)]
    final = np.array([-1, -8, 2])
    settle = np.array([0.04, np.nan, 0.02])
    f = controller_figures(errors, final, settle, np.array([2, 5, 1]), deadzone=2)
    assert f["episodes"] == 3 and f["success_rate"] == pytest.approx(2 / 3)
    assert f["final_error"] == {"median": 2.0, "p95": 8.0, "max": 8.0}
    assert f["pulses"] == {"median": 1.0, "p95": 2.0, "max": 2.0}  # the settled ones
    assert f["time_to_settle"]["max"] == 0.04
    assert f["limit_cycles"] == 1 and f["overshoots"] == 1
    pid = controller_figures(None, final, settle, None, deadzone=2)
    assert pid["pulses"] is None and pid["limit_cycles"] is None and pid["overshoots"] is None


@pytest.fixture(scope="module")
def table():
    return _faster(load_controller(TABLE2))  # 20 ms between pulses: short episodes


@pytest.mark.slow
def test_compare_puts_every_peer_beside_the_table_on_the_same_episodes(table) -> None:
    c = compare({"table 2": table}, episodes=20, seed=3, targets=60)  # all baselines
    names = [r["controller"] for r in c.rows]
    assert names == ["table 2", "PID", "PWC", "PAPWC", "PID+impulse"]
    assert c.settings["peers"] == ["pwc", "papwc", "impulse"]
    # the same episodes give the same figures: PWC's row is verify's own PWC
    v = verify(table, runtimes="reference", episodes=20, seed=3, targets=60, pid=False, peers="pwc")
    f, row = v.peers["pwc"].figures, c.rows[2]
    assert row["success"] == f["success_rate"] and row["final_max"] == f["final_error"]["max"]
    assert row["limit_cycles"] == f["limit_cycles"] and row["overshoots"] == f["overshoots"]
    assert row["pulses_median"] == f["pulses"]["median"]
    assert v.peers["pwc"].duration == pytest.approx(table.max_pulses * table.pulse_period)
    assert all(r["success"] is not None and r["final_median"] is not None for r in c.rows)
    own = v.runs["reference"].figures
    assert c.rows[0]["success"] == own["success_rate"]
    text = c.to_markdown()
    assert "| controller | success | final \\|e\\|: median |" in text
    second = text.split("\n\n")[2].splitlines()
    assert len(second) == 2 + len(names)
    cells = [re.split(r"(?<!\\)\|", line) for line in second]  # an escaped \| is no border
    assert all(len(c) == len(LIKE_FOR_LIKE) + 2 for c in cells)
    d = v.to_dict()["peers"]
    assert set(d) == {"pwc"} and len(d["pwc"]["search"]["candidates"]) == 28
    assert "  pwc       " in v.summary() and "limit cycles" in v.summary()


@pytest.mark.slow
def test_cli_baseline_option(table, tmp_path) -> None:
    args = [*TOOLKIT, "compare", str(TABLE2), "--episodes", "4", "--targets", "30", "--json"]
    done = subprocess.run([*args, "--baseline", "pwc"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    rows = json.loads(done.stdout)["rows"]
    assert [r["controller"] for r in rows] == ["paper_table2", "PWC"]
    bad = subprocess.run([*args, "--baseline", "lqr"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.startswith("error: unknown baseline 'lqr'")
    verify_args = [*TOOLKIT, "verify", str(TABLE2), "--runtime", "reference", "--episodes", "4"]
    done = subprocess.run([*verify_args, "--baseline", "papwc"], capture_output=True, text=True)
    assert done.returncode in (0, 1), done.stderr
    assert "  pid       " not in done.stdout and "  papwc     " in done.stdout
