"""Tests of toolkit.controller: the table's schema and validation, and the reference pulse."""

from __future__ import annotations

import copy
import json
import struct
import warnings
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest

from toolkit.condition import max_pulses
from toolkit.controller import (
    EXHAUSTIVE_BEYOND,
    INT32_MAX,
    INT32_MIN,
    MAX_TORQUE,
    SCHEMA_FILE,
    ControllerTable,
    agreement_errors,
    agreement_window,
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
        "provenance": {"input_sha256": "0" * 64, "toolkit_version": "0.0.0", "options": {}},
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


# --- tests written against surviving mutants (make mutate; docs/mutants.md) ----------------------


def test_an_error_at_the_first_node_is_padded_to_its_bracket() -> None:
    """e = d_1 lies in the first bracket (weight 0): node 1's samples padded to the bracket's
    length, not node 1 alone (the rule for e < d_1)."""
    table = ControllerTable(make_doc([(-10, [-3.0]), (-4, [-2.0, -2.0]), (0, []), (10, [3.0])]))
    assert pulse(table, -10).tolist() == [-3.0, 0.0]
    assert pulse(table, -11).tolist() == [-3.0]


def test_no_fused_multiply_add() -> None:
    """torque = Q_j + round32(w * round32(Q_j+1 - Q_j)): the product is rounded before the sum.

    Random samples make the fused (one rounding) result differ on many of them; the reference
    must give the three-rounding bits on every one.
    """
    rng = np.random.default_rng(13)
    q0 = [float(v) for v in rng.uniform(-20, 20, 64).astype(np.float32)]
    q1 = [float(v) for v in rng.uniform(-20, 20, 64).astype(np.float32)]
    table = ControllerTable(make_doc([(1, q0), (41, q1)], deadzone=0, range_=40))
    fused_differs = 0
    for e in range(1, 41):
        got = pulse(table, e)
        want = np.asarray(_reference_by_hand([(1, q0), (41, q1)], 0, e), dtype=np.float32)
        assert np.array_equal(got.view(np.uint32), want.view(np.uint32)), e
        w = np.float64(_f32(_f32(e - 1) / _f32(40)))
        diff = (np.float32(q1) - np.float32(q0)).astype(np.float64)
        fused = (np.float64(q0) + w * diff).astype(np.float32)
        fused_differs += int(np.sum(fused != want))
    assert fused_differs > 0


def test_pulses_and_trailing_zeros(hand: ControllerTable) -> None:
    from toolkit.controller import pulses, strip_trailing_zeros

    got = pulses(hand, [0, 7, -7, np.int64(4)])
    assert [p.tolist() for p in got] == [[], [2.5, 1.5], [-2.5, -1.5], [2.0, 0.0]]
    assert pulses(hand, []) == []
    assert strip_trailing_zeros(np.array([2.0, 0.0])).tolist() == [2.0]
    assert strip_trailing_zeros(np.array([0.0, 1.0, 0.0, 2.0, 0.0, 0.0])).tolist() == [
        0.0, 1.0, 0.0, 2.0,
    ]  # fmt: skip
    assert strip_trailing_zeros(np.array([1.0, 2.0])).tolist() == [1.0, 2.0]
    assert strip_trailing_zeros(np.zeros(3)).tolist() == []
    assert strip_trailing_zeros(np.zeros(0)).tolist() == []


def test_float32_helpers() -> None:
    from toolkit.controller import float32_list, is_float32

    out = float32_list([0.1, -2.5, 3])
    assert out == [float(np.float32(0.1)), -2.5, 3.0]
    assert all(type(v) is float for v in out)
    assert float32_list(np.array([], dtype=np.float64)) == []
    assert is_float32(0.5) and is_float32(-3.0) and is_float32(float(np.float32(0.1)))
    assert not is_float32(0.1)
    assert not is_float32(float("inf")) and not is_float32(float("nan"))
    with np.errstate(over="ignore"):  # the cast of 1e39 to float32 overflows to inf
        assert not is_float32(1e39)


def test_canonical_json_and_its_hash(hand: ControllerTable, tmp_path: Path) -> None:
    import hashlib

    from toolkit.controller import TableDocument, canonical_json, table_sha256

    path = tmp_path / "controller.json"
    hand.write(path)
    assert canonical_json(hand) == path.read_bytes()
    assert canonical_json(hand).endswith(b"}\n")
    assert table_sha256(hand) == hashlib.sha256(path.read_bytes()).hexdigest()
    assert table_sha256(load_controller(path)) == table_sha256(hand)

    class Result(TableDocument):
        def __init__(self, table: ControllerTable) -> None:
            self.table = table

    result = Result(hand)
    assert result.to_dict() == hand.to_dict()
    assert result.to_json().encode() == canonical_json(hand)
    result.write(tmp_path / "again.json")
    assert (tmp_path / "again.json").read_bytes() == path.read_bytes()


def test_the_table_owns_its_data() -> None:
    doc = make_doc(HAND)
    table = ControllerTable(doc, file="here.json")
    assert table.file == "here.json"
    doc["nodes"][0]["torque"][0] = 99.0  # the caller's document changes afterwards
    doc["certificate"]["lhs"][0] = 1.0
    assert table.to_dict()["nodes"][0]["torque"][0] == -3.0
    assert table.certificate["lhs"][0] is None
    with pytest.raises(ValueError, match="read-only"):
        table.torques[0][0] = 1.0
    assert table.displacements.dtype == np.int64
    assert table.capacity == 2
    assert ControllerTable(make_doc([(-4, [-1.0]), (4, [1.0, 1.0, 1.0])])).capacity == 3


def test_nodes_frame_columns() -> None:
    doc = make_doc(HAND)
    doc["nodes"][3].update(amplitude=2.0, duration=0.001)
    frame = ControllerTable(doc).nodes_frame()
    assert list(frame.columns) == ["node", "displacement", "amplitude", "duration", "samples"]
    assert frame["node"].tolist() == [1, 2, 3, 4, 5]
    assert frame["displacement"].tolist() == [-10, -4, 0, 4, 10]
    assert frame["samples"].tolist() == [2, 1, 0, 1, 2]
    assert frame["amplitude"].iloc[3] == 2.0 and frame["duration"].iloc[3] == 0.001
    assert frame["amplitude"].isna().sum() == 4 and frame["duration"].isna().sum() == 4


def _out_of_sample(doc: dict) -> dict:
    """A schema-valid out-of-sample certificate of a :func:`make_doc` document."""
    n = len(doc["certificate"]["displacement"])
    return {
        "statistics": "raw",
        "design_deadzone": doc["deadzone"],
        "deadzone": doc["deadzone"],
        "displacement": list(doc["certificate"]["displacement"]),
        "lhs": [None] * n,
        "lower": [None] * n,
        "upper": [None] * n,
        "n": [None] * n,
        "shape_id": [None] * n,
        "worst": None,
        "worst_displacement": None,
        "broken": [],
        "input_sha256": "0" * 64,
    }


def _doc_with(mutate) -> dict:
    doc = make_doc(HAND)
    mutate(doc)
    return doc


@pytest.mark.parametrize(
    "mutate",
    [
        lambda d: d["nodes"][3].update(amplitude=2.0, duration=0.001),  # rectangular, 1 sample
        lambda d: d["nodes"][4].update(amplitude=3.0, duration=0.002),
        lambda d: d["nodes"][2].update(amplitude=0.0, duration=0.003),  # zero pulse, no samples
        lambda d: d["nodes"][2].update(amplitude=7.0, duration=0.0),
        lambda d: d["nodes"][2].update(torque=[0.0, 0.0], amplitude=0.0, duration=0.002),
        lambda d: d["nodes"][3].update(torque=[0.1], amplitude=0.1, duration=0.001),  # float32
        lambda d: d["nodes"][3].update(amplitude=2.0, duration=None),  # half-described: no check
        lambda d: d["nodes"][3].update(amplitude=None, duration=0.001),
        # a duration within the tolerance (1e-6 sample periods, inclusive) of a whole sample count
        lambda d: d["nodes"][2].update(amplitude=5.0, duration=1e-6 * PERIOD),
        lambda d: d["nodes"][0].update(torque=[MAX_TORQUE, -MAX_TORQUE, -3.0]),  # the bound
        lambda d: d.update(out_of_sample=_out_of_sample(d)),
    ],
)
def test_valid_tables(mutate) -> None:
    ControllerTable(_doc_with(mutate))


@pytest.mark.parametrize(
    "mutate, where, message",
    [
        (lambda d: d["nodes"][2].update(amplitude=0.0, duration=0.001, torque=[1.0]),
         "nodes/2/torque", "torque samples do not describe the rectangular pulse amplitude x "
         "duration"),
        (lambda d: d["nodes"][3].update(amplitude=2.0, duration=0.002), "nodes/3/torque",
         "torque samples do not describe the rectangular pulse amplitude x duration"),
        (lambda d: d["nodes"][3].update(amplitude=2.0, duration=0.0), "nodes/3/torque",
         "torque samples do not describe the rectangular pulse amplitude x duration"),
        (lambda d: d["nodes"][1].update(displacement=-10), "nodes/1/displacement",
         "node displacements must increase strictly (-10 then -10)"),
        (lambda d: d["nodes"][1].update(displacement=-20), "nodes/1/displacement",
         "node displacements must increase strictly (-10 then -20)"),
        (lambda d: d["nodes"][2].update(displacement=-7), "nodes/2/displacement",
         "node displacements must increase strictly (-4 then -7)"),
        (lambda d: d["nodes"][1].update(torque=[1.0, float("nan")]), "nodes/1/torque/1",
         "nan is not a finite number"),
        (lambda d: d["nodes"][1].update(torque=[float("-inf")]), "nodes/1/torque/0",
         "-inf is not a finite number"),
        (lambda d: d["nodes"][1].update(torque=[float(np.nextafter(MAX_TORQUE, np.inf))]),
         "nodes/1/torque/0",
         "schema violation: 8.507059173023463e+37 is greater than the maximum of "
         "8.507059173023462e+37"),
        (lambda d: d["nodes"][1].update(torque=[-float(np.finfo(np.float32).max)]),
         "nodes/1/torque/0",
         "schema violation: -3.4028234663852886e+38 is less than the minimum of "
         "-8.507059173023462e+37"),  # a float32 value, but blends of it would overflow
        (lambda d: d["nodes"][4].update(torque=[2**126 + 1]), "nodes/4/torque/0",
         "schema violation: 85070591730234615865843651857942052865 is greater than the maximum "
         "of 8.507059173023462e+37"),  # an integer just above the bound
        (lambda d: d.update(out_of_sample={**_out_of_sample(d), "displacement": [0]}),
         "out_of_sample/displacement",
         "certificate must list every integer displacement in [-12, 12]"),
        (lambda d: d.update(schema_version=2, alpha=1.5), "alpha",  # the first error by path
         "schema violation: 1.5 is greater than or equal to the maximum of 1"),
    ],
)  # fmt: skip
def test_invalid_tables_say_what_and_where(mutate, where: str, message: str) -> None:
    with pytest.raises(DataError) as err:
        ControllerTable(_doc_with(mutate), file="t.json")
    assert err.value.column == where
    assert err.value.file == "t.json"
    assert err.value.message == message


def test_files_that_are_not_controller_tables(tmp_path: Path, experiments_file: Path) -> None:
    from toolkit.artefacts import WrongArtefactError

    with pytest.raises(DataError) as err:
        load_controller(tmp_path)
    assert err.value.message == "a folder, not a controller table (JSON)"
    assert err.value.file == str(tmp_path)
    binary = tmp_path / "controller.json"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(DataError) as err:
        load_controller(binary)
    assert err.value.message == "not JSON (not UTF-8 text)" and err.value.file == str(binary)
    binary.write_text("{not json")
    with pytest.raises(DataError) as err:
        load_controller(binary)
    assert err.value.message.startswith("not JSON (") and err.value.file == str(binary)
    binary.write_text("[1, 2]")
    with pytest.raises(DataError) as err:
        load_controller(binary)
    assert err.value.message == "not a controller document (expected a JSON object)"
    assert err.value.file == str(binary)
    with pytest.raises(WrongArtefactError, match="experiments log") as wrong:
        load_controller(experiments_file)  # Parquet: not UTF-8
    assert wrong.value.exit_code == 2 and str(experiments_file) in str(wrong.value)
    csv = tmp_path / "log.csv"
    csv.write_text("amplitude,duration\n1.0,0.001\n")
    with pytest.raises(WrongArtefactError, match="CSV file") as wrong:
        load_controller(csv)  # UTF-8, not JSON
    assert str(csv) in str(wrong.value)


def test_usage_errors_name_the_type(hand: ControllerTable) -> None:
    with pytest.raises(UsageError, match="error_counts must be an integer, not float"):
        pulse(hand, 1.5)
    with pytest.raises(UsageError, match="error_counts must be an integer, not bool"):
        pulse(hand, True)
    with pytest.raises(UsageError, match="a JSON path, not float"):
        as_controller(1.5)
    with pytest.raises(UsageError, match="not list"):
        as_controller([1, 2])


# --- found by fuzzing (fuzz/corpus/controller/seed-awkward.json, seed-wide.json) -----------------
def test_blends_of_torques_at_the_bound_stay_finite_and_within_their_nodes() -> None:
    """Torques near the float32 maximum made blends overflow to inf, and 0 * inf a NaN exactly at
    a node, whose sign differs between x86 and ARM; the schema's bound (:data:`MAX_TORQUE`) keeps
    every blend finite. Every error of a bracket between -2**126 and 2**126 N·m, without a
    warning: finite, within a rounding of its nodes, node 1's samples exactly at node 1."""
    big = MAX_TORQUE
    table = ControllerTable(make_doc([(-30, [-big, big]), (-10, [big, -big])]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        blends = np.array([pulse(table, e) for e in range(-30, -10)])
    assert blends.dtype == np.float32 and blends.shape == (20, 2)
    assert np.isfinite(blends).all()
    assert np.abs(blends).max() <= big * (1 + 2**-22)
    assert blends[0].tolist() == [-big, big]  # at d_1: w = 0, the node exactly
    assert (np.diff(blends[:, 0]) > 0).all() and (np.diff(blends[:, 1]) < 0).all()
    assert blends[10].tolist() == [0.0, 0.0]  # w = 1/2 of 2**127: -2**126 + 2**126


def test_agreement_errors_take_every_integer_out_to_the_outermost_node() -> None:
    table = ControllerTable(make_doc(HAND))  # range 12, nodes within ±10
    assert agreement_window(table, 50) == (62, 62)
    assert agreement_errors(table, 50) == [*range(-62, 63), INT32_MIN, INT32_MAX]
    out = ControllerTable(make_doc([(-300, [1.0]), (0, []), (4100, [2.0])]))  # 4088 beyond
    assert agreement_errors(out, 50) == [*range(-4150, 4151), INT32_MIN, INT32_MAX]


def test_agreement_errors_sample_the_brackets_of_nodes_far_beyond_the_range() -> None:
    """Nodes at ±2**23: every integer would be 2**24 errors (verify's static check took 13
    minutes, the C export's vectors 9 minutes and 540 MB)."""
    far = 2**23
    table = ControllerTable(make_doc([(-far, [1.5]), (-4, [-2.0]), (0, []), (far, [3.0])]))
    every, span = agreement_window(table, 50)
    assert (every, span) == (12 + 50 + EXHAUSTIVE_BEYOND, far + 50)
    errors = agreement_errors(table, 50)
    assert errors[-2:] == [INT32_MIN, INT32_MAX]
    inner = errors[:-2]
    assert inner == sorted(set(inner)) and inner[0] == -span and inner[-1] == span
    assert set(range(-every, every + 1)) <= set(inner)
    for node in (-far, far):
        assert set(range(node - 50, node + 51)) & set(range(-span, span + 1)) <= set(inner)
    assert len(inner) < 2 * every + 1 + 4 * (101 + EXHAUSTIVE_BEYOND)
    gaps = np.diff(inner)
    assert gaps.max() <= far // (EXHAUSTIVE_BEYOND - 1) + 1  # spread evenly between nodes


FUZZ_TABLES = Path(__file__).resolve().parents[1] / "fuzz" / "corpus" / "controller"


@pytest.mark.parametrize(
    ("name", "where", "message"),
    [
        # each a traceback before: OverflowError (export --dac-bits), ValueError (round(NaN)),
        # OverflowError (np.asarray of the integer), RecursionError (copy.deepcopy)
        ("regress-pulse-period-infinity.json", "pulse_period", "inf is not a finite number"),
        ("regress-sample-period-nan.json", "sample_period", "nan is not a finite number"),
        (
            "regress-torque-400-digit-integer.json",
            "nodes/0/torque/0",
            "an integer beyond the float64 range",
        ),
        (
            "regress-nested-600-deep.json",
            "provenance/options/deep/" + "/".join(["0"] * 62),  # the 65th level
            "nested more than 64 levels deep",
        ),
    ],
)
def test_numbers_json_allows_but_no_table_holds_are_data_errors(
    name: str, where: str, message: str
) -> None:
    """Found by fuzzing: Python's json reads NaN, Infinity, 1e400 and integers of any size, and
    the schema's bounds let NaN and Infinity pass.

    The messages name the file: kills ``x__check_numbers__mutmut_7``, ``_10``, ``_33``, ``_36``,
    ``_50``, ``_53`` (``file=None`` or left out) and ``x_validate_controller__mutmut_2`` (the
    check called without the file).
    """
    with pytest.raises(DataError) as err:
        load_controller(FUZZ_TABLES / name)
    assert err.value.column == where
    assert err.value.file == str(FUZZ_TABLES / name)
    assert err.value.message == message


def test_non_finite_numbers_anywhere_in_the_document_are_refused() -> None:
    doc = make_doc(HAND)
    doc["certificate"]["worst"] = float("-inf")
    with pytest.raises(DataError, match="-inf is not a finite number") as err:
        ControllerTable(doc)
    assert err.value.column == "certificate/worst"
    doc = make_doc(HAND)
    doc["provenance"]["options"] = {"deep": json.loads("[" * 62 + "]" * 62)}
    ControllerTable(doc)  # the innermost list at level 64: still a table
    doc["provenance"]["options"] = {"deep": json.loads("[" * 63 + "]" * 63)}
    with pytest.raises(DataError, match="nested more than 64 levels deep"):
        ControllerTable(doc)
    doc = make_doc(HAND)
    doc["nodes"][1]["torque"] = [float("nan")]
    with pytest.raises(DataError, match="nan is not a finite number") as err:  # a torque sample
        ControllerTable(doc)
    assert err.value.column == "nodes/1/torque/0"


def test_number_refusals_name_a_top_level_key_in_full() -> None:
    """The JSON path loses only its leading slash: a key starting with X keeps its X (kills
    ``x__check_numbers__mutmut_14``, ``_40``, ``_59``, ``lstrip("XX/XX")``). The number check runs
    before the schema, so it names the key the schema would refuse as unexpected."""
    cases = [
        (float("nan"), "Xtra", "nan is not a finite number"),
        (2**1024, "Xtra", "an integer beyond the float64 range"),
        (json.loads("[" * 65 + "]" * 65), "Xtra/" + "/".join(["0"] * 64),
         "nested more than 64 levels deep"),
    ]  # fmt: skip
    for value, where, message in cases:
        doc = make_doc(HAND)
        doc["Xtra"] = value
        with pytest.raises(DataError) as err:
            ControllerTable(doc, file="x.json")
        assert (err.value.message, err.value.column, err.value.file) == (message, where, "x.json")


def test_integers_that_round_to_a_finite_float64_are_numbers() -> None:
    """Up to 2**1024 - 2**970 an integer rounds to a finite float64 (the largest, 2**1024 -
    2**971, or below); from there it rounds to 2**1024 and overflows. The check was
    ``abs(value) > 2**1023`` and refused 2**1023 + 1 as beyond the float64 range."""
    doc = make_doc(HAND)
    edge = 2**1024 - 2**970 - 1
    doc["provenance"]["options"] = {"a": 2**1023, "b": -(2**1023), "c": 2**1023 + 1, "d": edge}
    assert ControllerTable(doc).provenance["options"]["d"] == edge
    for big in (2**1024, -(2**1024), 2**1024 - 2**970, -(2**1024 - 2**970)):
        doc["provenance"]["options"] = {"big": big}
        with pytest.raises(DataError) as err:
            ControllerTable(doc)
        assert err.value.message == "an integer beyond the float64 range"
        assert err.value.column == "provenance/options/big"


def test_json_too_deep_for_the_parser(tmp_path: Path) -> None:
    """JSON nested deeper than Python's recursion limit (json.loads raises RecursionError): a
    DataError with its message and the file. Kills ``x_load_controller__mutmut_43`` ..
    ``_50`` (the message None, missing, or changed; the file None, missing or ``"None"``)."""
    path = tmp_path / "controller.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(DataError) as err:
        load_controller(path)
    assert err.value.message == "not a controller document (JSON nested too deeply)"
    assert err.value.file == str(path)
    assert str(path) in str(err.value)


def test_agreement_errors_by_hand_around_an_inner_node_far_out() -> None:
    """Nodes at -4, 0, 100000 and 2**23, range 12, margin 50: every = 12 + 50 + 4096 = 4158,
    span = 2**23 + 50. Below -every only the spread errors between -span and the node at -4
    (kills ``x_agreement_errors__mutmut_19``, ``+span`` for ``-span``, which drops them); the
    exhaustive part ends at every (kills ``_31``, every + 1 taken); the node at 100000 takes
    100000 ± 50 and not 100051 (kills ``_43``). 4159 and 100051 lie on no spread error (the
    brackets [0, 100000] and [100000, 2**23] are spread 24.4 and 2024 counts apart)."""
    far = 2**23
    table = ControllerTable(make_doc([(-4, [-2.0]), (0, []), (100_000, [1.0]), (far, [3.0])]))
    assert agreement_window(table, 50) == (4158, far + 50)
    errors = agreement_errors(table, 50)
    assert errors[-2:] == [INT32_MIN, INT32_MAX]
    inner = errors[:-2]
    assert inner[:3] == [-(far + 50), -8386609, -8384561]  # rint(linspace(-span, -4, 4096))
    below = [e for e in inner if e < -4158]
    assert len(below) == 4093 and max(np.diff(below)) == 2049
    taken = set(inner)
    assert {4158, -4158, 99_950, 100_050} <= taken
    assert not {4159, -4159, 99_949, 100_051} & taken


def test_agreement_errors_of_a_margin_that_leaves_no_window() -> None:
    """A margin below -max(range, outermost node) leaves no error to check but the int32
    extremes, whether the nodes lie near the range or far beyond it (kills
    ``x_agreement_errors__mutmut_59``: ``|`` for ``&`` kept the spread errors in [span, -span])."""
    near = ControllerTable(make_doc(HAND))
    assert agreement_window(near, -100) == (-88, -88)
    assert agreement_errors(near, -100) == [INT32_MIN, INT32_MAX]
    far = 2**23
    table = ControllerTable(make_doc([(-4, [-2.0]), (0, []), (far, [3.0])]))
    assert agreement_window(table, -(far + 100)) == (12 - far - 100 + EXHAUSTIVE_BEYOND, -100)
    assert agreement_errors(table, -(far + 100)) == [INT32_MIN, INT32_MAX]


def _schema_valid(doc: Any) -> tuple[bool, bool]:
    """Whether jsonschema (the reference) and the compiled validator accept a document."""
    import fastjsonschema
    import jsonschema

    from toolkit.controller import _fast_validator, _schema

    reference = jsonschema.Draft202012Validator(_schema()).is_valid(doc)
    try:
        _fast_validator()(doc)
    except fastjsonschema.JsonSchemaValueException:
        return reference, False
    return reference, True


def test_the_compiled_schema_accepts_exactly_what_jsonschema_accepts() -> None:
    """fastjsonschema decides validity on load (20 times faster); jsonschema, the reference,
    words the errors. Over the fuzz corpus and 300 single-value edits of its tables (values of
    every JSON type, bools where numbers belong, keys added and removed) both agree."""
    import random

    rng = random.Random(0)
    values = (True, False, None, "x", "", -1, 0, 1.5, 2**31, -(2**63), 1e300, [], {}, [1], {"a": 1})
    docs = []
    for path in sorted(FUZZ_TABLES.glob("*.json")):
        try:
            docs.append(json.loads(path.read_text(encoding="utf-8")))
        except (ValueError, RecursionError):
            continue
    from toolkit.controller import _check_numbers

    def shallow(doc: Any) -> bool:  # what validate_controller gives the schema at all
        try:
            _check_numbers(doc, None)
        except DataError:
            return False
        return True

    docs = [d for d in docs if shallow(d)]
    tables = [d for d in docs if isinstance(d, dict) and "nodes" in d]
    edits = []
    for _ in range(300):
        doc = copy.deepcopy(rng.choice(tables))
        where: Any = doc
        while True:  # walk down, stopping at each level with probability 1/3
            keys = list(where) if isinstance(where, dict) else list(range(len(where)))
            if not keys:
                break
            key = rng.choice(keys)
            if not isinstance(where[key], dict | list) or rng.random() < 1 / 3:
                op = rng.random()
                if op < 0.15 and isinstance(where, dict):
                    del where[key]
                elif op < 0.25 and isinstance(where, dict):
                    where["extra_key"] = 1
                else:
                    where[key] = rng.choice(values)
                break
            where = where[key]
        edits.append(doc)
    verdicts = [_schema_valid(d) for d in docs + edits if shallow(d)]
    assert all(a == b for a, b in verdicts), [i for i, (a, b) in enumerate(verdicts) if a != b]
    assert 20 < sum(a for a, _ in verdicts) < len(verdicts) - 100  # both outcomes plentiful
