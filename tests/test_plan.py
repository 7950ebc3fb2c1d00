"""Tests of toolkit.plan: validation plans and the blended pulses worth measuring."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tests.toy import (
    PERIOD,
    bounds_from_table,
    exact_response,
    general_rows,
    synthetic_response,
)
from toolkit.design import design
from toolkit.errors import DataError, UsageError
from toolkit.plan import PLAN, plan_blends, plan_validation, read_plan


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


def plannable_response() -> pd.DataFrame:
    """Exact bounds: 1-sample pulses A = 1, 2, 3 move 2, 4, 6; 2-sample pulses stick up to
    1.5 N·m and A = 3, 4 move 10, 20 (mirrored). Same-duration chains need a deadzone of 6."""
    one = {1.0: (2, 2), 2.0: (4, 4), 3.0: (6, 6)}
    two = {1.5: (0, 0), 3.0: (10, 10), 4.0: (20, 20)}
    mirror = lambda t: {**t, **{-a: (-hi, -lo) for a, (lo, hi) in t.items()}}  # noqa: E731
    return exact_response({1: mirror(one), 2: mirror(two)})


def _predicted(resp: pd.DataFrame, torque: np.ndarray) -> float:
    """The plan's rule, from the definitions: the farther of the first level alone and the
    equal-impulse rectangle of the whole pulse (NaN where a rectangle was not measured)."""
    t = [float(v) for v in torque]
    m = next(i for i, v in enumerate(t) if v != t[0])
    out = []
    for level, n in ((t[0], m), (sum(t) / len(t), len(t))):
        try:
            lo, hi = bounds_from_table(resp, [level] * n, "lower", "upper")
        except ValueError:  # beyond the measured amplitudes
            continue
        out.append((lo + hi) / 2)
    return max(out, key=abs)


def test_blend_plan_then_measured_blends_allow_a_smaller_deadzone(tmp_path: Path) -> None:
    resp = plannable_response()
    base = design(resp, alpha=0.5, range=20)
    assert base.deadzone == 6
    plan = plan_blends(resp, alpha=0.5, range=20)
    assert len(plan) > 0
    assert "instead of" in plan.metadata["gain"]
    assert plan.metadata["deadzone"] < base.deadzone
    assert set(plan.segments["direction"]) == {-1, 1}
    for torque in plan.frame["torque"]:
        assert len(set(np.round(torque, 9))) == 2, "a two-level blend"
    path = tmp_path / "plan.parquet"
    plan.write(path)
    read = read_plan(path)
    assert read.metadata["kind"] == "blends" and len(read) == len(plan)
    # an idealised rig on which the prediction holds exactly: the design must then deliver
    # what the plan promised, and only through the measured pulses (emitted bit for bit)
    rows = []
    for torque, ds in zip(read.frame["torque"], read.metadata["desired"], strict=True):
        c = _predicted(resp, torque)
        row = general_rows({ds[0]: list(torque)}).iloc[0].to_dict()
        row.update(lower=c, upper=c, centre=c, shape_id=f"torque:d={ds[0]}")
        rows.append(row)
    merged = pd.concat([resp, pd.DataFrame(rows)], ignore_index=True)
    after = design(merged, alpha=0.5, range=20)
    assert after.deadzone == plan.metadata["deadzone"] < base.deadzone
    cert = after.certificate.set_index("displacement")
    blended = cert[cert["amplitude"].isna() & cert["lhs"].notna()]
    assert len(blended) > 0
    assert all(ev == f"torque:d={d}" for d, ev in blended["evidence"].items())
    # once measured, the same blends are not planned again
    again = plan_blends(merged, alpha=0.5, range=20)
    assert len(again) == 0 and "no cross-duration blend" in again.metadata["gain"]


def test_blend_plan_can_be_empty(tmp_path: Path) -> None:
    # on the toy rig a blend moves like the rectangle of its mean level: a high short peak with a
    # long low tail falls below breakaway, so no blend is predicted to save a node
    resp = synthetic_response(amplitudes=np.arange(-20.0, 20.5, 1.0), durations_ms=[1, 8], seed=5)
    base = design(resp, alpha=0.5, range=100, statistics="raw")
    plan = plan_blends(resp, alpha=0.5, range=100, statistics="raw", repeats=10)
    assert len(plan) == 0 and plan.segments.empty
    assert plan.metadata["gain"] == (
        f"no cross-duration blend would improve on {len(base.nodes)} nodes with deadzone "
        f"{base.deadzone}"
    )
    path = tmp_path / "empty.parquet"
    plan.write(path)
    assert len(read_plan(path)) == 0


def test_blend_plan_is_deterministic(tmp_path: Path) -> None:
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    plan_blends(plannable_response(), alpha=0.5, range=20).write(a)
    plan_blends(plannable_response(), alpha=0.5, range=20).write(b)
    assert a.read_bytes() == b.read_bytes()
    meta = json.loads(pq.read_schema(a).metadata[b"toolkit.plan"])
    assert meta["response_sha256"] and meta["options"]["statistics"] == "inflated"
    assert len(meta["desired"]) == pq.read_metadata(a).num_rows > 0


def test_blend_plan_bad_options() -> None:
    with pytest.raises(UsageError, match="alpha"):
        plan_blends(plannable_response(), alpha=1.2, range=20)
    with pytest.raises(UsageError, match="deadzone"):
        plan_blends(plannable_response(), alpha=0.5, range=20, deadzone=20)
    with pytest.raises(UsageError, match="beyond"):
        plan_blends(plannable_response(), alpha=0.5, range=50)


def _write(tmp_path: Path, columns: dict) -> Path:
    path = tmp_path / "plan.parquet"
    pq.write_table(pa.table(columns), path)
    return path


def test_hand_written_plans_and_bad_plans(tmp_path: Path) -> None:
    ok = _write(
        tmp_path,
        {
            "amplitude": [8.0, None],
            "duration": [0.003, None],
            "torque": [None, [1.0, 2.0]],
            "sample_period": [None, PERIOD],
            "repeats": [10, 5],
        },
    )
    plan = read_plan(ok)
    assert plan.metadata == {} and len(plan) == 2
    no_repeats = read_plan(_write(tmp_path, {"amplitude": [8.0], "duration": [0.003]}))
    assert no_repeats.frame["repeats"].isna().all()  # the campaign's default applies
    assert math.isnan(plan.frame.at[1, "amplitude"]) and list(plan.frame.at[1, "torque"]) == [1, 2]
    cases = [
        ({"amplitude": [None], "duration": [None], "repeats": [3]}, "torque"),
        ({"torque": [[1.0]], "repeats": [3]}, "sample_period"),
        ({"amplitude": [8.0], "duration": [0.003], "repeats": [0]}, "repeats"),
        ({"amplitude": ["x"], "duration": [0.003], "repeats": [1]}, "amplitude"),
    ]
    for columns, column in cases:
        with pytest.raises(DataError) as err:
            read_plan(_write(tmp_path, columns))
        assert err.value.column == column
    text = tmp_path / "text.parquet"
    text.write_text("no")
    with pytest.raises(DataError, match="not a Parquet file"):
        read_plan(text)
