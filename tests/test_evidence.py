"""A table's promise against the evidence it carries (toolkit/evidence.py), and who checks it.

The tester's cases: a certified table hand-edited (deadzone 15 -> 2, max_pulses recomputed), a
node torque of 1e30 N·m, a design of one repeat per shape; each exported with exit 0 before.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from tests.test_verify import certified_table, designed_table
from tests.toy import sealed
from toolkit.cli import app
from toolkit.condition import lhs_bounds, max_pulses
from toolkit.controller import ControllerTable
from toolkit.design import design
from toolkit.errors import EvidenceError, FewRepeats, UsageError
from toolkit.evidence import check_evidence, nodes_sha256
from toolkit.export import export
from toolkit.ingest import ingest
from toolkit.sim import simulate
from toolkit.verify import verify

runner = CliRunner()


def _doc() -> dict:
    return copy.deepcopy(certified_table().to_dict())


def _lowered(doc: dict, deadzone: int) -> dict:
    """The deadzone edited by hand, max_pulses recomputed to match (Corollary 2.1)."""
    doc["deadzone"] = deadzone
    doc["max_pulses"] = max_pulses(doc["alpha"], deadzone, doc["range"])
    return doc


def test_the_tables_the_toolkit_makes_carry_evidence_that_holds() -> None:
    for table in (designed_table(), certified_table()):
        check_evidence(table)
        assert table.certificate["nodes_sha256"] == nodes_sha256(table.to_dict()["nodes"])
        measured = table.certificate["measured"]
        assert max(float(np.abs(t).max()) for t in table.torques if t.size) <= measured["torque"]
    assert certified_table().out_of_sample["nodes_sha256"] == nodes_sha256(_doc()["nodes"])


def test_a_hand_lowered_deadzone_is_refused_with_what_the_evidence_supports(
    tmp_path: Path,
) -> None:
    table = certified_table()
    assert table.out_of_sample["design_deadzone"] < table.deadzone  # certify raised it
    edited = ControllerTable(_lowered(_doc(), table.out_of_sample["design_deadzone"]))
    with pytest.raises(EvidenceError, match=rf"supports no deadzone below {table.deadzone}"):
        check_evidence(edited)
    path = tmp_path / "certified.json"
    path.write_text(json.dumps(edited.to_dict()))
    out = tmp_path / "c"
    result = runner.invoke(app, ["export", str(path), "--target", "c", "--out", str(out)])
    assert result.exit_code == 2 and not out.exists()
    assert result.stderr.count("\n") == 1 and str(path) in result.stderr
    assert "column 'deadzone'" in result.stderr
    with pytest.raises(EvidenceError):
        verify(edited, runtimes="reference", episodes=2)


def test_a_node_torque_of_1e30_is_refused_by_export_and_verify(tmp_path: Path) -> None:
    doc = _doc()
    doc["nodes"][3]["torque"][0] = 1e30
    doc["nodes"][3]["amplitude"] = doc["nodes"][3]["duration"] = None
    table = ControllerTable(doc)
    with pytest.raises(EvidenceError, match="not the ones the design measured"):
        export(table, target="python", out=tmp_path / "py")
    with pytest.raises(EvidenceError, match="digest"):
        verify(table, runtimes="reference", episodes=2)
    assert not (tmp_path / "py").exists()
    # the digest forged too: the node is stronger than anything the design measured
    forged = copy.deepcopy(doc)
    forged["certificate"]["nodes_sha256"] = nodes_sha256(forged["nodes"])
    forged["out_of_sample"]["nodes_sha256"] = forged["certificate"]["nodes_sha256"]
    with pytest.raises(EvidenceError, match="stronger than any pulse measured") as err:
        check_evidence(ControllerTable(forged))
    assert err.value.column == "nodes/3/torque"


def test_an_edited_left_hand_side_or_bounds_are_refused() -> None:
    doc = _doc()
    oos = doc["out_of_sample"]
    j = next(
        i
        for i, (d, v) in enumerate(zip(oos["displacement"], oos["lhs"], strict=True))
        if v is not None and v > 0.1 and abs(d) > doc["deadzone"]
    )
    oos["lhs"][j] = 0.01  # the bounds say otherwise
    with pytest.raises(EvidenceError, match="not the one its bounds give") as err:
        check_evidence(ControllerTable(doc))
    assert err.value.column == f"out_of_sample/lhs/{j}"
    # bounds and lhs rewritten together to break (10) beyond the deadzone: the promise is gone
    doc = _doc()
    oos = doc["out_of_sample"]
    d = oos["displacement"][j]
    oos["lower"][j], oos["upper"][j] = d - 3.0 * abs(d), d + 3.0 * abs(d)
    oos["lhs"][j] = float(lhs_bounds(oos["lower"][j], oos["upper"][j], d))
    with pytest.raises(EvidenceError, match=f"breaks condition \\(10\\).*d = {d}"):
        check_evidence(ControllerTable(doc))
    oos["lower"][j], oos["upper"][j] = oos["upper"][j], oos["lower"][j]  # inverted: lhs < 0
    oos["lhs"][j] = float(lhs_bounds(oos["lower"][j], oos["upper"][j], d))
    with pytest.raises(EvidenceError, match="lies above the upper"):
        check_evidence(ControllerTable(doc))


def test_a_table_without_evidence_is_refused_by_name() -> None:
    doc = _doc()
    del doc["certificate"]["nodes_sha256"]
    with pytest.raises(EvidenceError, match="names no digest") as err:
        check_evidence(ControllerTable(doc))
    assert err.value.column == "certificate/nodes_sha256"


def test_a_design_exports_only_as_uncertified_and_every_file_says_so(tmp_path: Path) -> None:
    table = designed_table()
    with pytest.raises(UsageError, match="--uncertified"):
        export(table, target="c", out=tmp_path / "refused")
    assert not (tmp_path / "refused").exists()
    for target, options in (("c", {}), ("python", {}), ("ros1", {"counts_per_rev": 4096})):
        out = tmp_path / target
        export(table, target=target, out=out, uncertified=True, **options)
        code = [p for p in out.rglob("*") if p.suffix in (".h", ".c", ".py", ".yaml", ".xml")]
        assert code
        for path in code:
            text = path.read_text(encoding="utf-8")
            if "Controller table sha256" in text:
                assert "NOT CERTIFIED" in text, path
    certified = tmp_path / "certified"
    export(certified_table(), target="python", out=certified)
    text = (certified / "pulse_controller.py").read_text(encoding="utf-8")
    assert "out-of-sample certificate" in text and "NOT CERTIFIED" not in text


def test_a_design_on_one_repeat_per_shape_is_refused_naming_the_shapes(tmp_path: Path) -> None:
    """The tester's log of one repeat per shape: design said "deadzone 0, worst left-hand side
    0.0000" and exited 0; now it names the shapes and what their bounds need, exit 1."""
    log = tmp_path / "log.parquet"
    pq.write_table(simulate("paper", "paper", reps=1, seed=3, trajectories=True), log)
    response = tmp_path / "response.parquet"
    ingest([log]).write(response)
    out = tmp_path / "controller.json"
    args = ["design", str(response), "--alpha", "0.5", "--range", "128", "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 1 and not out.exists(), result.output
    assert "fewer pooled experiments than 90%/90% bounds need (22)" in result.stderr
    assert "rect:" in result.stderr and "--allow-few-repeats" in result.stderr
    with pytest.raises(FewRepeats):
        design(response, alpha=0.5, range=128)
    result = runner.invoke(app, [*args, "--allow-few-repeats"])
    assert result.exit_code == 0, result.output
    summary = result.stdout.splitlines()[-2]
    assert summary.startswith("Design only — not certified: ")
    assert "have fewer repeats than their bounds need (allowed)" in summary


def test_sealed_test_tables_pass_the_check_they_forge() -> None:
    """The tests' hand-edited tables (tests/toy.py ``sealed``) pass only with the evidence
    rewritten: without it the same edit is refused."""
    doc = _doc()
    for node in doc["nodes"]:
        node["torque"] = [t / 2 for t in node["torque"]]
        node["amplitude"] = node["duration"] = None
    with pytest.raises(EvidenceError):
        check_evidence(ControllerTable(doc))
    check_evidence(ControllerTable(sealed(doc)))
