"""Structure-aware mutators for libFuzzer (atheris ``custom_mutator``): Parquet tables and JSON.

Flipping bytes of a Parquet file mostly gives "not a Parquet file", and flipping bytes of JSON
mostly "not JSON": the readers' checks behind the parser are never reached. So when the input
parses, these mutators decode it, change a few values, types, columns, rows or metadata of the
decoded document, and encode it again (a valid file with a few odd values in it); one call in
eight, and every input that does not parse, gets libFuzzer's own byte mutation
(``atheris.Mutate``) instead, so the parsers are fuzzed too.

Every choice comes from an ``atheris.FuzzedDataProvider`` over bytes drawn from libFuzzer's seed,
so a mutation is reproducible from it. Only fuzzing needs this module (and atheris); the replay
of the corpora (``tests/test_fuzz.py``) does not.
"""

from __future__ import annotations

import io
import json
import math
import random
from collections.abc import Callable, Sequence
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from fuzz._inert import HOSTILE

__all__ = [
    "Choices",
    "mutate_json",
    "mutate_json_document",
    "mutate_json_value",
    "mutate_parquet",
    "mutate_parquet_table",
]

#: Floats at the edges: zeros, tiny and huge values, float32 limits, the torque bound 2**126 and
#: the float32 number above it, NaN and infinities.
FLOATS = (
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    1e-3,
    1e-6,
    1e-9,
    1e-300,
    5e-324,
    1.1754943508222875e-38,
    2.0**126,
    8.507060187143942e37,
    3.4028234663852886e38,
    3.5e38,
    2.0**24,
    2.0**31,
    2.0**53,
    2.0**63,
    1e300,
    1.7976931348623157e308,
    -1.7976931348623157e308,
    math.nan,
    math.inf,
    -math.inf,
)
#: Integers at the edges of the int32, int64, float32 and schema ranges.
INTS = (
    0,
    1,
    -1,
    2,
    7,
    127,
    -128,
    255,
    2**15,
    2**23,
    2**23 + 1,
    -(2**23) - 1,
    2**24,
    2**31 - 1,
    -(2**31),
    2**31,
    2**32,
    2**53 + 1,
    2**63 - 1,
    -(2**63),
)
#: Strings a reader may trip over, and those that would be code in a generated file.
STRINGS = (
    *("", " ", "0", "-1", "1e400", "nan", "inf", "null", "é", "\x00", "a" * 300, "rig,1"),
    *HOSTILE,
)
#: JSON number tokens Python's json reads as inf, big integers and NaN.
RAW_TOKENS = ("1e400", "-1e400", "NaN", "Infinity", "-Infinity", "-0", "1E+2", "9" * 400)


class Choices:
    """Every choice of a mutation, from a FuzzedDataProvider over bytes drawn from the seed.

    Parameters
    ----------
    seed : int
        libFuzzer's seed for this mutation.
    """

    def __init__(self, seed: int) -> None:
        import atheris

        self.fdp = atheris.FuzzedDataProvider(random.Random(seed).randbytes(512))

    def int(self, low: int, high: int) -> int:
        """An integer in [low, high]."""
        return int(self.fdp.ConsumeIntInRange(low, high))

    def pick(self, items: Sequence[Any]) -> Any:
        """One of the items."""
        return items[self.int(0, len(items) - 1)]

    def chance(self, n: int) -> bool:
        """True one time in n."""
        return self.int(0, n - 1) == 0

    def float(self) -> float:
        """Any finite float."""
        return float(self.fdp.ConsumeRegularFloat())

    def text(self, most: int) -> str:
        """Unicode text of at most ``most`` characters."""
        return str(self.fdp.ConsumeUnicodeNoSurrogates(self.int(0, most)))


def _byte_mutation(data: bytes, max_size: int) -> bytes:
    """libFuzzer's own mutation (only inside a running fuzzer: it waits for libFuzzer else)."""
    import atheris

    return bytes(atheris.Mutate(data, max_size))


# ---------------------------------------------------------------------------------------------
# Values
# ---------------------------------------------------------------------------------------------
def _number_near(value: float | int, c: Choices) -> float | int:
    """A number derived from a value: its neighbours, its negation, a unit slip."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return c.pick((value + 1, value - 1, -value, value * 2, value * 1000, value // 2))
    if not math.isfinite(value):
        return c.pick(FLOATS)
    return c.pick(
        (
            -value,
            value * 1000.0,
            value / 1000.0,
            value * (1 + 1e-7),
            value + 1e-12,
            math.nextafter(value, math.inf),
            float(round(value)),
            value * 2.0,
        )
    )


def _float(value: Any, c: Choices) -> float:
    if isinstance(value, int | float) and c.chance(2):
        return float(_number_near(value, c))
    return c.float() if c.chance(3) else c.pick(FLOATS)


def _int(value: Any, c: Choices) -> int:
    if isinstance(value, int) and not isinstance(value, bool) and c.chance(2):
        return int(_number_near(value, c))
    return int(c.pick(INTS))


def _utf8(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _string(value: Any, others: Sequence[Any], c: Choices, *, utf8: bool = False) -> str:
    """A replacement string; ``utf8``: one that UTF-8 can encode (an Arrow string cell)."""
    strings = [o for o in others if isinstance(o, str)]
    options = [*STRINGS, *(strings[:1] if strings else ())]
    if utf8:
        options = [o for o in options if _utf8(o)]
    if isinstance(value, str) and value:
        options += [value.upper(), value + value[-1], value[:-1], " " + value]
    return c.pick(options) if not c.chance(6) else c.text(40)


def _list(value: Any, element: pa.DataType, c: Choices) -> list[Any] | None:
    items = list(value) if isinstance(value, list) else []
    op = c.int(0, 7)
    if op == 0:
        return None
    if op == 1:
        return []
    if op == 2 and items:
        return items[: c.int(0, len(items) - 1)]
    if op == 3:  # longer, but not beyond what a harness runs (fuzz._limits.LONGEST_LIST)
        return items + items[-1:] * min(c.int(1, 300), max(0, 2000 - len(items)))
    if op == 4 and items:
        return items[::-1]
    if op == 5:
        return [_typed(None, element, items, c) for _ in range(c.int(1, 5))]
    if items:
        k = c.int(0, len(items) - 1)
        items[k] = _typed(items[k], element, items, c)
    return items


def _typed(value: Any, type_: pa.DataType, others: Sequence[Any], c: Choices) -> Any:
    """An interesting value of an Arrow type (None one time in eight)."""
    if c.chance(8):
        return None
    if pa.types.is_dictionary(type_):
        type_ = type_.value_type
    if pa.types.is_floating(type_):
        return _float(value, c)
    if pa.types.is_integer(type_):
        return _int(value, c)
    if pa.types.is_boolean(type_):
        return not value if isinstance(value, bool) else c.chance(2)
    if pa.types.is_string(type_) or pa.types.is_large_string(type_):
        return _string(value, others, c, utf8=True)
    if pa.types.is_list(type_) or pa.types.is_large_list(type_):
        return _list(value, type_.value_type, c)
    return None


# ---------------------------------------------------------------------------------------------
# JSON documents
# ---------------------------------------------------------------------------------------------
class Raw(str):
    """A JSON token written as it is (``1e400``, ``NaN``, a 400-digit integer)."""


def _json_scalar(value: Any, c: Choices) -> Any:
    """A replacement for a JSON value: of its own type mostly, of another sometimes."""
    if c.chance(4):
        return c.pick((None, True, False, 0, 1.5, "", "x", [], {}, Raw(c.pick(RAW_TOKENS))))
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        if c.chance(4):  # as a float; an integer beyond the float64 range as the token 1e400
            try:
                return float(value)
            except OverflowError:
                return Raw("1e400" if value > 0 else "-1e400")
        return _int(value, c)
    if isinstance(value, float):
        return _float(value, c)
    if isinstance(value, str):
        return _string(value, (), c)
    if isinstance(value, list):
        items = list(value)
        op = c.int(0, 4)
        if op == 0:
            return []
        if op == 1 and items:
            return items[:-1]
        if op == 2 and items:
            return [*items, items[-1]]
        if op == 3 and len(items) > 1:
            i, j = c.int(0, len(items) - 1), c.int(0, len(items) - 1)
            items[i], items[j] = items[j], items[i]
            return items
        return items[::-1]
    if isinstance(value, dict):
        items = dict(value)
        if items and c.chance(2):
            items.pop(c.pick(sorted(items)))
        else:
            items[c.pick(("x", "shape_id", "lower", "nodes", "schema_version"))] = c.pick(
                (1, None, "a", [])
            )
        return items
    return c.pick((0, "", None))


def mutate_json_value(doc: Any, c: Choices) -> Any:
    """One change to a parsed JSON document: a value replaced, removed or duplicated.

    The place is found by walking down from the top, stopping at each level with probability
    1/3, so top-level keys and nodes are hit as often as the long certificate arrays.

    Parameters
    ----------
    doc : Any
        The document (dicts, lists, numbers, strings, None).
    c : Choices
        The mutation's choices.

    Returns
    -------
    Any
        The mutated document (the same object, changed in place, unless the top is replaced).
    """
    if not isinstance(doc, dict | list) or not doc or c.chance(12):
        return _json_scalar(doc, c)
    parent: Any = doc
    key: Any = c.pick(sorted(doc)) if isinstance(doc, dict) else c.int(0, len(doc) - 1)
    while isinstance(parent[key], dict | list) and parent[key] and not c.chance(3):
        parent = parent[key]
        key = c.pick(sorted(parent)) if isinstance(parent, dict) else c.int(0, len(parent) - 1)
    op = c.int(0, 9)
    if op == 0:  # remove
        del parent[key]
    elif op == 1:  # duplicate
        if isinstance(parent, list):
            parent.insert(key, json.loads(json.dumps(parent[key])))
        else:
            parent[key + "_"] = parent[key]
    else:
        parent[key] = _json_scalar(parent[key], c)
    return doc


def _dumps(doc: Any, c: Choices) -> str:
    raws: list[str] = []

    def hide(value: Any) -> Any:
        if isinstance(value, Raw):
            raws.append(str(value))
            return f"\x00raw{len(raws) - 1}\x00"
        if isinstance(value, dict):
            return {k: hide(v) for k, v in value.items()}
        if isinstance(value, list):
            return [hide(v) for v in value]
        return value

    text = json.dumps(hide(doc), indent=c.pick((None, 2)), sort_keys=c.chance(2))
    for i, raw in enumerate(raws):
        text = text.replace(json.dumps(f"\x00raw{i}\x00"), raw)
    return text


def mutate_json(data: bytes, max_size: int, seed: int) -> bytes:
    """libFuzzer custom mutator of JSON documents (the controller table).

    Parameters
    ----------
    data : bytes
        The input to mutate.
    max_size : int
        The largest output allowed [bytes].
    seed : int
        libFuzzer's seed of this mutation.

    Returns
    -------
    bytes
        The document with one to four values changed (:func:`mutate_json_document`), or
        ``data`` byte-mutated (one call in eight, and when it does not parse).
    """
    c = Choices(seed)
    out = None if c.chance(8) else mutate_json_document(data, max_size, c)
    return out if out is not None else _byte_mutation(data, max_size)


def mutate_json_document(data: bytes, max_size: int, c: Choices) -> bytes | None:
    """The structure-aware half of :func:`mutate_json`: None when ``data`` is no JSON or the
    mutant would exceed ``max_size`` (libFuzzer's byte mutation is used then).

    Parameters
    ----------
    data : bytes
        The input to mutate.
    max_size : int
        The largest output allowed [bytes].
    c : Choices
        The mutation's choices.

    Returns
    -------
    bytes or None
    """
    try:
        doc = json.loads(data)
        for _ in range(c.int(1, 4)):
            doc = mutate_json_value(doc, c)
        out = _dumps(doc, c).encode("utf-8", "surrogatepass")
    except (ValueError, RecursionError):  # no JSON, or nested too deeply to copy or write
        return None
    return out if len(out) <= max_size else None


# ---------------------------------------------------------------------------------------------
# Parquet tables
# ---------------------------------------------------------------------------------------------
#: Column names of every artefact's contract, for renamed and added columns.
NAMES = (
    "experiment_id",
    "amplitude",
    "duration",
    "initial_position",
    "final_position",
    "torque",
    "position",
    "sample_period",
    "rig",
    "repeats",
    "shape_id",
    "kind",
    "centre",
    "min",
    "max",
    "n",
    "lower",
    "upper",
    "settling_time",
    "direction",
)
#: Types a column may be recast to.
TYPES = (
    pa.float64(),
    pa.float32(),
    pa.int64(),
    pa.int32(),
    pa.int8(),
    pa.uint64(),
    pa.string(),
    pa.large_string(),
    pa.binary(),
    pa.bool_(),
    pa.null(),
    pa.dictionary(pa.int32(), pa.string()),
    pa.list_(pa.float64()),
    pa.list_(pa.float32()),
    pa.list_(pa.int64()),
    pa.large_list(pa.float64()),
    pa.list_(pa.string()),
    pa.timestamp("ms"),
)


def _column_from(values: list[Any], type_: pa.DataType) -> pa.Array:
    try:
        return pa.array(values, type=type_)
    except (pa.ArrowException, TypeError, ValueError, OverflowError):
        return pa.array(values)  # the type the values have now


def _set_cell(table: pa.Table, c: Choices) -> pa.Table:
    if table.num_rows == 0 or table.num_columns == 0:
        return table
    i = c.int(0, table.num_columns - 1)
    type_ = table.schema.field(i).type
    values = table.column(i).to_pylist()
    row = c.int(0, len(values) - 1)
    values[row] = _typed(values[row], type_, values, c)
    return table.set_column(i, table.schema.field(i).name, _column_from(values, type_))


def _set_column(table: pa.Table, c: Choices) -> pa.Table:
    if table.num_rows == 0 or table.num_columns == 0:
        return table
    i = c.int(0, table.num_columns - 1)
    type_ = table.schema.field(i).type
    values = table.column(i).to_pylist()
    value = _typed(values[0], type_, values, c)
    if c.chance(2):
        values = [value] * len(values)  # every row: all null, all the same id, ...
    else:
        values = [_typed(v, type_, values, c) for v in values]
    return table.set_column(i, table.schema.field(i).name, _column_from(values, type_))


def _retype(table: pa.Table, c: Choices) -> pa.Table:
    if table.num_columns == 0:
        return table
    i = c.int(0, table.num_columns - 1)
    column, target = table.column(i), c.pick(TYPES)
    try:
        cast = pc.cast(column, target, safe=False)
    except (pa.ArrowException, NotImplementedError):
        values = column.to_pylist()
        text = [None if v is None else str(v) for v in values]
        cast = pa.array(text, type=pa.string())
    return table.set_column(i, table.schema.field(i).name, cast)


def _columns(table: pa.Table, c: Choices) -> pa.Table:
    names = table.column_names
    op = c.int(0, 3)
    if op == 0 and names:  # drop
        return table.remove_column(c.int(0, len(names) - 1))
    if op == 1 and names:  # rename
        i = c.int(0, len(names) - 1)
        new = c.pick((*NAMES, names[i].upper(), names[i] + " ", ""))
        return table.rename_columns([new if k == i else n for k, n in enumerate(names)])
    if op == 2 and names:  # duplicate under the same or another name
        i = c.int(0, len(names) - 1)
        return table.append_column(c.pick((names[i], c.pick(NAMES))), table.column(i))
    name = c.pick(NAMES)
    type_ = c.pick(TYPES)
    values = [_typed(None, type_, (), c) for _ in range(table.num_rows)]
    return table.append_column(name, _column_from(values, type_))


def _rows(table: pa.Table, c: Choices) -> pa.Table:
    n = table.num_rows
    op = c.int(0, 4)
    if op == 0:
        return table.slice(0, 0)
    if op == 1 and n:
        return table.slice(0, c.int(1, n))
    if op == 2 and n:  # one row twice
        k = c.int(0, n - 1)
        return pa.concat_tables([table, table.slice(k, 1)])
    if op == 3 and n > 1:
        k = c.int(0, n - 1)
        return pa.concat_tables([table.slice(0, k), table.slice(k + 1)])
    return table.take(pa.array(list(range(n))[::-1], type=pa.int64()))


def _metadata(table: pa.Table, c: Choices) -> pa.Table:
    meta = dict(table.schema.metadata or {})
    keys = sorted(k for k in meta if k != b"ARROW:schema")
    if not keys or c.chance(5):
        key = c.pick((b"toolkit.response", b"toolkit.plan", b"x"))
        meta[key] = c.pick((b"{}", b"[]", b"null", b"{", b"\xff", b'{"schema": "plan"}'))
        return table.replace_schema_metadata(meta)
    key = c.pick(keys)
    if c.chance(6):
        del meta[key]
        return table.replace_schema_metadata(meta)
    try:
        doc = json.loads(meta[key])
    except (ValueError, UnicodeDecodeError):
        meta[key] = bytes(c.pick(("{}", "[1]", "")), "utf-8")
        return table.replace_schema_metadata(meta)
    for _ in range(c.int(1, 3)):
        doc = mutate_json_value(doc, c)
    meta[key] = _dumps(doc, c).encode("utf-8", "surrogatepass")
    return table.replace_schema_metadata(meta)


TABLE_MUTATIONS: tuple[Callable[[pa.Table, Choices], pa.Table], ...] = (
    _set_cell,
    _set_cell,
    _set_cell,
    _set_column,
    _retype,
    _columns,
    _rows,
    _metadata,
    _metadata,
)


def _write(table: pa.Table, c: Choices) -> bytes:
    sink = io.BytesIO()
    pq.write_table(
        table,
        sink,
        compression=c.pick(("zstd", "snappy", "none", "gzip")),
        row_group_size=c.pick((None, 1, 2, 3)),
        use_dictionary=c.chance(2),
        data_page_version=c.pick(("1.0", "2.0")),
        version=c.pick(("2.6", "2.4", "1.0")),
        store_schema=not c.chance(4),
        write_statistics=c.chance(2),
    )
    return sink.getvalue()


def mutate_parquet(data: bytes, max_size: int, seed: int) -> bytes:
    """libFuzzer custom mutator of Parquet tables (experiments, responses, plans).

    Parameters
    ----------
    data : bytes
        The input to mutate.
    max_size : int
        The largest output allowed [bytes].
    seed : int
        libFuzzer's seed of this mutation.

    Returns
    -------
    bytes
        The table with one to three cells, columns, types, rows or metadata changed, written
        with other writer options (:func:`mutate_parquet_table`), or ``data`` byte-mutated (one
        call in eight, and when it does not parse).
    """
    c = Choices(seed)
    out = None if c.chance(8) else mutate_parquet_table(data, max_size, c)
    return out if out is not None else _byte_mutation(data, max_size)


def mutate_parquet_table(data: bytes, max_size: int, c: Choices) -> bytes | None:
    """The structure-aware half of :func:`mutate_parquet`: None when pyarrow cannot read
    ``data``, cannot write the mutant, or the mutant would exceed ``max_size``.

    Parameters
    ----------
    data : bytes
        The input to mutate.
    max_size : int
        The largest output allowed [bytes].
    c : Choices
        The mutation's choices.

    Returns
    -------
    bytes or None
    """
    try:
        table = pq.read_table(io.BytesIO(data))
    except Exception:  # pyarrow raises many kinds on a damaged file
        return None
    for _ in range(c.int(1, 3)):
        try:
            table = c.pick(TABLE_MUTATIONS)(table, c)
        except (pa.ArrowException, TypeError, ValueError, OverflowError, IndexError):
            continue
        except RecursionError:  # metadata JSON nested too deeply
            continue
    try:
        out = _write(table, c)
    except (pa.ArrowException, TypeError, ValueError, OverflowError):
        return None
    return out if len(out) <= max_size else None
