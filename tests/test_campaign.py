"""The campaign loop end to end on the bundled rig, its resumption and its runners' failures."""

from __future__ import annotations

import contextlib
import json
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from toolkit.campaign import (
    MANIFEST,
    CommandRunner,
    RigRunner,
    campaign,
    identification_plan,
)
from toolkit.certify import certify
from toolkit.controller import load_controller
from toolkit.errors import DataError, InfeasibleDesign, RunnerError, UsageError
from toolkit.io import file_sha256

pytestmark = pytest.mark.slow  # end-to-end runs: make test, not make test-fast

SAMPLE = Path(__file__).resolve().parent.parent / "sample_data"
LOGS = [SAMPLE / "paper_campaign.parquet", SAMPLE / "fine_campaign.parquet"]
TOOLKIT = [sys.executable, "-m", "toolkit"]
SIMULATE = (
    " ".join([*map(shlex.quote, TOOLKIT), "simulate --rig paper --plan {plan} --seed 1{round}"])
    + " --trajectories --out {out}"
)


class Counting:
    """The bundled rig, counting the rounds it measured."""

    def __init__(self, fail_at: int | None = None) -> None:
        self.rig = RigRunner("paper", 1)
        self.name = self.rig.name
        self.calls: list[int] = []
        self.fail_at = fail_at

    def __call__(self, plan: Path, out: Path, round: int) -> None:
        self.calls.append(round)
        if round == self.fail_at:
            raise RunnerError(f"{self.name}, round {round}: the joint stopped")
        self.rig(plan, out, round)


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    folder = tmp_path_factory.mktemp("campaign") / "paper"
    lines: list[str] = []
    result = campaign(LOGS, alpha=0.5, range=128, out=folder, progress=lines.append)
    return result, folder, lines


def test_the_loop_converges_on_the_paper_rig(done) -> None:
    result, folder, lines = done
    assert result.converged
    last = result.rounds[-1]
    assert last.kind == "validate" and last.certified_deadzone == last.design_deadzone
    assert result.certified.deadzone == last.design_deadzone <= 4
    table = load_controller(folder / "certified.json")
    assert table.deadzone == result.certified.deadzone
    # the final table's certificate holds on the campaign's fresh data, recomputed here: every
    # validation log, the pulses it lacks bracketed (toolkit.brackets)
    logs = [folder / r.log for r in result.rounds if r.kind == "validate"]
    again = certify(folder / last.controller, logs, bracket=True)
    assert again.deadzone == table.deadzone and again.worst < 0.5
    assert table.out_of_sample["bracketed"] == again.table.out_of_sample["bracketed"]
    assert result.rounds[0].kind == "blends"
    assert len(lines) == len(result.rounds)
    assert lines[-1].startswith(f"round {last.index} validate: ")
    assert result.experiments == sum(
        pq.read_metadata(folder / r.log).num_rows for r in result.rounds
    )
    manifest = json.loads((folder / MANIFEST).read_text())
    assert [r["log"] for r in manifest["rounds"]] == [r.log for r in result.rounds]
    assert manifest["summary"]["certified_deadzone"] == table.deadzone


def test_a_finished_campaign_resumes_without_measuring(done, tmp_path) -> None:
    result, folder, _ = done
    runner = Counting()
    again = campaign(LOGS, alpha=0.5, range=128, out=folder, runner=runner)
    assert runner.calls == []
    assert again.certified.deadzone == result.certified.deadzone
    assert again.experiments == result.experiments


def test_an_interrupted_campaign_keeps_its_rounds_and_resumes(tmp_path) -> None:
    folder = tmp_path / "c"
    broken = Counting(fail_at=1)
    with pytest.raises(RunnerError, match="round 1: the joint stopped"):
        campaign(LOGS, alpha=0.5, range=128, out=folder, runner=broken)
    kept = folder / "round00_blends.parquet"
    before = kept.read_bytes()
    assert not (folder / "certified.json").exists()
    assert not list(folder.glob(".*.part"))
    runner = Counting()
    result = campaign(LOGS, alpha=0.5, range=128, out=folder, runner=runner)
    assert runner.calls[0] == 1  # round 0 was not measured again
    assert kept.read_bytes() == before
    assert result.converged


#: The bundled rig as a command line, with RigRunner("paper", 1)'s seeds; a motor fault while the
#: file $RIG_FAULT exists.
FIXABLE = """
import os, sys
from toolkit.io import write_parquet
from toolkit.sim import simulate
plan, out, index = sys.argv[1:]
if os.path.exists(os.environ["RIG_FAULT"]):
    sys.exit("motor fault F3")
write_parquet(simulate("paper", plan, seed=1000 + int(index), trajectories=True), out)
"""


def test_a_campaign_failed_in_round_0_resumes_there_with_the_same_bytes(
    done, tmp_path, monkeypatch
) -> None:
    """The runner fails in the first round (exit 1): the folder is the campaign's all the same
    (its campaign.json is written before the first round), and once the rig is fixed the same
    runner resumes at round 0 and ends with the files of the campaign that never failed (the
    same seeds, measured in-process by the rig: only the runner's name differs)."""
    _, uninterrupted, _ = done
    script, fault, out = tmp_path / "rig.py", tmp_path / "fault", tmp_path / "c"
    script.write_text(FIXABLE)
    fault.touch()
    monkeypatch.setenv("RIG_FAULT", str(fault))
    runner = CommandRunner(
        f"{shlex.quote(sys.executable)} {shlex.quote(str(script))} {{plan}} {{out}} {{round}}"
    )
    with pytest.raises(RunnerError, match=r"round 0: exit code 1 measuring .*\(motor fault F3\)"):
        campaign(LOGS, alpha=0.5, range=128, out=out, runner=runner)
    assert json.loads((out / MANIFEST).read_text())["rounds"] == []
    fault.unlink()
    result = campaign(LOGS, alpha=0.5, range=128, out=out, runner=runner)
    assert result.converged
    names = sorted(p.name for p in uninterrupted.iterdir())
    assert sorted(p.name for p in out.iterdir()) == names
    for name in names:
        if name != MANIFEST:
            assert (out / name).read_bytes() == (uninterrupted / name).read_bytes(), name
    mine, theirs = (json.loads((f / MANIFEST).read_text()) for f in (out, uninterrupted))
    assert mine["settings"].pop("runner") == runner.name
    theirs["settings"].pop("runner")
    assert mine == theirs


def test_a_folder_of_another_campaign_is_refused(done) -> None:
    _, folder, _ = done
    with pytest.raises(UsageError, match="other settings"):
        campaign(LOGS, alpha=0.8, range=128, out=folder)


def test_no_certificate_within_the_budget_writes_no_table(tmp_path) -> None:
    with pytest.raises(InfeasibleDesign, match="no certificate held"):
        campaign(LOGS, alpha=0.5, range=128, out=tmp_path / "c", budget=1500)
    assert not (tmp_path / "c" / "certified.json").exists()
    with pytest.raises(UsageError, match="does not cover the identification plan"):
        campaign([], alpha=0.5, range=128, out=tmp_path / "d", budget=100)
    with pytest.raises(UsageError, match=r"identification plan \(4510\)"):
        campaign([], alpha=0.5, range=128, out=tmp_path / "e", budget=1000, strategy="grid")


def test_progress_lines_give_the_rig_time_once_a_pulse_period_is_known(done) -> None:
    result, _, lines = done
    seconds = result.experiment_seconds
    assert seconds == result.certified.table.pulse_period
    assert result.rig_seconds == pytest.approx(seconds * result.experiments)
    assert "of rig time" not in lines[0]  # the blends: no design yet, no pulse period
    assert all("of rig time" in line for line in lines[1:])
    assert "of rig time at" in result.summary()


def test_the_grid_strategy_validates_every_emitted_pulse_each_round(tmp_path) -> None:
    """The loop as it was: a validation round measures every pulse the design emits, 20 times,
    and certifies on that round's log alone."""
    result = campaign(LOGS, alpha=0.5, range=128, out=tmp_path / "g", strategy="grid")
    first = next(r for r in result.rounds if r.kind == "validate")
    table = load_controller(tmp_path / "g" / first.controller)
    emitted = {
        tuple(table.pulse(d).tolist())
        for d in range(-table.range, table.range + 1)
        if abs(d) > table.deadzone
    }
    assert first.experiments == 20 * len(emitted)
    assert "bracketed" not in result.certified.table.out_of_sample
    assert json.loads((tmp_path / "g" / MANIFEST).read_text())["settings"]["strategy"] == "grid"
    with pytest.raises(UsageError, match="other settings"):  # resumed only as grid
        campaign(LOGS, alpha=0.5, range=128, out=tmp_path / "g")


def test_the_identification_plan_is_the_paper_grid() -> None:
    plan = identification_plan()
    assert len(plan) == 451 and int(plan.frame["repeats"].sum()) == 4510
    assert plan.frame["amplitude"].min() == -20 and plan.frame["duration"].max() == 0.01


# ---------------------------------------------------------------------------------------------
# Runners: a command line, and what it may do wrong
# ---------------------------------------------------------------------------------------------
def test_a_command_runner_measures_like_the_rig(tmp_path) -> None:
    """The toolkit's own simulate command as the rig's logger, through the CLI."""
    out = tmp_path / "c"
    cmd = [*TOOLKIT, "campaign", *map(str, LOGS), "--out", str(out), "--json"]
    cmd += ["--experiment-seconds", "0.25"]
    done = subprocess.run([*cmd, "--runner", SIMULATE], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["converged"] and summary["certified_deadzone"] <= 4
    assert summary["rounds"][0]["kind"] == "blends"
    assert load_controller(out / "certified.json").deadzone == summary["certified_deadzone"]
    # rig time: 0.25 s an experiment, per round and in total, also in the manifest
    assert summary["experiment_seconds"] == 0.25
    assert summary["rig_seconds"] == pytest.approx(0.25 * summary["experiments"])
    assert [r["rig_seconds"] for r in summary["rounds"]] == pytest.approx(
        [0.25 * r["experiments"] for r in summary["rounds"]]
    )
    manifest = json.loads((out / MANIFEST).read_text())["summary"]
    assert manifest["rig_seconds"] == summary["rig_seconds"]
    # the certificate again from the command line: every validation log, bracketed
    logs = [str(out / r["log"]) for r in summary["rounds"] if r["kind"] == "validate"]
    controller = next(r["controller"] for r in reversed(summary["rounds"]) if r["controller"])
    again = tmp_path / "again.json"
    args = ["certify", str(out / controller), *logs, "--bracket", "--out", str(again)]
    cert = subprocess.run([*TOOLKIT, *args], capture_output=True, text=True)
    assert cert.returncode == 0, cert.stderr
    assert json.loads(again.read_text()) == json.loads((out / "certified.json").read_text())


def _bad(script: str, tmp_path: Path) -> tuple[subprocess.CompletedProcess, Path]:
    runner = tmp_path / "runner.py"
    runner.write_text(script)
    out = tmp_path / "c"
    cmd = [*TOOLKIT, "campaign", *map(str, LOGS), "--out", str(out)]
    line = f"{shlex.quote(sys.executable)} {shlex.quote(str(runner))} {{plan}} {{out}}"
    return subprocess.run([*cmd, "--runner", line], capture_output=True, text=True), out


@pytest.mark.parametrize(
    ("script", "message"),
    [
        ("import sys; sys.exit('motor fault')", "exit code 1 measuring .* \\(motor fault\\)"),
        ("pass", "wrote no experiments file .*/c/round00_blends_runner\\.parquet$"),
        (
            "import sys; open(sys.argv[2], 'w').write('not parquet')",
            "runner .*, round 0: .*/c/round00_blends_runner\\.parquet",
        ),
        (
            "import sys, toolkit.sim as s, pyarrow.parquet as q\n"
            "q.write_table(s.simulate('paper', 'paper', reps=1), sys.argv[2])",
            "pulse shapes the plan does not ask for",
        ),
        (
            "import sys, toolkit.sim as s, pyarrow.parquet as q\n"
            "t = s.simulate('paper', sys.argv[1], reps=1)\n"
            "q.write_table(t.slice(0, t.num_rows - 1), sys.argv[2])",
            "has 4 of the 5 experiments the plan asks for",  # blends: a first stage, 5 repeats
        ),
    ],
    ids=["fails", "writes-nothing", "malformed", "wrong-shapes", "short"],
)
def test_a_bad_runner_is_named_with_its_round(tmp_path, script, message) -> None:
    done, out = _bad(script, tmp_path)
    assert done.returncode == 2, done.stderr
    errors = [line for line in done.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "Traceback" not in done.stderr
    assert "runner '" in errors[0] and "round 0" in errors[0]
    assert re.search(message, errors[0]), errors[0]
    assert ".part" not in done.stderr  # the files named are the ones the runner was given
    assert not (out / "certified.json").exists()
    assert not (out / "round00_blends.parquet").exists()
    assert not list(out.glob(".*.part"))
    assert (out / MANIFEST).exists()  # the folder is the campaign's: it resumes at round 0


def test_a_runner_without_placeholders_is_refused() -> None:
    with pytest.raises(UsageError, match=r"\{out\} or \{out_csv\}"):
        CommandRunner("my_rig --plan {plan}")
    with pytest.raises(UsageError, match=r"\{plan\} or \{plan_json\}"):
        CommandRunner("my_rig --log {out_csv}")
    with pytest.raises(UsageError, match="only"):
        CommandRunner("my_rig {plan} {out} {when}")


RUNNER_CSV = """
import csv, json, sys
import toolkit.sim as s
plan_json, plan, out_csv = sys.argv[1:]
shapes = json.load(open(plan_json))["shapes"]
table = s.simulate("paper", plan, reps=1, seed=3)
assert table.num_rows == sum(x["repeats"] for x in shapes)
with open(out_csv, "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["experiment_id", "amplitude", "duration", "torque", "sample_period",
                "initial_position", "final_position"])
    for row in table.to_pylist():
        torque = "" if row["torque"] is None else " ".join(repr(v) for v in row["torque"])
        w.writerow([row["experiment_id"], row["amplitude"] or "", row["duration"] or "", torque,
                    row["sample_period"], row["initial_position"], row["final_position"]])
"""


def test_a_runner_gets_the_plan_as_json_and_may_write_csv(tmp_path) -> None:
    """{plan_json} and {out_csv}: what a runner without pyarrow (the ROS 1 runner) needs. The
    CSV is read as ingest reads it and becomes the round's Parquet log, the same experiments."""
    from toolkit.ingest import read_experiments
    from toolkit.plans import Plan, plan_frame

    script = tmp_path / "rig.py"
    script.write_text(RUNNER_CSV)
    plan = Plan(plan_frame([[9.0, 9.0], [-12.0] * 3], 0.001, 2), {"kind": "test"})
    plan_path, out = tmp_path / "plan.parquet", tmp_path / "log.parquet"
    plan.write(plan_path)
    runner = CommandRunner(
        f"{shlex.quote(sys.executable)} {script} {{plan_json}} {{plan}} {{out_csv}}"
    )
    runner(plan_path, out, 0)
    got = read_experiments(out)
    assert got.table.num_rows == 4
    assert got.table.column("torque").to_pylist() == [[9.0, 9.0]] * 2 + [[-12.0] * 3] * 2
    assert (tmp_path / "plan.json").exists()
    assert (tmp_path / "log.csv").exists()  # left for a campaign to remove once it checked it
    silent = CommandRunner(f"{shlex.quote(sys.executable)} -c pass {{plan_json}} {{out_csv}}")
    with pytest.raises(RunnerError, match=r"round 0: it wrote no .*log2\.csv"):
        silent(plan_path, tmp_path / "log2.parquet", 0)


def test_a_short_log_is_refused_by_the_library(tmp_path) -> None:
    def short(plan: Path, out: Path, round: int) -> None:
        from toolkit.sim import simulate

        table = simulate("paper", plan, seed=round)
        pq.write_table(table.slice(0, table.num_rows // 2), out)

    with pytest.raises(RunnerError, match="round 0"):
        campaign(LOGS, alpha=0.5, range=128, out=tmp_path / "c", runner=short)
    assert not (tmp_path / "c" / "round00_blends.parquet").exists()


def test_a_rig_that_cannot_reach_the_range_gets_exit_1_and_no_table(tmp_path) -> None:
    out = tmp_path / "c"
    cmd = [*TOOLKIT, "campaign", *map(str, LOGS), "--out", str(out), "--range", "400"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 1, done.stderr
    errors = [line for line in done.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "beyond what any measured pulse reaches" in errors[0]
    assert "a range of at most" in errors[0]
    assert not (out / "certified.json").exists()


def test_the_same_campaign_gives_the_same_bytes(done, tmp_path) -> None:
    _, folder, _ = done
    again = tmp_path / "again"
    campaign(LOGS, alpha=0.5, range=128, out=again)
    names = sorted(p.name for p in folder.iterdir())
    assert names == sorted(p.name for p in again.iterdir())
    for name in names:
        assert (folder / name).read_bytes() == (again / name).read_bytes(), name


def test_logs_under_the_rigs_own_names_are_read_through_a_mapping(done, tmp_path) -> None:
    """The same campaign from logs whose columns the rig named: the same certified table."""
    _, folder, _ = done
    names = {"experiment_id": "run", "final_position": "enc_end", "initial_position": "enc_start"}
    renamed = []
    for log in LOGS:
        table = pq.read_table(log)
        table = table.rename_columns([names.get(n, n) for n in table.column_names])
        pq.write_table(table, tmp_path / log.name)
        renamed.append(tmp_path / log.name)
    with pytest.raises(DataError, match="experiment_id"):
        campaign(renamed, alpha=0.5, range=128, out=tmp_path / "unmapped")
    result = campaign(renamed, mapping=names, alpha=0.5, range=128, out=tmp_path / "c")
    assert (tmp_path / "c" / "given00_paper_campaign.parquet").exists()
    mapped, plain = (
        json.loads((f / "certified.json").read_text()) for f in (tmp_path / "c", folder)
    )
    for doc in (mapped, plain):  # the provenance names the files read: given00_... against ...
        del doc["provenance"]
    assert mapped == plain
    assert result.given == 5870


def test_a_campaign_that_hashed_its_logs_by_their_bytes_resumes(done, tmp_path) -> None:
    """A folder whose manifest named the logs by the SHA-256 of their bytes (before content
    hashes) resumes with its measured rounds, none measured again."""
    result, folder, _ = done
    old = tmp_path / "old"
    shutil.copytree(folder, old)
    manifest = json.loads((old / MANIFEST).read_text())
    manifest["settings"]["logs"] = [{"name": p.name, "sha256": file_sha256(p)} for p in LOGS]
    for rec in manifest["rounds"]:
        rec["log_sha256"] = file_sha256(old / rec["log"])
    (old / MANIFEST).write_text(json.dumps(manifest))
    runner = Counting()
    again = campaign(LOGS, alpha=0.5, range=128, out=old, runner=runner)
    assert runner.calls == []
    assert again.certified.deadzone == result.certified.deadzone
    assert again.experiments == result.experiments
    # a log whose bytes are not the ones recorded is another log: its round is measured again
    manifest["rounds"][0]["log_sha256"] = "0" * 64
    (old / MANIFEST).write_text(json.dumps(manifest))
    runner = Counting(fail_at=1)  # stopped there if the rounds after it are measured again too
    with contextlib.suppress(RunnerError):
        campaign(LOGS, alpha=0.5, range=128, out=old, runner=runner)
    assert runner.calls[:1] == [0]


def test_a_campaigns_files_given_to_another_command_name_the_file_to_give(done, tmp_path) -> None:
    """The campaign folder or its record given where a table, a response or a log is read: one
    line, exit 2, naming the campaign's own file to give instead (checked before anything runs)."""
    from typer.testing import CliRunner

    from toolkit.cli import app

    result, folder, _ = done
    record = folder / MANIFEST
    response = sorted(folder.glob("round*_response.parquet"))[-1]
    cli = CliRunner()
    out = tmp_path / "out"
    cases = {
        ("export", str(record), "--target", "python", "--out", str(out)): (
            f"{record} is a campaign's record (JSON); export expects a controller table (JSON): "
            f"export {folder / 'certified.json'}"
        ),
        ("export", str(folder), "--target", "python", "--out", str(out)): (
            f"{folder} is a campaign folder; export expects a controller table (JSON): "
            f"export {folder / 'certified.json'}"
        ),
        ("design", str(record), "--alpha", "0.5", "--range", "128", "--out", str(out)): (
            f"{record} is a campaign's record (JSON); design expects a response table (Parquet): "
            f"design {response}, the response of its last round"
        ),
        ("verify", str(folder), "--episodes", "2"): (
            f"{folder} is a campaign folder; verify expects a controller table (JSON): "
            f"verify {folder / 'certified.json'}"
        ),
    }
    for args, message in cases.items():
        got = cli.invoke(app, list(args))
        assert (got.exit_code, got.stderr) == (2, f"error: {message}\n"), args
    assert not out.exists()
    again = cli.invoke(
        app, ["campaign", str(folder), "--alpha", "0.5", "--range", "128", "--out", str(out)]
    )
    assert again.exit_code == 2
    assert again.stderr.endswith(f": to resume the campaign, give --out {folder}\n")
    assert result.certified is not None  # the hint named a file that exists


def test_an_adaptive_campaign_identifies_in_two_passes_and_spends_less_than_the_grid(
    tmp_path,
) -> None:
    """From nothing: a coarse pass (360 experiments), a focused pass planned from it, blends,
    sequential validation; all of it fewer experiments than the paper's grid alone would take
    with its validation rounds."""
    result = campaign([], alpha=0.5, range=128, out=tmp_path / "a", runner=RigRunner("paper", 3))
    kinds = [r.kind for r in result.rounds]
    assert kinds[:2] == ["identify", "identify"] and result.rounds[0].experiments == 360
    plans = [pq.read_schema(tmp_path / "a" / r.plan).metadata for r in result.rounds[:2]]
    assert [json.loads(m[b"toolkit.plan"])["pass"] for m in plans] == ["coarse", "focused"]
    assert result.converged and result.certified.deadzone <= 4
    assert result.experiments < 4510
    assert result.certified.table.out_of_sample["bracketed"]  # some d were bracketed


def _rig_that_breaks_its_first_design():
    """Rig 2 of the ``around`` family of benchmarks/rig_families.py (drawn around the paper
    model): at α 0.5 its first design is taken back by the fresh data."""
    import dataclasses

    from toolkit.sim import load_rig

    return dataclasses.replace(
        load_rig("paper"),
        name="around02",
        inertia=0.15745502878684522,
        stribeck_velocity=0.001960506201624006,
        breakaway_fraction=0.6614796052593317,
        static_friction_positive=8.141415805818426,
        coulomb_friction_positive=3.704724928491623,
        viscous_friction_positive=177.7611132148584,
        static_friction_negative=5.457867592339149,
        coulomb_friction_negative=2.0739384844000632,
        viscous_friction_negative=81.1032510306704,
        roughness=0.148698873136376,
        drift=0.034021841606531975,
        surface_seed=1781048907,
    )


@pytest.mark.slow
def test_a_design_taken_back_is_repaired_where_it_broke(tmp_path: Path) -> None:
    from toolkit.plans import read_plan

    rig = _rig_that_breaks_its_first_design()
    c = campaign([], alpha=0.5, range=128, out=tmp_path / "c", runner=RigRunner(rig, 7))
    kinds = [r.kind for r in c.rounds]
    assert kinds[:3] == ["identify", "identify", "blends"]
    repair = kinds.index("identify", 3)  # an identification pass after a validation
    taken_back = c.rounds[repair - 1]
    assert taken_back.kind == "validate" and taken_back.broken
    assert taken_back.certified_deadzone > taken_back.design_deadzone  # the fresh data broke (10)
    plan = read_plan(c.folder / c.rounds[repair].plan)
    assert plan.metadata["pass"] == "repair"
    # the repair measured shapes of the directions where it broke, none measured before
    torque_sign = {1 if a > 0 else -1 for a in plan.frame["amplitude"]}
    broke = {rig.encoder_direction * (1 if d > 0 else -1) for d in taken_back.broken}
    assert torque_sign <= broke
    # the next design learned from it: it holds on its fresh data, at a smaller deadzone
    assert c.converged and c.stopped is None
    assert c.certified.table.deadzone == c.rounds[-1].design_deadzone
    assert c.certified.table.deadzone < taken_back.certified_deadzone
