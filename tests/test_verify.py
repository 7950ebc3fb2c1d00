"""Tests of toolkit.verify: closed-loop Monte Carlo of every runtime on the bundled rig."""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import needs_gcc
from tests.toy import sealed
from toolkit.certify import certify, plan_validation
from toolkit.condition import max_pulses as corollary_pulses
from toolkit.controller import INT32_MAX, INT32_MIN, ControllerTable
from toolkit.design import design
from toolkit.errors import DataError, UsageError
from toolkit.export import export, export_kind
from toolkit.ingest import ingest
from toolkit.sim import grid_shapes, load_rig, read_plan, run_episodes, simulate_campaign
from toolkit.sim.pid import search
from toolkit.verify import (
    MAX_EPISODE_PULSES,
    RUNTIMES,
    Agreement,
    Verification,
    check_agreement,
    episode_cap,
    episode_figures,
    lowest_breakaway,
    parse_runtimes,
    static_errors,
    verify,
)

SAMPLE = Path(__file__).resolve().parent.parent / "sample_data"


@functools.lru_cache(maxsize=1)
def designed_table() -> ControllerTable:
    """The design from the sample data (alpha 0.5, range 128), as ``make demo`` makes it."""
    response = ingest([SAMPLE / "paper_campaign.parquet", SAMPLE / "fine_campaign.parquet"])
    return design(response.to_arrow(), alpha=0.5, range=128).table


@functools.lru_cache(maxsize=1)
def certified_table() -> ControllerTable:
    """The design certified on a fresh simulated validation log of its emitted pulses."""
    table = designed_table()
    with tempfile.TemporaryDirectory() as tmp:
        plan_file = Path(tmp) / "plan.parquet"
        plan_validation(table, repeats=20).write(plan_file)
        log = simulate_campaign(load_rig("paper"), read_plan(plan_file), reps=20, seed=7)
    return certify(table, log).table


@functools.lru_cache(maxsize=1)
def paper_verification() -> Verification:
    """Every runtime and the PID on the paper rig: 200 episodes, seed 1."""
    return verify(
        certified_table(), rig="paper", runtimes="reference,python,c,ros1", episodes=200, seed=1
    )


@needs_gcc
def test_certified_design_passes_on_every_runtime() -> None:
    v = paper_verification()
    table = certified_table()
    assert list(v.runs) == ["reference", "python", "c", "ros1"]
    for run in v.runs.values():
        f = run.figures
        assert f["episodes"] == 200
        assert f["success_rate"] >= 0.99
        assert f["pulses"]["max"] <= table.max_pulses
        assert f["corollary_exceeded"] == 0
        assert f["final_error"]["max"] <= table.deadzone
        assert f["contraction"]["cycles"] > 150
        assert f["contraction"]["fraction"] >= 0.95
        assert f["time_to_position"]["max"] == pytest.approx(
            f["pulses"]["max"] * table.pulse_period
        )
    # Identical pulse sequences on the same seeds, and bit-identical pulses on every error.
    assert v.agreed
    for run in v.runs.values():
        assert run.differing_episodes == 0
        assert run.static_mismatch_count == 0
        assert run.static_checked == len(static_errors(table))
    first = v.runs["reference"]
    for run in v.runs.values():
        assert run.errors == first.errors
    assert v.passed


@needs_gcc
def test_pid_baseline_is_searched_for_the_pulse_controllers_budget() -> None:
    """The PID gets the pulse controller's time budget and the gains a search finds for it on
    its own tuning episodes; its figures are those of its final errors and times."""
    v = paper_verification()
    table = certified_table()
    assert v.pid is not None
    budget = table.max_pulses * table.pulse_period
    assert v.pid.duration == pytest.approx(budget)
    found = search(load_rig("paper"), budget, targets=100, deadzone=table.deadzone)
    assert v.pid.gains == found.gains.to_dict()
    assert v.pid.search == found.to_dict()
    assert v.pid.stall_band == 0.0  # nothing caps the integral below static friction
    pid_errors = np.abs(v.pid.final_errors)
    fe = v.pid.figures["final_error"]
    assert (fe["mean"], fe["max"]) == (pytest.approx(pid_errors.mean()), pid_errors.max())
    assert fe["within_deadzone"] == pytest.approx(np.mean(pid_errors <= table.deadzone))
    reach = v.pid.time_to_position
    # in position at the end <=> a time to position, at most the budget
    assert np.array_equal(np.isfinite(reach), pid_errors <= table.deadzone)
    assert np.nanmax(reach) <= budget + 1e-12
    assert v.pid.figures["time_to_position"]["max"] == pytest.approx(np.nanmax(reach))
    frame = v.to_frame()
    assert list(frame["runtime"]) == ["reference", "python", "c", "ros1", "pid"]
    pid_row = frame.set_index("runtime").loc["pid"]
    assert pid_row["final_mean"] == pytest.approx(pid_errors.mean())
    assert pid_row["time_mean"] == pytest.approx(np.nanmean(reach))
    mine = np.abs(v.runs["reference"].final_errors)
    assert v.pid_ratio["mean"] == pytest.approx(pid_errors.mean() / max(mine.mean(), 1.0))


@needs_gcc
def test_episodes_are_the_same_for_every_runtime_and_the_pid() -> None:
    v = paper_verification()
    offsets = v.targets - v.starts
    assert np.abs(offsets).max() <= 100
    assert len(np.unique(v.starts)) > 190  # random over a revolution
    for run in v.runs.values():
        assert [e[0] for e in run.errors] == list(offsets)
    # traced episodes: closest to the paper's Fig. 8 (+8) and Fig. 9 (-30) displacements
    assert [t.target - t.start for t in v.traces] == [
        int(offsets[np.argmin(np.abs(offsets - d))]) for d in (8, -30)
    ]
    for t in v.traces:
        assert t.pulse_position[0] == t.start
        assert t.pid_position is not None and t.pid_position[0] == t.start
        assert t.pulse_position[-1] - t.target == -v.runs["reference"].final_errors[t.episode]
        assert t.pid_position[-1] == t.target - v.pid.final_errors[t.episode]


@needs_gcc
def test_summary_json_and_text() -> None:
    v = paper_verification()
    data = json.loads(v.to_json())
    assert data["passed"] is True and data["agreed"] is True
    assert set(data["runtimes"]) == {"reference", "python", "c", "ros1"}
    c = data["runtimes"]["c"]
    assert c["export"] is None  # a temporary export: no path in the summary
    assert sum(c["final_error"]["histogram"].values()) == 200
    assert data["pid"]["gains"]["kp"] > 0
    assert data["table"]["max_pulses"] == certified_table().max_pulses
    assert "/tmp" not in v.to_json()
    text = v.summary()
    assert "PASSED" in text and "pid" in text
    for name in ("reference", "python", "c", "ros1"):
        assert re.search(rf"agreement {name}\s+0 of 200 episodes differ", text)


def test_same_seed_same_result_other_seed_other_episodes() -> None:
    table = certified_table()
    a = verify(table, runtimes="reference", episodes=40, seed=3, pid=False)
    b = verify(table, runtimes="reference", episodes=40, seed=3, pid=False)
    c = verify(table, runtimes="reference", episodes=40, seed=4, pid=False)
    assert a.to_json() == b.to_json()
    assert not np.array_equal(a.starts, c.starts)


def _edit_python_export(folder: Path) -> None:
    """Change one torque sample of the embedded table, keeping the provenance."""
    path = folder / "pulse_controller.py"
    text = path.read_text(encoding="utf-8")
    start = text.index("TORQUES = (")
    match = re.compile(r"(-?\d+\.\d+)").search(text, start)
    assert match is not None
    value = float(match.group(1))
    path.write_text(
        text[: match.start()] + repr(value * 0.5) + text[match.end() :], encoding="utf-8"
    )


def test_a_runtime_that_differs_is_caught(tmp_path: Path) -> None:
    table = certified_table()
    export(table, target="python", uncertified=True, out=tmp_path / "py")
    _edit_python_export(tmp_path / "py")
    v = verify(
        table,
        runtimes="reference,python",
        exports=[tmp_path / "py"],
        episodes=120,
        seed=2,
        pid=False,
    )
    run = v.runs["python"]
    assert run.folder == str(tmp_path / "py")
    assert run.static_mismatch_count > 0
    assert run.differing_episodes > 0
    assert v.runs["reference"].differing_episodes == 0
    assert not v.agreed and not v.passed
    assert "runtimes disagree" in v.summary()


def test_export_of_another_table_is_refused(tmp_path: Path) -> None:
    export(designed_table(), target="python", uncertified=True, out=tmp_path / "py")
    with pytest.raises(DataError, match="re-export") as err:
        verify(certified_table(), runtimes="python", exports=[tmp_path / "py"], episodes=5)
    assert str(tmp_path / "py") in str(err.value)
    assert err.value.file == str(tmp_path / "py")


def test_ros1_export_for_another_encoder_is_refused(tmp_path: Path) -> None:
    export(
        certified_table(),
        target="ros1",
        uncertified=True,
        out=tmp_path / "ros",
        counts_per_rev=262144,
    )
    with pytest.raises(DataError, match="counts_per_rev") as err:
        verify(certified_table(), runtimes="ros1", exports=[tmp_path / "ros"], episodes=5)
    assert err.value.column == "counts_per_rev"


@needs_gcc
def test_given_exports_are_run_and_detected(tmp_path: Path) -> None:
    table = certified_table()
    export(table, target="c", uncertified=True, out=tmp_path / "c", name="MY_TABLE")
    export(
        table,
        target="ros1",
        uncertified=True,
        out=tmp_path / "r",
        counts_per_rev=1024000,
        name="arm_pulses",
    )
    assert export_kind(tmp_path / "c") == "c"
    assert export_kind(tmp_path / "r") == "ros1"
    v = verify(
        table,
        runtimes="c,ros1",
        exports=[tmp_path / "r", tmp_path / "c"],
        episodes=60,
        seed=5,
        pid=False,
    )
    assert v.runs["c"].folder == str(tmp_path / "c")
    assert "MY_TABLE" in v.runs["c"].description
    assert v.agreed and v.passed
    with pytest.raises(UsageError, match="not requested"):
        verify(table, runtimes="python", exports=[tmp_path / "c"], episodes=5)
    with pytest.raises(UsageError, match="not an export"):
        verify(table, runtimes="python", exports=[tmp_path], episodes=5)


def test_missing_compiler_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("toolkit.export.c.shutil.which", lambda name: None)
    with pytest.raises(UsageError, match=r"gcc.*apt-get install gcc"):
        verify(certified_table(), runtimes="python,c", episodes=5)


def test_bad_options() -> None:
    table = certified_table()
    with pytest.raises(UsageError, match="unknown runtime 'rust'"):
        verify(table, runtimes="python,rust")
    with pytest.raises(UsageError, match="no runtime"):
        parse_runtimes(" , ")
    assert parse_runtimes("C, python,c") == ("c", "python")
    assert set(RUNTIMES) == {"reference", "python", "c", "ros1"}
    for kwargs in (
        {"episodes": 0},
        {"targets": -1},
        {"min_success": 1.5},
        {"perturb": 1.0},
        {"seed": -1},
        {"pid_duration": 0.0},
        {"rigs": 0},
    ):
        with pytest.raises(UsageError):
            verify(table, runtimes="reference", **kwargs)
    with pytest.raises(UsageError, match="sampled every"):
        verify(table, rig="benchtop", runtimes="reference", episodes=5)
    broken = table.to_dict()
    broken["deadzone"] = "four"
    with pytest.raises(DataError):
        verify(broken, runtimes="reference", episodes=5)


def _scaled(factor: float, *, keep_ends: bool = False) -> ControllerTable:
    """The certified table with every node's torque times ``factor`` (the two outermost nodes
    kept as they are with ``keep_ends``)."""
    doc = copy.deepcopy(certified_table().to_dict())
    nodes = doc["nodes"]
    for node in nodes[1:-1] if keep_ends else nodes:
        if node["amplitude"]:
            node["amplitude"] = float(np.float32(node["amplitude"] * factor))
            node["torque"] = [node["amplitude"]] * len(node["torque"])
    return ControllerTable(sealed(doc))


def test_weak_table_fails_min_success() -> None:
    """The same nodes at a fraction of their torque cannot move the joint: the run fails. The
    outermost nodes (beyond ±138 counts, never used for targets within ±10) keep their torque,
    so the table as a whole can move the rig and verify runs it (check_can_move)."""
    weak = _scaled(0.25, keep_ends=True)
    assert max(float(np.abs(t).max(initial=0.0)) for t in weak.torques[1:-1]) == 5.0
    cap = weak.max_pulses + 1
    v = verify(
        weak, runtimes="reference", episodes=40, targets=10, pid=False, max_episode_pulses=cap
    )
    f = v.runs["reference"].figures
    assert 0 < f["success"] == f["initial_inside"] < 40
    assert f["pulses"]["max"] == 0 and f["over_max_pulses"] == 40 - f["success"]
    assert f["success_rate"] < 0.99
    assert f["contraction"]["fraction"] == 0.0
    assert v.agreed and not v.passed
    assert "success below" in v.summary()


def test_perturbed_rigs() -> None:
    table = certified_table()
    v = verify(table, runtimes="reference", episodes=60, seed=1, perturb=0.1, rigs=3, pid=False)
    assert len(v.groups) == 3
    assert sorted(np.concatenate([g.episodes for g in v.groups]).tolist()) == list(range(60))
    for g in v.groups:
        assert g.rig.name.startswith("paper~0.1")
        assert all(0.9 <= f <= 1.1 for f in g.factors.values())
        assert any(abs(f - 1.0) > 0.01 for f in g.factors.values())
    data = json.loads(v.to_json())
    assert len(data["rig"]["rigs"]) == 3
    assert data["settings"]["perturb"] == 0.1
    nominal = verify(table, runtimes="reference", episodes=60, seed=1, pid=False)
    assert nominal.runs["reference"].errors != v.runs["reference"].errors
    assert np.array_equal(nominal.starts, v.starts)


def test_episode_figures_from_error_sequences() -> None:
    table = certified_table()  # deadzone, alpha 0.5, range 128, max_pulses
    dz, n_o = table.deadzone, table.max_pulses
    big = dz + 40
    errors = [
        (dz,),  # started inside: success with 0 pulses
        (big, big // 4, 0),  # two contracting cycles
        (big, big - 1, 0),  # one cycle that does not contract
        tuple([big] * (n_o + 2) + [0]),  # reached, but after max_pulses
        tuple([big] * 21),  # never reached
    ]
    f = episode_figures(errors, table, pulse_period=0.1)
    assert f["episodes"] == 5 and f["initial_inside"] == 1
    assert f["success"] == 3
    assert f["success_rate"] == pytest.approx(0.6)
    assert f["reached_rate"] == pytest.approx(0.8)
    assert f["over_max_pulses"] == 2
    assert f["pulses"]["max"] == n_o + 2
    assert f["time_to_position"]["max"] == pytest.approx((n_o + 2) * 0.1)
    # cycles from outside the deadzone: 2 + 2 + (n_o + 2) + 20; contracting: 2 + 1 + 1
    assert f["contraction"]["cycles"] == 2 + 2 + n_o + 2 + 20
    assert f["contraction"]["contracting"] == 4
    assert f["corollary_exceeded"] == 2
    assert f["final_error"]["histogram"] == {"0": 3, str(dz): 1, str(big): 1}


@dataclass(frozen=True)
class _Guarantee:
    """What episode_figures reads of a controller table: a small, hand-set guarantee."""

    deadzone: int = 2
    alpha: float = 0.5
    range: int = 128
    max_pulses: int = 4


GUARANTEE = _Guarantee()


def _figures(*errors: tuple[int, ...]) -> dict:
    """episode_figures of hand-made error sequences against GUARANTEE, a pulse every 0.1 s."""
    return episode_figures(errors, GUARANTEE, pulse_period=0.1)  # type: ignore[arg-type]


def _needing(pulses: int, last: int = 0, start: int = 100) -> tuple[int, ...]:
    """An error sequence outside the deadzone until pulse ``pulses`` brings it to ``last``."""
    return (*(start - 10 * k for k in range(pulses)), last)


def test_success_is_inside_the_deadzone_within_max_pulses_exactly() -> None:
    """Corollary 2.1: n_o pulses are a success, n_o + 1 are not; |e| = deadzone is inside."""
    n_o, dz = GUARANTEE.max_pulses, GUARANTEE.deadzone
    cases = {
        "n_o pulses": (_needing(n_o), 1, 0),
        "n_o + 1 pulses": (_needing(n_o + 1), 0, 1),
        "n_o - 1 pulses": (_needing(n_o - 1), 1, 0),
        "n_o pulses, at +deadzone": (_needing(n_o, last=dz), 1, 0),
        "n_o pulses, at -deadzone": (_needing(n_o, last=-dz), 1, 0),
        "n_o pulses, just outside": (_needing(n_o, last=dz + 1), 0, 1),
        "n_o pulses, just outside below": (_needing(n_o, last=-dz - 1), 0, 1),
    }
    for name, (errors, success, over) in cases.items():
        f = _figures(errors)
        assert (f["success"], f["over_max_pulses"]) == (success, over), name
        assert f["success_rate"] == success, name
    both = _figures(_needing(n_o), _needing(n_o + 1))
    assert both["success"] == 1 and both["success_rate"] == 0.5 and both["over_max_pulses"] == 1
    assert both["reached_rate"] == 1.0
    assert both["pulses"] == {"mean": n_o + 0.5, "p95": n_o + 1, "max": n_o + 1}
    assert both["time_to_position"]["max"] == pytest.approx((n_o + 1) * 0.1)
    # The first entry into the deadzone counts, not a later one.
    entered = (*_needing(n_o), 50, 0)
    f = _figures(entered)
    assert f["success"] == 1 and f["pulses"]["max"] == n_o


def test_reached_is_inside_the_deadzone_within_the_episode_limit() -> None:
    """An episode stops after the episode limit's pulses: reaching on the last one counts."""
    n_o, dz = GUARANTEE.max_pulses, GUARANTEE.deadzone
    limit = n_o + 3  # the episode limit (verify's max_episode_pulses), past max_pulses
    on_the_last = _needing(limit)  # reached with the limit's last pulse
    never = _needing(limit, last=dz + 1)  # the limit's pulses, still outside
    f = _figures(on_the_last, never)
    assert f["reached_rate"] == 0.5 and f["success"] == 0
    assert f["over_max_pulses"] == 2  # one reached late, one never
    assert f["pulses"]["max"] == limit  # of the episodes that reached
    assert f["final_error"]["histogram"] == {"0": 1, str(dz + 1): 1}
    assert f["final_error"]["within_deadzone"] == 0.5
    f = _figures(never)
    assert f["reached_rate"] == 0.0 and f["pulses"] == {"mean": None, "p95": None, "max": None}
    started_inside = _figures((dz,), (-dz,))
    assert started_inside["reached_rate"] == 1.0 and started_inside["success"] == 2
    assert started_inside["initial_inside"] == 2 and started_inside["pulses"]["max"] == 0


def test_an_episode_stops_after_exactly_the_episode_limit() -> None:
    """run_episodes stops an episode still outside after the limit's pulses: limit + 1 errors."""
    rig = load_rig("paper")
    limit = 3

    def push(errors: np.ndarray) -> list[np.ndarray]:  # a pulse too weak to move the joint
        return [np.full(1, 1e-6) for _ in errors]

    result = run_episodes(rig, [0, 0], [500, -500], push, max_pulses=limit)
    for episode in result.episodes:
        assert episode.pulses == limit and len(episode.errors) == limit + 1
        assert not episode.converged


def test_static_check_of_nodes_far_beyond_the_range_is_bounded() -> None:
    """Found by fuzzing (fuzz/corpus/controller/seed-wide.json, nodes at ±2**23): the static
    check compared every error out to the outermost node, 16.8 million per runtime, and
    ``toolkit verify --episodes 2`` took over six minutes. Its pulses (3 N·m at most) cannot
    move the paper rig, so verify refuses it at once and the agreement check runs it."""
    wide = Path(__file__).resolve().parents[1] / "fuzz" / "corpus" / "controller" / "seed-wide.json"
    table = ControllerTable(json.loads(wide.read_text()))
    errors = static_errors(table)
    assert len(errors) < 40_000 and errors[-2:] == [INT32_MIN, INT32_MAX]
    with pytest.raises(UsageError, match=r"largest pulse, 3 N·m, .* cannot move rig paper"):
        verify(table, runtimes="reference", episodes=1, targets=3, pid=False)
    v = check_agreement(table, runtimes="reference", episodes=1, targets=3)
    assert v.runs["reference"].static_checked == len(errors)
    assert v.runs["reference"].static_mismatch_count == 0


# ---------------------------------------------------------------------------------------------
# A rig that is not the table's: the refusal, and the agreement of the runtimes on it
# ---------------------------------------------------------------------------------------------
CANNOT_MOVE = (
    "the table's largest pulse, 4 N·m, is below the rig's static friction, 7.68 N·m, and cannot "
    "move rig paper at all (nothing below 5.81 N·m breaks it away): this rig is not the table's "
    "rig; use --agreement-only to check the runtimes against each other"
)
"""verify's message for the certified table at a fifth of its torque on the paper rig."""


def test_a_table_that_cannot_move_the_rig_is_refused_before_any_episode() -> None:
    """Largest pulse 4 N·m, the paper rig's static friction 7.68 N·m: no episode could move."""
    weak = _scaled(0.2)
    assert max(float(np.abs(t).max(initial=0.0)) for t in weak.torques) == 4.0
    rig = load_rig("paper")
    assert rig.static_friction_positive == rig.static_friction_negative == 7.68
    # the elastic limit where the surface and the drift are lowest (toolkit.sim.plant)
    assert lowest_breakaway(rig) == pytest.approx(0.867 * (1 - 0.1) * (1 - 0.03) * 7.68)
    calls: list[int] = []
    with pytest.raises(UsageError) as err:
        verify(weak, runtimes="reference", episodes=5, progress=lambda d, t: calls.append(d))
    assert str(err.value) == CANNOT_MOVE
    assert isinstance(err.value, ValueError) and calls == []  # refused before any episode
    with pytest.raises(UsageError, match=r"below the rigs' lowest static friction, 7\.\d+ N·m"):
        verify(weak, runtimes="reference", episodes=4, perturb=0.05, rigs=2, pid=False)


def test_agreement_only_on_a_rig_the_table_cannot_move() -> None:
    """check_agreement runs the refused table anyway: the reference first, the runtimes against
    it on every error and pulse for pulse, and no verdict on the table."""
    weak = _scaled(0.2)
    a = check_agreement(weak, rig="paper", runtimes="python", episodes=6, targets=30, seed=2)
    assert isinstance(a, Agreement) and not isinstance(a, Verification)
    assert list(a.runs) == ["reference", "python"] and a.agreed
    for run in a.runs.values():
        assert run.differing_episodes == 0 and run.static_mismatch_count == 0
        assert run.static_checked == len(static_errors(weak))
        # nothing moves: an episode outside the deadzone keeps its error for the whole cap
        for errors, pulses in zip(run.errors, run.pulses, strict=True):
            assert set(errors) == {errors[0]}
            assert pulses == (0 if abs(errors[0]) <= weak.deadzone else a.cap.pulses)
    text = a.summary()
    assert text.startswith("agreement only on rig paper: 6 episodes")
    assert text.splitlines()[-1] == (
        "AGREED: every runtime gave the reference's pulses (agreement only: no success rate, no "
        "PID baseline, no verdict on the table or on rig paper)"
    )
    assert "PASSED" not in text and "FAILED" not in text and "within" not in text.split("\n")[2]
    data = json.loads(a.to_json())
    assert data["agreement_only"] is True and data["agreed"] is True
    assert "passed" not in data and "success_rate" not in a.to_json()
    assert data["runtimes"]["python"]["agreement"]["compared_with"] == "reference"


def test_agreement_only_catches_a_runtime_that_differs(tmp_path: Path) -> None:
    table = certified_table()
    export(table, target="python", uncertified=True, out=tmp_path / "py")
    _edit_python_export(tmp_path / "py")
    a = check_agreement(table, runtimes="python", exports=[tmp_path / "py"], episodes=60, seed=2)
    assert list(a.runs) == ["reference", "python"] and not a.agreed
    assert a.runs["python"].static_mismatch_count > 0
    assert a.runs["python"].differing_episodes > 0
    assert a.summary().splitlines()[-1].startswith("DISAGREED: python differs from the reference")


def test_cli_verify_refuses_the_rig_and_agreement_only_answers(tmp_path: Path) -> None:
    """verify: one line and exit 2; --agreement-only: exit 0 when the runtimes agree, 1 when
    they differ, and no report."""
    from typer.testing import CliRunner

    from toolkit.cli import app

    runner = CliRunner()
    weak = tmp_path / "weak.json"
    _scaled(0.2).write(weak)
    args = ["verify", str(weak), "--rig", "paper", "--runtime", "python", "--episodes", "6"]
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    assert result.stderr == f"error: {CANNOT_MOVE}\n"
    result = runner.invoke(app, [*args, "--agreement-only"])
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("agreement only on rig paper")
    assert "\nAGREED: " in result.stdout and "PASSED" not in result.stdout
    result = runner.invoke(app, [*args, "--agreement-only", "--report", str(tmp_path / "r")])
    assert result.exit_code == 2
    assert result.stderr == "error: --report needs the success figures: not with --agreement-only\n"
    table = tmp_path / "certified.json"
    certified_table().write(table)
    export(certified_table(), target="python", uncertified=True, out=tmp_path / "py")
    _edit_python_export(tmp_path / "py")
    other = ["verify", str(table), "--export", str(tmp_path / "py"), "--episodes", "6"]
    result = runner.invoke(app, [*other, "--agreement-only"])
    assert result.exit_code == 1
    assert "\nDISAGREED: python differs from the reference" in result.stdout


# ---------------------------------------------------------------------------------------------
# The episode cap: max_pulses and the coarse approach
# ---------------------------------------------------------------------------------------------
def _slow(alpha: float) -> ControllerTable:
    """The certified table held to a slower contraction: its max_pulses from Corollary 2.1."""
    doc = copy.deepcopy(certified_table().to_dict())
    doc["alpha"] = alpha
    doc["max_pulses"] = corollary_pulses(alpha, doc["deadzone"], doc["range"])
    return ControllerTable(doc)


def test_the_default_episode_cap_covers_max_pulses_and_the_coarse_approach() -> None:
    slow = _slow(0.9)
    assert slow.max_pulses == 33 > MAX_EPISODE_PULSES  # the old default cap
    v = verify(slow, runtimes="reference", episodes=8, seed=4, pid=False)
    assert v.settings["max_episode_pulses"] == 33 and v.settings["coarse_approach_pulses"] == 0
    assert v.cap.pulses >= slow.max_pulses
    assert "episode cap 33 pulses = max_pulses 33 + coarse approach 0" in v.summary()
    assert "within 33 pulses (reached" in v.summary() and "within 33);" in v.summary()
    # targets beyond the range 128: the outermost pulses approach it, (1 - 0.9) x 128 a pulse
    cap = episode_cap(slow, 200)
    assert (cap.pulses, cap.max_pulses, cap.approach) == (33 + 6, 33, 6)
    assert cap.text == "episode cap 39 pulses = max_pulses 33 + coarse approach 6"
    # below the least default the cap stays at MAX_EPISODE_PULSES, and says so
    paper = episode_cap(certified_table(), 100)
    assert (paper.pulses, paper.approach) == (MAX_EPISODE_PULSES, 0)
    assert paper.text == (
        f"episode cap {MAX_EPISODE_PULSES} pulses, the least default (max_pulses 6 + coarse "
        "approach 0 = 6)"
    )
    short = verify(certified_table(), runtimes="reference", episodes=4, pid=False)
    assert short.summary().splitlines()[1] == f"  {paper.text}"


def test_an_explicit_episode_cap_below_max_pulses_is_refused() -> None:
    slow = _slow(0.8)
    assert slow.max_pulses == 16
    with pytest.raises(
        UsageError, match="max_episode_pulses 15 is below the table's max_pulses 16"
    ):
        verify(slow, runtimes="reference", episodes=4, pid=False, max_episode_pulses=15)
    with pytest.raises(UsageError, match="below the table's max_pulses"):
        check_agreement(slow, runtimes="reference", episodes=4, max_episode_pulses=3)
    v = verify(slow, runtimes="reference", episodes=4, pid=False, max_episode_pulses=16)
    assert "episode cap 16 pulses, as given (max_pulses 16 + coarse approach 0 = 16)" in v.summary()


def test_the_closed_loop_runs_on_a_dahl_rig() -> None:
    """A design from a simulated campaign on the paper rig with the Dahl law, verified on it."""
    rig = dataclasses.replace(load_rig("paper"), name="paper-dahl", friction_law="dahl")
    # No stiction: the least torque that slides the joint is the Coulomb level, lowered.
    assert lowest_breakaway(rig) == pytest.approx((1 - 0.1) * (1 - 0.03) * 2.84)
    log = simulate_campaign(rig, grid_shapes("paper"), reps=10, seed=1)
    table = design(
        ingest(log).to_arrow(),
        alpha=0.5,
        range=128,
        sample_period=rig.sample_period,
        pulse_period=rig.record_length,
    ).table
    v = verify(table, rig=rig, runtimes="python", episodes=20, seed=3, pid=False)
    f = v.runs["python"].figures
    assert f["episodes"] == 20
    assert f["success_rate"] >= 0.95
    assert f["final_error"]["max"] <= table.deadzone
    # A table of 2 N·m pulses cannot slide it: refused, naming the Coulomb level.
    with pytest.raises(UsageError, match=r"below the rig's Coulomb friction, 2\.84 N·m"):
        verify(_scaled(0.1), rig=rig, runtimes="reference", episodes=2, pid=False)
