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

from tests.conftest import corollary_2_1
from tests.toy import PERIOD, stats_row, synthetic_response, toy_measure
from toolkit.certify import certify, plan_validation
from toolkit.controller import SCHEMA_FILE, as_controller, load_controller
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
    assert table.max_pulses == corollary_2_1(0.5, table.deadzone, 128)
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
    from toolkit.io import content_sha256

    # the log's content: the table the file holds, not the bytes pyarrow wrote it as
    assert from_log.table.provenance["validation_sha256"] == content_sha256(
        _experiments(plan, draws)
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


def _cell(table: pa.Table, name: str, row: int, value: object, type_=None) -> pa.Table:
    """The table with one cell of a column replaced (the column cast to ``type_``)."""
    values = table.column(name).to_pylist()
    values[row] = value
    i = table.schema.get_field_index(name)
    return table.set_column(i, name, pa.array(values, type_ or table.schema.field(name).type))


#: Experiments logs that break the contract, each with the column and row ingest's reader names.
BAD_LOGS = {
    "sample-period-nan": (lambda t: _cell(t, "sample_period", 7, float("nan")), "sample_period", 7),
    "final-position-a-fraction": (
        lambda t: _cell(t, "final_position", 5, 1005.5, pa.float64()),
        "final_position",
        5,
    ),
    "initial-position-text": (
        lambda t: t.set_column(
            t.schema.get_field_index("initial_position"),
            "initial_position",
            pa.array([str(v) for v in t.column("initial_position").to_pylist()]),
        ),
        "initial_position",
        None,
    ),
    "experiment-id-twice": (
        lambda t: _cell(t, "experiment_id", 9, "val-0000-02"),
        "experiment_id",
        9,
    ),
}


@pytest.mark.parametrize("case", BAD_LOGS, ids=list(BAD_LOGS))
def test_a_bad_experiments_log_is_refused_with_ingests_message(
    toy_design, validation, tmp_path: Path, case: str
) -> None:
    """certify (and field_check) read an experiments log with ingest's reader: a log that breaks
    the contract is refused with read_experiments' own error, naming the file, column and row."""
    from toolkit.certify import field_check
    from toolkit.ingest import read_experiments

    plan, draws = validation
    spoil, column, row = BAD_LOGS[case]
    bad = spoil(_experiments(plan, draws))
    path = tmp_path / "validation.parquet"
    pq.write_table(bad, path)
    with pytest.raises(DataError) as ingest_err:
        read_experiments(path)
    for run in (certify, field_check):
        with pytest.raises(DataError) as err:
            run(toy_design.table, path)
        assert (err.value.file, err.value.column, err.value.row) == (str(path), column, row)
        assert str(err.value) == str(ingest_err.value)
    # The same log in memory: the same message, the table named as the validation log.
    with pytest.raises(DataError) as ingest_err:
        read_experiments(bad, table_name="<validation log>")
    with pytest.raises(DataError) as err:
        certify(toy_design.table, bad)
    assert (err.value.file, err.value.column, err.value.row) == ("<validation log>", column, row)
    assert str(err.value) == str(ingest_err.value)


def test_a_log_of_position_records_certifies_as_ingest_reads_it(
    toy_design, validation, tmp_path: Path
) -> None:
    """Through ingest's reader, a validation log of position records without final positions
    certifies as the same log with them (the displacement is the record's rest), and an
    experiment not at rest by the end of its record is left out, as ingest leaves it out."""
    plan, draws = validation
    log = _experiments(plan, draws)
    initial = log.column("initial_position").to_pylist()
    final = log.column("final_position").to_pylist()
    records = [[a] * 5 + [(a + b) // 2] * 5 + [b] * 30 for a, b in zip(initial, final, strict=True)]
    recorded = log.set_column(
        log.schema.get_field_index("position"), "position", pa.array(records, pa.list_(pa.int64()))
    )
    recorded = recorded.set_column(
        recorded.schema.get_field_index("final_position"),
        "final_position",
        pa.nulls(len(final), pa.int64()),
    )
    # one more repeat of the first pulse, still moving at the end of its record: left out
    moving = recorded.slice(0, 1)
    moving = _cell(moving, "experiment_id", 0, "val-moving")
    moving = _cell(moving, "position", 0, [initial[0] + k for k in range(40)])
    path = tmp_path / "records.parquet"
    pq.write_table(pa.concat_tables([recorded, moving.cast(recorded.schema)]), path)
    got = certify(toy_design.table, path)
    want = certify(toy_design.table, log)
    assert got.table.out_of_sample["lhs"] == want.table.out_of_sample["lhs"]
    assert got.table.out_of_sample["n"] == want.table.out_of_sample["n"]
    assert got.deadzone == want.deadzone


def test_deterministic(toy_design, validation, tmp_path: Path) -> None:
    plan, draws = validation
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    certify(toy_design.table, _response(plan, draws)).write(a)
    certify(toy_design.table, _response(plan, draws)).write(b)
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize("miss", [0, 1])
def test_tight_fresh_data_keeps_the_deadzone(toy_design, validation, miss) -> None:
    """Fresh data that moves exactly the d each pulse serves, or one count more: the deadzone
    stays, and the worst left-hand side is the one recomputed here."""
    plan, _ = validation
    desired = plan.metadata["desired"]
    assert all(len(ds) == 1 for ds in desired)  # this design emits a pulse of its own for every d
    exact = [np.full(20, ds[0] + miss) for ds in desired]
    cert = certify(toy_design.table, _response(plan, exact))
    assert cert.deadzone == toy_design.deadzone and cert.broken == []
    # Every repeat of the pulse for d moved x, so the raw extremes certify uses are x and x, and
    # (10) is max(upper - d, d - lower) / |d| = |x - d| / |d|.
    dz = toy_design.deadzone
    lhs = {d: abs(int(x[0]) - d) / abs(d) for x, ds in zip(exact, desired, strict=True) for d in ds}
    assert set(lhs) == {d for d in range(-128, 129) if abs(d) > dz}
    oos = cert.table.out_of_sample
    for d, lo, hi, value in zip(
        oos["displacement"], oos["lower"], oos["upper"], oos["lhs"], strict=True
    ):
        if abs(d) <= dz:
            assert value is None
            continue
        assert lo == hi == d + miss  # the pulse planned for d alone moved d + miss every time
        assert max(hi - d, d - lo) / abs(d) == pytest.approx(lhs[d], rel=1e-12)
        assert value == pytest.approx(lhs[d], rel=1e-12)
    worst = max(lhs.values())
    # the one count of miss, relative to the smallest |d| outside the deadzone
    assert worst == pytest.approx(miss / (dz + 1), rel=1e-12)
    assert cert.worst == pytest.approx(worst, rel=1e-12)
    assert oos["worst"] == pytest.approx(worst, rel=1e-12)
    assert lhs[oos["worst_displacement"]] == worst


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
    return design(
        synthetic_response(seed=3), alpha=0.5, range=128, statistics="raw", objective="fewest"
    ).table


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


# ---------------------------------------------------------------------------------------------
# keep: raise the deadzone, or shrink the range, where the fresh data breaks (10)
# ---------------------------------------------------------------------------------------------
def break_the_ends(plan, log: pa.Table) -> pa.Table:
    """The experiments log with one repeat of every pulse that serves |d| >= range - 1 moved
    through its final_position to ±(range - 1) // 2 counts: its raw bound breaks (10) at alpha 0.5
    for |d| >= range - 1 (and range - 2 when that pulse serves it too), nowhere else."""
    rng = plan.metadata["range"]
    ids = log.column("experiment_id").to_pylist()
    initial = log.column("initial_position").to_pylist()
    final = log.column("final_position").to_pylist()
    for i, ds in enumerate(plan.metadata["desired"]):
        if max(abs(d) for d in ds) >= rng - 1:
            row = ids.index(f"val-{i:04d}-00")
            final[row] = initial[row] + int(np.sign(ds[0])) * ((rng - 1) // 2)
    field = log.schema.field("final_position")
    return log.set_column(
        log.schema.get_field_index(field.name), field, pa.array(final, type=field.type)
    )


def fresh_broken(plan, log: pa.Table) -> list[int]:
    """Independently of certify: the d outside the deadzone where the log breaks (10) at 0.5."""
    ids = log.column("experiment_id").to_pylist()
    disp = np.asarray(log.column("final_position")) - np.asarray(log.column("initial_position"))
    broken = []
    for i, ds in enumerate(plan.metadata["desired"]):
        x = disp[[k for k, e in enumerate(ids) if e.startswith(f"val-{i:04d}-")]]
        broken += [d for d in ds if max(x.max() - d, d - x.min()) / abs(d) >= 0.5]
    return sorted(broken)


@pytest.fixture(scope="module")
def ends_broken(toy_design, validation, tmp_path_factory: pytest.TempPathFactory):
    """A fresh experiments log on which (10) breaks only at the range ends: (path, broken)."""
    plan, draws = validation
    log = break_the_ends(plan, _experiments(plan, draws))
    path = tmp_path_factory.mktemp("certify") / "validation.parquet"
    pq.write_table(log, path)
    return path, fresh_broken(plan, log)


def _stalled(plan, draws, i: int) -> list[np.ndarray]:
    """The draws with pulse row i moving nothing: (10) breaks (lhs 1) at every d it serves."""
    bad = list(draws)
    bad[i] = np.zeros(20, dtype=np.int64)
    return bad


def test_only_the_range_ends_break_keep_range_shrinks_it(
    toy_design, validation, ends_broken, tmp_path: Path
) -> None:
    design_table = toy_design.table
    dz0 = design_table.deadzone
    log, broken = ends_broken
    assert {-128, -127, 127, 128} <= set(broken) and min(map(abs, broken)) >= 126
    r = min(abs(d) for d in broken) - 1
    # the deadzone would have to cover the range itself: infeasible, naming the other choice
    with pytest.raises(InfeasibleDesign) as err:
        certify(design_table, log)
    message = str(err.value)
    assert "deadzone of 128 counts" in message
    assert f"--keep range (keep='range') gives range {r} with deadzone {dz0}" in message
    assert err.value.exit_code == 1

    cert = certify(design_table, log, keep="range")
    assert cert.broken == broken
    assert cert.range == r == cert.table.range and cert.design_range == 128
    assert cert.deadzone == dz0 == cert.design_deadzone
    assert cert.max_pulses == corollary_2_1(0.5, dz0, r) == cert.table.max_pulses
    assert cert.kept == "range"
    choices = [
        {"keep": "deadzone", "deadzone": 128, "range": 128, "max_pulses": None, "feasible": False},
        {
            "keep": "range",
            "deadzone": dz0,
            "range": r,
            "max_pulses": corollary_2_1(0.5, dz0, r),
            "feasible": True,
        },
    ]
    assert cert.choices == choices
    assert (
        f"range 128 -> {r} counts, max_pulses {cert.max_pulses}; fresh data broke (10) at d = "
        f"{', '.join(map(str, broken))}; choices: deadzone 128 over range 128 (infeasible), or "
        f"range {r} with deadzone {dz0} (max_pulses {cert.max_pulses}); kept: range"
    ) in cert.summary()

    table = cert.table
    kept = list(range(-r, r + 1))
    full = design_table.certificate
    cut = table.certificate
    assert cut["displacement"] == kept and cut["deadzone"] == dz0
    for key in ("lhs", "lower", "upper", "amplitude", "duration", "evidence"):
        assert len(cut[key]) == 2 * r + 1
        assert cut[key] == full[key][128 - r : 128 + r + 1]
    outside = [(v, d) for v, d in zip(cut["lhs"], kept, strict=True) if abs(d) > dz0]
    assert (cut["worst"], cut["worst_displacement"]) == max(outside)
    oos = table.out_of_sample
    assert oos["displacement"] == kept
    for key in ("lhs", "lower", "upper", "n", "shape_id"):
        assert len(oos[key]) == 2 * r + 1
    # (10) recomputed from the fresh bounds the certificate lists: max(upper - d, d - lower)/|d|
    fresh = {
        d: max(hi - d, d - lo) / abs(d)
        for d, lo, hi in zip(kept, oos["lower"], oos["upper"], strict=True)
        if abs(d) > dz0
    }
    for d, value in zip(kept, oos["lhs"], strict=True):
        assert value is None if abs(d) <= dz0 else value == pytest.approx(fresh[d], rel=1e-12)
    assert max(fresh.values()) < 0.5
    assert oos["worst"] == pytest.approx(max(fresh.values()), rel=1e-12)
    assert oos["worst"] == cert.worst
    assert oos["lhs"][oos["displacement"].index(oos["worst_displacement"])] == oos["worst"]
    assert oos["broken"] == broken and oos["choices"] == choices and oos["kept"] == "range"
    assert oos["deadzone"] == oos["design_deadzone"] == dz0
    # the nodes stay: the runtime emits the design's pulse for every error, inside range or not
    np.testing.assert_array_equal(table.displacements, design_table.displacements)
    for d in range(-140, 141):
        np.testing.assert_array_equal(table.pulse(d), design_table.pulse(d))
    # a self-consistent table: the schema, the loader, and the same bytes on a second run
    path = tmp_path / "certified.json"
    cert.write(path)
    doc = json.loads(path.read_text())
    jsonschema.validate(doc, json.loads(SCHEMA_FILE.read_text()))
    again = as_controller(path)
    assert again.to_dict() == table.to_dict() and again.range == r
    assert as_controller(doc).max_pulses == cert.max_pulses
    assert plan_validation(again, repeats=2).metadata["range"] == r
    other = tmp_path / "again.json"
    certify(design_table, log, keep="range").write(other)
    assert other.read_bytes() == path.read_bytes()


def test_both_choices_feasible(toy_design, validation) -> None:
    plan, draws = validation
    dz0 = toy_design.deadzone
    desired = plan.metadata["desired"]
    i = next(k for k, ds in enumerate(desired) if min(ds) > 40 and max(ds) < 120)
    bad = _response(plan, _stalled(plan, draws, i))
    by_deadzone = certify(toy_design.table, bad)
    by_range = certify(toy_design.table, bad, keep="range")
    assert by_deadzone.broken == by_range.broken == desired[i]
    low, high = min(desired[i]), max(desired[i])
    assert (by_deadzone.deadzone, by_deadzone.range) == (high, 128)
    assert (by_range.deadzone, by_range.range) == (dz0, low - 1)
    assert by_deadzone.max_pulses == corollary_2_1(0.5, high, 128)
    assert by_range.max_pulses == corollary_2_1(0.5, dz0, low - 1)
    assert by_deadzone.choices == by_range.choices
    assert [c["feasible"] for c in by_range.choices] == [True, True]
    text = (
        f"choices: deadzone {high} over range 128 (max_pulses {by_deadzone.max_pulses}), or "
        f"range {low - 1} with deadzone {dz0} (max_pulses {by_range.max_pulses})"
    )
    assert f"{text}; kept: deadzone" in by_deadzone.summary()
    assert f"{text}; kept: range" in by_range.summary()
    # keep="deadzone" writes what it wrote before, with the choices beside it
    oos = by_deadzone.table.out_of_sample
    assert oos["kept"] == "deadzone" and len(oos["lhs"]) == 257
    assert by_deadzone.table.certificate == toy_design.table.certificate
    assert "range 128 ->" not in by_deadzone.summary()


def test_keep_range_below_the_deadzone_names_the_deadzone(
    toy_design, validation, ends_broken
) -> None:
    plan, draws = validation
    dz0 = toy_design.deadzone
    i = next(k for k, ds in enumerate(plan.metadata["desired"]) if dz0 + 1 in ds)
    high = max(plan.metadata["desired"][i])
    bad = _response(plan, _stalled(plan, draws, i))
    with pytest.raises(InfeasibleDesign) as err:
        certify(toy_design.table, bad, keep="range")
    message = str(err.value)
    assert f"leaves range {dz0}, not above the design deadzone {dz0}" in message
    assert f"--keep deadzone (keep='deadzone') gives deadzone {high} over range 128" in message
    assert certify(toy_design.table, bad).deadzone == high
    # a max_deadzone below the design deadzone rules the range choice out as well
    with pytest.raises(InfeasibleDesign, match="redesign"):
        certify(toy_design.table, ends_broken[0], keep="range", max_deadzone=dz0 - 1)


def test_neither_choice_feasible(toy_design, validation) -> None:
    plan, draws = validation
    dz0 = toy_design.deadzone
    i = next(k for k, ds in enumerate(plan.metadata["desired"]) if dz0 + 1 in ds)
    log = break_the_ends(plan, _experiments(plan, _stalled(plan, draws, i)))
    for keep in ("deadzone", "range"):
        with pytest.raises(InfeasibleDesign) as err:
            certify(toy_design.table, log, keep=keep)
        message = str(err.value)
        assert "deadzone of 128 counts" in message and "not above the design deadzone" in message
        assert "--keep" not in message and "redesign" in message


def test_nothing_broken_lists_the_one_table(toy_design, validation) -> None:
    plan, draws = validation
    resp = _response(plan, draws)
    dz0 = toy_design.deadzone
    for keep in ("deadzone", "range"):
        cert = certify(toy_design.table, resp, keep=keep)
        assert cert.broken == [] and cert.kept == keep
        assert (cert.deadzone, cert.range) == (dz0, 128)
        one = {
            "keep": keep,
            "deadzone": dz0,
            "range": 128,
            "max_pulses": corollary_2_1(0.5, dz0, 128),
            "feasible": True,
        }
        assert cert.choices == [one] == cert.table.out_of_sample["choices"]
        assert cert.table.out_of_sample["kept"] == keep
        assert cert.table.certificate == toy_design.table.certificate
        assert "choices" not in cert.summary()
    with pytest.raises(UsageError, match="keep must be one of deadzone, range"):
        certify(toy_design.table, resp, keep="both")


# --- field re-certification: operation logs, the d they exercised -----------------------------
def _rows_serving(plan, ds: set[int]) -> list[int]:
    return [i for i, served in enumerate(plan.metadata["desired"]) if set(served) & ds]


def test_field_check_on_the_d_operation_exercised(toy_design, validation, tmp_path: Path) -> None:
    """An operation log holding the pulses of some d only: (10) per exercised d from those
    experiments alone (the same figures the full certificate computes from the same
    experiments), every other d listed as a gap, and the gap plan lists exactly the gaps."""
    from toolkit.certify import field_check

    plan, draws = validation
    certified = certify(toy_design.table, _experiments(plan, draws)).table
    exercised = {d for d in range(-128, 129) if abs(d) > certified.deadzone and d % 3 == 0}
    rows = _rows_serving(plan, exercised)
    field = _experiments(
        plan.__class__(plan.frame.iloc[rows].reset_index(drop=True), plan.metadata),
        [draws[i] for i in rows],
    )
    check = field_check(certified, field)
    served = {d for i in rows for d in plan.metadata["desired"][i]}
    assert served >= exercised
    all_d = {d for d in range(-128, 129) if abs(d) > certified.deadzone}
    assert set(check.gaps) == all_d - served and check.gaps == sorted(check.gaps)
    seen = check.frame[check.frame["n"] > 0]
    assert set(seen["d"]) == served
    oos = dict(
        zip(certified.out_of_sample["displacement"], certified.out_of_sample["lhs"], strict=True)
    )
    for d, lhs, n in zip(seen["d"], seen["lhs"], seen["n"], strict=True):
        assert lhs == pytest.approx(oos[int(d)], abs=0, rel=0), d  # the same experiments
        assert n == 20 * sum(1 for i in rows if d in plan.metadata["desired"][i]), d
    assert check.holds and check.broken == [] and check.disagree == []
    assert check.frame.loc[check.frame["n"] == 0, "holds"].isna().all()
    gaps = check.gap_plan(repeats=7)
    planned = {d for served_d in gaps.metadata["desired"] for d in served_d}
    assert planned == set(check.gaps) and set(gaps.frame["repeats"]) == {7}
    text = check.summary()
    assert f"{len(served)} of {len(all_d)} displacements exercised" in text
    assert "(10) holds at every exercised d" in text
    assert f"{len(check.gaps)} displacements never exercised" in text


def test_field_check_finds_a_break_and_the_cli_exits_1(
    toy_design, validation, tmp_path: Path
) -> None:
    from typer.testing import CliRunner

    from toolkit.certify import field_check
    from toolkit.cli import app

    plan, draws = validation
    certified = certify(toy_design.table, _experiments(plan, draws))
    table_path = tmp_path / "certified.json"
    certified.write(table_path)
    target = 60
    row = _rows_serving(plan, {target})[0]
    bad = [x.copy() for x in draws]
    bad[row][0] = -40  # the pulse for d = 60 once moved the joint backwards
    log = tmp_path / "field.parquet"
    pq.write_table(_experiments(plan, bad), log)
    check = field_check(table_path, log)
    assert not check.holds
    assert set(plan.metadata["desired"][row]) == set(check.broken)
    assert set(check.disagree) == set(check.broken) and check.gaps == []
    assert "(10) BROKEN at d = " in check.summary()
    runner = CliRunner()
    gaps = tmp_path / "gaps.parquet"
    result = runner.invoke(
        app, ["certify", str(table_path), str(log), "--field", "--plan-gaps", str(gaps)]
    )
    assert result.exit_code == 1, result.output
    assert "(10) BROKEN at d = " in result.stdout and gaps.exists()
    assert len(read_plan(gaps)) == 0  # nothing left unexercised
    result = runner.invoke(
        app, ["certify", str(table_path), str(log), "--field", "--out", str(tmp_path / "x.json")]
    )
    assert result.exit_code == 2
    assert "error: --field writes no table: drop --out" in result.stderr
    result = runner.invoke(app, ["certify", str(table_path), str(log)])
    assert result.exit_code == 2 and "error: --out is required" in result.stderr
