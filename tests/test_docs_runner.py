"""docs/runner.md: its example runner, as written there, measures plans the campaign accepts.

The page's ``my_rig.py`` and its command line are taken from the page itself; its hardware,
``my_drive``, is the bundled rig's plant (toolkit.sim.Plant), one joint kept between pulses as a
real one is. The runner is run by the campaign's CommandRunner and its log checked as a campaign
checks a round's log, then ingested.
"""

from __future__ import annotations

import re
import shlex
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from toolkit.campaign import CommandRunner
from toolkit.certify import plan_validation
from toolkit.controller import load_controller
from toolkit.errors import RunnerError
from toolkit.ingest import ingest, read_experiments
from toolkit.plans import Plan, read_plan
from toolkit.runners import check_runner_log

pytestmark = pytest.mark.slow  # end-to-end runs: make test, not make test-fast

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "runner.md"

#: my_drive on the bundled rig: the joint's state is kept in a file between the runner's runs.
DRIVE = '''
"""The bundled rig's plant as the hardware of docs/runner.md's example."""
import os
import pickle

import numpy as np

from toolkit.sim import Plant, PlantState, encoder_reading, load_rig


RIG = load_rig("paper")
PLANT = Plant(RIG)
STATE = os.environ["MY_DRIVE_STATE"]
if os.path.exists(STATE):
    with open(STATE, "rb") as f:
        state = pickle.load(f)
else:
    state = PlantState.at_rest(RIG, np.array([0]), np.array([0.5]), np.array([1.0]))


def wait_for_rest():
    return int(encoder_reading(RIG, state.theta)[0])


def pulse(samples, sample_period):
    global state
    assert sample_period == RIG.sample_period
    run = PLANT.run_pulses(
        state, np.array([samples]), np.array([len(samples)]), horizon=1.0
    )
    if np.isnan(run.rest_time).any():
        raise RuntimeError("the joint did not come to rest within 1 s")
    state = run.state
    with open(STATE, "wb") as f:
        pickle.dump(state, f)
'''


def _block(language: str, after: str) -> str:
    """The first fenced block of ``language`` on the page after the heading or text ``after``."""
    text = PAGE.read_text(encoding="utf-8")
    rest = text[text.index(after) :]
    match = re.search(rf"```{language}\n(.*?)```", rest, re.DOTALL)
    assert match, f"no {language} block after {after!r} in {PAGE}"
    return match.group(1)


def _command() -> str:
    """The page's --runner command, for the runner saved in ``folder``."""
    line = _block("sh", "## The command line")
    found = re.search(r"--runner '([^']*)'", line)
    assert found, line
    return found.group(1)


@pytest.fixture
def runner(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> CommandRunner:
    """The page's runner and command line, with my_drive on the bundled rig, run in tmp_path."""
    (tmp_path / "my_rig.py").write_text(_block("python", "## An example"), encoding="utf-8")
    (tmp_path / "my_drive.py").write_text(DRIVE, encoding="utf-8")
    monkeypatch.chdir(tmp_path)  # the command runs where toolkit campaign was started
    monkeypatch.setenv("MY_DRIVE_STATE", str(tmp_path / "joint.pickle"))
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    command = _command()
    assert command.startswith("python my_rig.py ")
    return CommandRunner(command.replace("python", shlex.quote(sys.executable), 1))


def _plan(tmp_path: Path) -> Path:
    """Five interpolated pulses of the sample table's validation (torque lists, amplitudes such as
    19.263158798217773 N·m) and two rectangular ones (amplitude, duration), two repeats each."""
    table = load_controller(ROOT / "sample_data" / "paper_table2.json")
    validation = plan_validation(table, repeats=2)
    general = validation.frame.iloc[[0, 40, 100, 160, 200]]
    rect = pd.DataFrame(
        {
            "amplitude": [12.0, -12.0],
            "duration": [0.003, 0.003],
            "torque": [None, None],
            "sample_period": [table.sample_period] * 2,
            "repeats": [2, 2],
        }
    )
    frame = pd.concat([general, rect], ignore_index=True)
    path = tmp_path / "round03_validate_plan.parquet"
    Plan(frame, validation.metadata).write(path)
    return path


def test_the_example_runner_measures_a_plan_the_campaign_accepts(runner, tmp_path: Path) -> None:
    plan = _plan(tmp_path)
    log = tmp_path / "round03_validate_runner.parquet"  # the name a campaign gives it
    runner(plan, log, 3)
    assert check_runner_log(runner.name, 3, read_plan(plan), log, None) == 14
    exp = read_experiments(log)
    ids = exp.table.column("experiment_id").to_pylist()
    assert ids[:2] == ["round3-00000-000", "round3-00000-001"] and len(set(ids)) == 14
    # the interpolated amplitudes reach the log exactly, a rectangular pulse as its samples
    frame = read_plan(plan).frame
    want = [list(t) for t in frame["torque"][:5]] + [[12.0] * 3, [-12.0] * 3]
    assert exp.table.column("torque").to_pylist()[::2] == want
    assert want[0][0] == 19.263158798217773
    # the joint moved as a joint does: ±12 N·m for 3 ms break it away, in opposite directions
    up, down = exp.displacement[10:12], exp.displacement[12:14]
    assert (up != 0).all() and (np.sign(up) == -np.sign(down)).all()
    # the joint was kept between pulses: each experiment starts where the previous one ended
    initial = exp.table.column("initial_position").to_numpy()
    final = exp.table.column("final_position").to_numpy()
    assert (initial[1:] == final[:-1]).all()
    response = ingest(log)
    assert response.table["n"].sum() == 14


def test_a_second_round_continues_the_joint_and_its_ids_stay_unique(runner, tmp_path) -> None:
    """Rounds are logged by separate runs of the runner: the ids carry the round, so the logs of
    two rounds are read together (the campaign reads every round's log as its evidence)."""
    plan = _plan(tmp_path)
    runner(plan, tmp_path / "a.parquet", 3)
    runner(plan, tmp_path / "b.parquet", 4)
    both = read_experiments([tmp_path / "a.parquet", tmp_path / "b.parquet"])
    assert both.table.num_rows == 28
    a, b = (read_experiments(tmp_path / n).table for n in ("a.parquet", "b.parquet"))
    assert b.column("initial_position")[0] == a.column("final_position")[-1]


def test_a_drive_fault_stops_the_round_with_the_runners_last_line(runner, tmp_path) -> None:
    """The page: an exception ends the script non-zero, and the round is named with it."""
    plan = _plan(tmp_path)
    (tmp_path / "my_drive.py").write_text(
        DRIVE.replace("    global state\n", "    raise RuntimeError('amplifier fault F3')\n"),
        encoding="utf-8",
    )
    with pytest.raises(
        RunnerError, match=r"round 5: exit code 1 measuring .*\(RuntimeError: amplifier fault F3\)"
    ):
        runner(plan, tmp_path / "log.parquet", 5)
