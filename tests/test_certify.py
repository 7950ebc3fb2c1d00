"""Tests of toolkit.certify: the out-of-sample certificate on a fresh validation log."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tests.toy import PERIOD, stats_row, synthetic_response, toy_measure
from toolkit.certify import certify, plan_validation
from toolkit.condition import max_pulses
from toolkit.controller import SCHEMA_FILE, load_controller
from toolkit.design import design
from toolkit.errors import DataError, InfeasibleDesign, UsageError
from toolkit.plans import read_plan
from toolkit.schemas import EXPERIMENTS, PLAN


@pytest.fixture(scope="module")
def toy_design():
    return design(synthetic_response(seed=6), alpha=0.5, range=128)


@pytest.fixture(scope="module")
def validation(toy_design):
    """A fresh log of the emitted pulses on the toy rig: (plan, draws per row)."""
    plan = plan_validation(toy_design.table, repeats=20)
    rng = np.random.default_rng(123)
    draws = [toy_measure(t, 20, rng) for t in plan.frame["torque"]]
    return plan, draws


def _response(plan, draws) -> pd.DataFrame:
    return pd.DataFrame(
        [
            stats_row(f"shape:{i}", t, x)
            for i, (t, x) in enumerate(zip(plan.frame["torque"], draws, strict=True))
        ]
    )


def _experiments(plan, draws) -> pa.Table:
    torque, initial, final, ids = [], [], [], []
    rng = np.random.default_rng(5)
    for i, (t, x) in enumerate(zip(plan.frame["torque"], draws, strict=True)):
        for k, disp in enumerate(x):
            start = int(rng.integers(-100_000, 100_000))
            torque.append([float(v) for v in t])
            initial.append(start)
            final.append(start + int(disp))
            ids.append(f"val-{i:04d}-{k:02d}")
    n = len(ids)
    return pa.Table.from_pydict(
        {
            "experiment_id": ids,
            "amplitude": pa.nulls(n, pa.float64()),
            "duration": pa.nulls(n, pa.float64()),
            "initial_position": initial,
            "final_position": final,
            "torque": pa.array(torque, type=pa.list_(pa.float64())),
            "position": pa.nulls(n, pa.list_(pa.int64())),
            "sample_period": [PERIOD] * n,
            "rig": ["toy"] * n,
        },
        schema=EXPERIMENTS,
    )


def test_out_of_sample_certificate(toy_design, validation, tmp_path: Path) -> None:
    plan, draws = validation
    cert = certify(toy_design.table, _response(plan, draws))
    table = cert.table
    oos = table.out_of_sample
    assert oos["design_deadzone"] == toy_design.deadzone == cert.design_deadzone
    assert table.deadzone == oos["deadzone"] >= toy_design.deadzone
    assert table.max_pulses == max_pulses(0.5, table.deadzone, 128)
    # independent recomputation from the draws: max(max − d, d − min)/|d| for the emitted pulse
    by_d = {d: x for x, ds in zip(draws, plan.metadata["desired"], strict=True) for d in ds}
    broken = []
    for i, d in enumerate(range(-128, 129)):
        if abs(d) <= toy_design.deadzone:
            assert oos["lhs"][i] is None
            continue
        x = by_d[d]
        value = max(x.max() - d, d - x.min()) / abs(d)
        assert oos["lhs"][i] == pytest.approx(value, abs=1e-12)
        assert oos["n"][i] == 20
        if value >= 0.5:
            broken.append(d)
        if abs(d) > table.deadzone:
            assert value < 0.5
    assert oos["broken"] == broken == cert.broken
    assert table.deadzone == max([toy_design.deadzone] + [abs(d) for d in broken])
    # the design-time certificate is kept beside it
    assert table.certificate == toy_design.table.certificate
    assert cert.certificate["lhs_design"].max() < 0.5
    path = tmp_path / "certified.json"
    cert.write(path)
    doc = json.loads(path.read_text())
    jsonschema.validate(doc, json.loads(SCHEMA_FILE.read_text()))
    assert load_controller(path).deadzone == table.deadzone
    assert cert.to_json() == path.read_text()
    assert "out-of-sample" in cert.summary()


def test_experiments_log_and_its_response_agree(toy_design, validation, tmp_path: Path) -> None:
    plan, draws = validation
    log = tmp_path / "validation.parquet"
    pq.write_table(_experiments(plan, draws), log)
    from_log = certify(toy_design.table, log)
    from_resp = certify(toy_design.table, _response(plan, draws))
    assert from_log.table.out_of_sample["lhs"] == from_resp.table.out_of_sample["lhs"]
    assert from_log.deadzone == from_resp.deadzone
    import hashlib

    assert (
        from_log.table.provenance["validation_sha256"]
        == hashlib.sha256(log.read_bytes()).hexdigest()
    )
    # through the real ingest stage as well
    from toolkit.ingest import ingest

    resp = tmp_path / "validation_response.parquet"
    ingest(log, fit=False).write(resp)
    ingested = certify(toy_design.table, resp)
    assert ingested.table.out_of_sample["lhs"] == from_log.table.out_of_sample["lhs"]
    with pytest.raises(UsageError, match="ingest"):
        certify(toy_design.table, log, statistics="inflated")
    inflated = certify(toy_design.table, resp, statistics="inflated")
    assert inflated.deadzone >= ingested.deadzone


def test_deterministic(toy_design, validation, tmp_path: Path) -> None:
    plan, draws = validation
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    certify(toy_design.table, _response(plan, draws)).write(a)
    certify(toy_design.table, _response(plan, draws)).write(b)
    assert a.read_bytes() == b.read_bytes()


def test_tight_fresh_data_keeps_the_deadzone(toy_design, validation) -> None:
    plan, _ = validation
    # each pulse moves the middle of the d it serves (exactly d, but for the shared end pulses)
    exact = [np.full(20, round((min(d) + max(d)) / 2)) for d in plan.metadata["desired"]]
    cert = certify(toy_design.table, _response(plan, exact))
    assert cert.deadzone == toy_design.deadzone and cert.broken == []
    assert cert.worst == 0.0 or cert.worst < 0.5


def test_missing_pulses_and_breaks(toy_design, validation) -> None:
    plan, draws = validation
    resp = _response(plan, draws)
    with pytest.raises(DataError, match="no experiments of the pulse emitted"):
        certify(toy_design.table, resp.drop(index=[3, 4]).reset_index(drop=True))
    # a pulse far out that moves half its target: (10) breaks at large d
    far = next(i for i, ds in enumerate(plan.metadata["desired"]) if min(map(abs, ds)) > 60)
    bad = list(draws)
    bad[far] = np.full(20, int(plan.metadata["desired"][far][0] // 2))
    with pytest.raises(InfeasibleDesign) as err:
        certify(toy_design.table, _response(plan, bad), max_deadzone=10)
    assert str(plan.metadata["desired"][far][0]) in str(err.value)
    assert err.value.exit_code == 1
    with pytest.raises(UsageError):
        certify(toy_design.table, resp, statistics="fitted")
    with pytest.raises(UsageError):
        certify(toy_design.table, resp, max_deadzone=-1)


# ---------------------------------------------------------------------------------------------
# The validation plan
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def toy_table():
    return design(synthetic_response(seed=3), alpha=0.5, range=128, statistics="raw").table


def _strip(p: np.ndarray) -> np.ndarray:
    nz = np.flatnonzero(p != 0)
    return p[: nz[-1] + 1] if nz.size else p[:0]


def test_validation_plan_lists_every_emitted_pulse(toy_table, tmp_path: Path) -> None:
    plan = plan_validation(toy_table, repeats=20)
    meta = plan.metadata
    assert meta["kind"] == "validation" and meta["repeats"] == 20
    served = [d for ds in meta["desired"] for d in ds]
    want = [d for d in range(-128, 129) if abs(d) > toy_table.deadzone]
    assert sorted(served) == want  # every d once, both directions, outside the deadzone
    assert len(plan) == len(meta["desired"]) < len(want)  # the end pulses are shared
    keys = set()
    for torque, ds in zip(plan.frame["torque"], meta["desired"], strict=True):
        keys.add(np.asarray(torque).tobytes())
        for d in ds:
            emitted = _strip(toy_table.pulse(d)).astype(np.float64)
            np.testing.assert_array_equal(torque, emitted)
    assert len(keys) == len(plan)
    assert (plan.frame["repeats"] == 20).all()
    assert (plan.frame["sample_period"] == toy_table.sample_period).all()
    assert plan.frame["amplitude"].isna().all() and plan.frame["duration"].isna().all()
    path = tmp_path / "validation_plan.parquet"
    plan.write(path)
    again = read_plan(path)
    assert again.metadata == meta
    for a, b in zip(again.frame["torque"], plan.frame["torque"], strict=True):
        np.testing.assert_array_equal(a, b)
    copy = tmp_path / "again.parquet"
    plan_validation(toy_table, repeats=20).write(copy)
    assert copy.read_bytes() == path.read_bytes()
    assert pq.read_schema(path).remove_metadata().equals(PLAN.remove_metadata())
    assert "validation plan" in plan.summary()


def test_validation_plan_accepts_a_path(toy_table, tmp_path: Path) -> None:
    path = tmp_path / "controller.json"
    toy_table.write(path)
    assert len(plan_validation(path, repeats=3)) == len(plan_validation(toy_table, repeats=3))
    with pytest.raises(UsageError, match="repeats"):
        plan_validation(toy_table, repeats=0)
