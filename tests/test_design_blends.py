"""Tests of toolkit.design.blends: the blended pulses worth measuring."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from tests.toy import (
    bounds_from_table,
    exact_response,
    general_rows,
    synthetic_response,
)
from toolkit.design import design
from toolkit.design.blends import plan_blends
from toolkit.errors import InfeasibleDesign, UsageError
from toolkit.plans import read_plan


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
    with pytest.raises(InfeasibleDesign, match="beyond"):
        plan_blends(plannable_response(), alpha=0.5, range=50)


def test_a_plan_in_chunks_is_the_plan_in_one(monkeypatch: pytest.MonkeyPatch) -> None:
    """The predicted blends (pairs of candidates x d) are evaluated in chunks, as the graph's
    entries are: with chunks of 11 entries and blocks of several, the same plan, bit for bit."""
    import toolkit.design.graph as graph_module

    cases = [
        (plannable_response(), 20),
        (synthetic_response(np.arange(-20.0, 20.5, 2.0), durations_ms=[1, 2, 5]), 100),
    ]
    one = [plan_blends(resp, alpha=0.5, range=rng) for resp, rng in cases]
    monkeypatch.setattr(graph_module, "MAX_CHUNK_ELEMENTS", 11)
    monkeypatch.setattr(graph_module, "MAX_KEPT_ENTRIES", 40)
    many = [plan_blends(resp, alpha=0.5, range=rng) for resp, rng in cases]
    for a, b in zip(one, many, strict=True):
        assert a.frame.equals(b.frame) and a.metadata == b.metadata
    assert len(one[0]) > 0


def test_a_plan_beyond_the_segment_limit_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    """The predicted blends pair every two candidates of different durations: past MAX_SEGMENTS
    the plan says so, with what would shrink the candidates (exit 2), before allocating them."""
    import toolkit.design.graph as graph_module

    monkeypatch.setattr(graph_module, "MAX_SEGMENTS", 500)  # 327 measured, 805 with them
    resp = synthetic_response(np.arange(-20.0, 20.5, 1.0), durations_ms=[1, 2, 5])
    with pytest.raises(UsageError, match=r"with the predicted blends.*MAX_SEGMENTS"):
        plan_blends(resp, alpha=0.5, range=100)
