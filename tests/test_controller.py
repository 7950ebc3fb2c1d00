"""Tests of toolkit.controller: the table's schema and validation, and the reference pulse."""

from __future__ import annotations

import copy
import json
import struct
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from toolkit.condition import max_pulses
from toolkit.controller import (
    INT32_MAX,
    INT32_MIN,
    SCHEMA_FILE,
    ControllerTable,
    as_controller,
    load_controller,
    pulse,
)
from toolkit.errors import DataError, MissingFileError, UsageError

PERIOD = 1e-3


def make_doc(
    nodes: list[tuple[int, list[float]]], *, deadzone: int = 1, range_: int = 12, alpha=0.5
) -> dict:
    """A schema-valid controller document around given nodes (certificate left empty)."""
    n = 2 * range_ + 1
    empty = [None] * n
    return {
        "schema_version": 1,
        "alpha": alpha,
        "range": range_,
        "deadzone": deadzone,
        "max_pulses": max_pulses(alpha, deadzone, range_),
        "sample_period": PERIOD,
        "pulse_period": 0.1,
        "statistics": "raw",
        "nodes": [
            {
                "displacement": d,
                "torque": [float(np.float32(t)) for t in q],
                "amplitude": None,
                "duration": None,
            }
            for d, q in nodes
        ],
        "certificate": {
            "statistics": "raw",
            "between": "linear",
            "alpha": alpha,
            "deadzone": deadzone,
            "displacement": list(range(-range_, range_ + 1)),
            "lhs": empty,
            "lower": empty,
            "upper": empty,
            "amplitude": empty,
            "duration": empty,
            "evidence": empty,
            "worst": None,
            "worst_displacement": None,
        },
        "provenance": {"input_sha256": "0" * 64, "toolkit_version": "test", "options": {}},
    }


HAND = [(-10, [-3.0, -3.0]), (-4, [-2.0]), (0, []), (4, [2.0]), (10, [3.0, 3.0])]


@pytest.fixture
def hand() -> ControllerTable:
    return ControllerTable(make_doc(HAND))


def test_schema_file_is_valid_json_schema() -> None:
    jsonschema.Draft202012Validator.check_schema(json.loads(SCHEMA_FILE.read_text()))


def test_deadzone_bracket_and_ends(hand: ControllerTable) -> None:
    for e in (-1, 0, 1):
        out = pulse(hand, e)
        assert out.dtype == np.float32 and out.size == 0
    np.testing.assert_array_equal(pulse(hand, 2), [1.0])  # w = 1/2 of node 4 (the zero node)
    np.testing.assert_array_equal(pulse(hand, -2), [-1.0])  # -2 + 1/2 (0 - -2)
    np.testing.assert_array_equal(pulse(hand, 7), [2.5, 1.5])  # shorter pulse padded with 0
    np.testing.assert_array_equal(pulse(hand, -7), [-2.5, -1.5])
    np.testing.assert_array_equal(pulse(hand, 4), [2.0, 0.0])  # at a node: w = 0, padded
    np.testing.assert_array_equal(pulse(hand, -4), [-2.0])  # bracket [-4, 0): length 1
    np.testing.assert_array_equal(pulse(hand, 10), [3.0, 3.0])  # last node alone
    for e in (11, 1000, INT32_MAX, 2**40):
        np.testing.assert_array_equal(pulse(hand, e), [3.0, 3.0])
    for e in (-10, -11, -1000, INT32_MIN, -(2**40)):
        np.testing.assert_array_equal(pulse(hand, e), [-3.0, -3.0])
    assert hand.pulse(np.int64(7)).tolist() == [2.5, 1.5]
    out = pulse(hand, 10)
    out[0] = 99.0  # the caller's copy, not the table
    assert pulse(hand, 10)[0] == 3.0


def test_int32_deadzone_extremes() -> None:
    big = ControllerTable(make_doc(HAND, deadzone=11, range_=12))
    assert pulse(big, INT32_MIN).tolist() == [-3.0, -3.0]
    assert pulse(big, -11).size == 0 and pulse(big, 11).size == 0
    assert pulse(big, 12).tolist() == [3.0, 3.0]


@pytest.mark.parametrize("bad", [1.5, "3", True, None])
def test_error_must_be_an_integer(hand: ControllerTable, bad) -> None:
    with pytest.raises(UsageError):
        pulse(hand, bad)


def _f32(x: float) -> float:
    return struct.unpack("f", struct.pack("f", x))[0]


def _reference_by_hand(nodes, deadzone: int, e: int) -> list[float]:
    if -deadzone <= e <= deadzone:
        return []
    if e < nodes[0][0]:
        return [_f32(v) for v in nodes[0][1]]
    if e >= nodes[-1][0]:
        return [_f32(v) for v in nodes[-1][1]]
    j = max(i for i, (d, _) in enumerate(nodes) if d <= e)
    (d0, q0), (d1, q1) = nodes[j], nodes[j + 1]
    w = _f32(_f32(e - d0) / _f32(d1 - d0))
    n = max(len(q0), len(q1))
    q0 = [_f32(v) for v in q0] + [0.0] * (n - len(q0))
    q1 = [_f32(v) for v in q1] + [0.0] * (n - len(q1))
    return [_f32(a + _f32(w * _f32(b - a))) for a, b in zip(q0, q1, strict=True)]


def test_float32_arithmetic_is_bit_exact_on_every_error() -> None:
    rng = np.random.default_rng(11)
    nodes = [
        (-151, list(rng.uniform(-20, -9, 9))),
        (-37, [-13.7] * 5),
        (-3, [-8.1]),
        (0, []),
        (1, [7.3] * 3),
        (17, list(rng.uniform(5, 12, 3))),
        (134, [19.9] * 5),
    ]
    table = ControllerTable(make_doc(nodes, deadzone=0, range_=140))
    lerp_differs = 0
    for e in range(-190, 191):
        got = pulse(table, e)
        want = np.asarray(_reference_by_hand(nodes, 0, e), dtype=np.float32)
        assert got.shape == want.shape, e
        assert np.array_equal(got.view(np.uint32), want.view(np.uint32)), e
        # the other interpolation order gives other bits on some errors: the order is a contract
        if 0 < e < 134 and e not in (1, 17):
            j = max(i for i, (d, _) in enumerate(nodes) if d <= e)
            (d0, q0), (d1, q1) = nodes[j], nodes[j + 1]
            w = _f32(_f32(e - d0) / _f32(d1 - d0))
            n = max(len(q0), len(q1))
            a = [_f32(v) for v in q0] + [0.0] * (n - len(q0))
            b = [_f32(v) for v in q1] + [0.0] * (n - len(q1))
            other = [_f32(_f32(_f32(1 - w) * x) + _f32(w * y)) for x, y in zip(a, b, strict=True)]
            lerp_differs += int(other != list(want))
    assert lerp_differs > 0


def test_round_trip_and_float32_storage(tmp_path: Path) -> None:
    doc = make_doc([(-5, [-0.1, -0.1]), (0, []), (5, [0.1])])
    doc["nodes"][0]["torque"] = [-0.1, -0.1]  # not float32-exact: read as float32(-0.1)
    table = ControllerTable(doc)
    assert table.torques[0].dtype == np.float32 and table.torques[0][0] == np.float32(-0.1)
    path = tmp_path / "controller.json"
    table.write(path)
    again = load_controller(path)
    assert again.to_dict() == table.to_dict()
    assert path.read_text().endswith("\n")
    assert as_controller(path).deadzone == table.deadzone
    assert as_controller(doc).range == 12 and as_controller(table) is table
    assert list(again.nodes_frame()["displacement"]) == [-5, 0, 5]
    assert "3 nodes" in repr(again)


def _broken(mutate) -> dict:
    doc = make_doc(HAND)
    mutate(doc)
    return doc


@pytest.mark.parametrize(
    "mutate, where",
    [
        (lambda d: d.pop("alpha"), "(document)"),
        (lambda d: d.update(alpha=1.5), "alpha"),
        (lambda d: d.update(deadzone=-1), "deadzone"),
        (lambda d: d.update(deadzone=12), "deadzone"),
        (lambda d: d.update(max_pulses=2), "max_pulses"),
        (lambda d: d.update(schema_version=2), "schema_version"),
        (lambda d: d["nodes"][1].update(displacement=-20), "nodes/1/displacement"),
        (lambda d: d["nodes"][0].update(torque=["x"]), "nodes/0/torque/0"),
        (lambda d: d["nodes"][3].update(amplitude=2.5, duration=0.001), "nodes/3/torque"),
        (lambda d: d["nodes"][3].update(amplitude=2.0, duration=0.0015), "nodes/3/duration"),
        (lambda d: d["certificate"]["lhs"].pop(), "certificate/lhs"),
        (lambda d: d["certificate"].update(displacement=[0]), "certificate/displacement"),
        (lambda d: d["provenance"].update(input_sha256="abc"), "provenance/input_sha256"),
        (lambda d: d.update(extra=1), "(document)"),
    ],
)
def test_invalid_tables_are_data_errors(mutate, where: str, tmp_path: Path) -> None:
    doc = _broken(mutate)
    path = tmp_path / "controller.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(DataError) as err:
        load_controller(path)
    assert err.value.file == str(path)
    assert err.value.column == where
    assert err.value.exit_code == 2


def test_unreadable_files(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(DataError, match="not JSON"):
        load_controller(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(DataError, match="JSON object"):
        load_controller(bad)
    with pytest.raises(MissingFileError, match=r"missing\.json: no such file"):
        load_controller(tmp_path / "missing.json")


def test_documents_are_copied(hand: ControllerTable) -> None:
    doc = hand.to_dict()
    doc["nodes"][0]["torque"][0] = 0.0
    assert hand.to_dict()["nodes"][0]["torque"][0] == -3.0
    cert = hand.certificate
    cert["lhs"].append(1)
    assert len(hand.certificate["lhs"]) == 25
    assert copy.deepcopy(hand.provenance) == hand.provenance
