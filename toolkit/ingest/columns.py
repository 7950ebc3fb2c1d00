"""The columns of a rig's log: the mapping to the contract's names and units (``--map``).

A column mapping renames a rig's columns to the experiments schema's and converts their units
(``duration=pulse_ms:ms``): :func:`parse_mapping` reads the ``--map`` options, and a file's
columns are checked against the contract after the mapping, every required column it lacks named
at once with the ``--map`` options to add (guessed from the column names where one suggests
itself: shown, never applied). Part of the experiments reader (:mod:`toolkit.ingest.experiments`).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import pyarrow as pa
import pyarrow.compute as pc

from toolkit.artefacts import WrongArtefactError, table_kind
from toolkit.errors import DataError, UsageError
from toolkit.schemas import EXPERIMENTS_COLUMNS

__all__ = ["UNITS", "parse_mapping"]


#: Units a ``--map`` may give a column, each with its divisor to the schema's unit (s, N·m,
#: counts): ``duration=pulse_ms:ms`` reads ``pulse_ms`` and divides it by 1000.
_TIME_UNITS = {"s": 1.0, "ms": 1e3, "us": 1e6, "µs": 1e6, "μs": 1e6}


_TORQUE_UNITS = {
    **dict.fromkeys(("N·m", "Nm", "N*m", "N.m"), 1.0),
    **dict.fromkeys(("mN·m", "mNm", "mN*m", "mN.m"), 1e3),
}


_COUNT_UNITS = {"counts": 1.0}


UNITS: dict[str, dict[str, float]] = {
    "amplitude": _TORQUE_UNITS,
    "duration": _TIME_UNITS,
    "initial_position": _COUNT_UNITS,
    "final_position": _COUNT_UNITS,
    "torque": _TORQUE_UNITS,
    "position": _COUNT_UNITS,
    "sample_period": _TIME_UNITS,
}


"""Canonical column -> the units its mapping may name -> the divisor to the schema's unit."""


_ALLOWED = {
    "amplitude": "N·m, mN·m (also Nm, N*m, N.m, mNm)",
    "torque": "N·m, mN·m (also Nm, N*m, N.m, mNm)",
    "duration": "s, ms, us (µs)",
    "sample_period": "s, ms, us (µs)",
    "initial_position": "counts (positions are encoder counts)",
    "final_position": "counts (positions are encoder counts)",
    "position": "counts (positions are encoder counts)",
}


#: Names a rig may log a column under, for the suggestions of a missing-column error (lower
#: case, without separators): suggested, never applied.
_ALIASES = {
    "experiment_id": ("id", "run", "runid", "exp", "expid", "experiment", "trial", "trialid",
                      "shot", "test", "testid"),
    "amplitude": ("amp", "a", "level", "torqueamplitude", "pulseamplitude", "q", "tq"),
    "duration": ("dur", "tau", "width", "pulse", "pulsewidth", "pulseduration", "length",
                 "pulselength", "tpulse"),
    "initial_position": ("start", "initial", "begin", "thetastart", "theta0", "startposition",
                         "posstart", "pos0", "thetainitial", "before", "x0"),
    "final_position": ("end", "final", "stop", "thetaend", "theta1", "endposition", "posend",
                       "pos1", "thetafinal", "after", "x1"),
    "torque": ("torquesamples", "samples", "command", "commands", "qsamples"),
    "position": ("trajectory", "positions", "encoder", "theta", "record", "trace"),
    "sample_period": ("dt", "ts", "period", "sampletime", "samplingperiod", "controlperiod"),
    "rig": ("rigname", "setup", "machine", "device"),
}  # fmt: skip


#: Unit suffixes a column name may carry (``pulse_ms``): the unit a suggestion maps it with.
_NAME_UNITS = {"ms": "ms", "us": "us", "s": "s", "sec": "s", "nm": "N·m", "mnm": "mN·m",
               "counts": "", "cnt": "", "cts": ""}  # fmt: skip


@dataclass(frozen=True)
class _Mapping:
    """A column mapping split into the file's column of each canonical name and its unit."""

    sources: dict[str, str]
    units: dict[str, str]


def _split_source(canonical: str, value: str, item: str) -> tuple[str, str | None]:
    """``SOURCE[:UNIT]`` -> the source column and its unit (None: the schema's), checked."""
    source, unit = value.strip(), None
    if ":" in source:
        source, _, unit = source.rpartition(":")
        source, unit = source.strip(), unit.strip() or None
    source = source or canonical  # ``duration=:ms``: the column keeps its name, in ms
    if unit is not None:
        allowed = UNITS.get(canonical)
        if allowed is None:
            raise UsageError(
                f"--map {item!r}: column {canonical} takes no unit (a column name holding ':' "
                f"ends with ':', e.g. {canonical}={value}:)"
            )
        if unit not in allowed:
            raise UsageError(
                f"--map {item!r}: '{unit}' is not a unit of column {canonical}; allowed: "
                f"{_ALLOWED[canonical]}"
            )
    return source, unit


def _resolve(mapping: Mapping[str, str]) -> _Mapping:
    """A mapping of the library or of :func:`parse_mapping`, checked (UsageError)."""
    known = {c.name for c in EXPERIMENTS_COLUMNS}
    sources: dict[str, str] = {}
    units: dict[str, str] = {}
    for canonical, value in mapping.items():
        item = f"{canonical}={value}"
        if canonical not in known:
            raise UsageError(
                f"--map {item!r}: '{canonical}' is not a column of the experiments schema "
                f"({', '.join(sorted(known))})"
            )
        if not isinstance(value, str):
            raise UsageError(f"--map {canonical}: the column name must be a string, not {value!r}")
        source, unit = _split_source(canonical, value, item)
        sources[canonical] = source
        if unit is not None:
            units[canonical] = unit
    return _Mapping(sources, units)


_REQUIRED = tuple(c.name for c in EXPERIMENTS_COLUMNS if c.required)


def _renames(
    names: Sequence[str],
    mapping: _Mapping,
    file: str,
    schema: pa.Schema,
    *,
    in_memory: bool = False,
) -> dict[str, str]:
    """The file's column name -> canonical name of a ``--map``, checked against the file.

    Every required column the file lacks after the mapping is reported at once, with the file's
    own columns and the ``--map`` options to add (with a guess where a column's name suggests
    one: shown, never applied), or the ``mapping=`` of the library for a table given in memory
    (``in_memory``; ``file`` is then the table's name). A file that is another artefact of the
    pipeline (a response table, a plan) says so instead.
    """
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        raise DataError("the file has two columns of this name", file=file, column=duplicated[0])
    for canonical, source in mapping.sources.items():
        if source not in names:
            raise DataError(
                f"mapped column not found (--map {canonical}={source}); the file has: "
                f"{_listing(names)}",
                file=file,
                column=source,
            )
        if canonical in names and canonical != source:
            raise DataError(
                f"file has both '{canonical}' and the column mapped to it, '{source}'",
                file=file,
                column=canonical,
            )
    rename = {source: canonical for canonical, source in mapping.sources.items()}
    present = {rename.get(n, n) for n in names}
    missing = [c for c in _REQUIRED if c not in present]
    if missing:
        kind = table_kind(schema)
        if kind in ("response", "plan") and not mapping.sources:
            if in_memory:
                raise WrongArtefactError(None, kind, "experiments", "ingest")
            raise WrongArtefactError(file, kind, ("experiments", "csv"), "ingest")
        known = {c.name for c in EXPERIMENTS_COLUMNS}
        free = [n for n in names if n not in rename and n not in known]
        guesses = _guesses(missing, free)
        if in_memory:
            pairs = ", ".join(f"{c!r}: {guesses.get(c, '<column>')!r}" for c in missing)
            options = f"mapping={{{pairs}}}"
        else:
            options = " ".join(f"--map {c}={guesses.get(c, '<column>')}" for c in missing)
        if not guesses:
            guessed = ""
        elif len(guesses) == len(missing):
            guessed = " (guessed from the column names: check them)"
        else:
            guessed = f" ({', '.join(guesses)} guessed from the column names: check them)"
        what = "column" if len(missing) == 1 else "columns"
        raise DataError(
            f"missing {what}: {', '.join(missing)}; the {'table' if in_memory else 'file'} has: "
            f"{_listing(names)}; map {'it' if len(missing) == 1 else 'them'} with "
            f"{options}{guessed}",
            file=file,
        )
    return rename


def _listing(names: Sequence[str], most: int = 30) -> str:
    shown = ", ".join(names[:most])
    return shown + (f", ... ({len(names) - most} more)" if len(names) > most else "")


def _guesses(missing: Sequence[str], free: Sequence[str]) -> dict[str, str]:
    """``--map`` values a missing column's aliases suggest among the file's unused columns.

    A guess is made only when exactly one column matches and no other missing column claims it;
    a unit suffix of the name (``pulse_ms``) is carried into the suggestion (``pulse_ms:ms``).
    """
    matches: dict[str, list[tuple[str, str]]] = {}
    for canonical in missing:
        for name in free:
            key = "".join(ch for ch in name.lower() if ch.isalnum())
            parts = [p for p in re.split(r"[^0-9a-zA-Z]+", name.lower()) if p]
            unit = ""
            if len(parts) > 1 and parts[-1] in _NAME_UNITS and canonical in UNITS:
                unit = _NAME_UNITS[parts[-1]]
                if unit and unit not in UNITS[canonical]:
                    continue
                key = "".join(parts[:-1])
            if key == canonical.replace("_", "") or key in _ALIASES.get(canonical, ()):
                matches.setdefault(canonical, []).append((name, unit))
    claimed = [name for found in matches.values() for name, _ in found]
    out = {}
    for canonical, found in matches.items():
        if len(found) == 1 and claimed.count(found[0][0]) == 1:
            name, unit = found[0]
            out[canonical] = f"{name}:{unit}" if unit and unit not in ("s", "N·m") else name
    return out


def _one_array(col: pa.ChunkedArray) -> pa.Array:
    """The column as one array: its only chunk as it is, or the chunks joined (a copy)."""
    return col.chunk(0) if col.num_chunks == 1 else col.combine_chunks()


def _to_schema_units(table: pa.Table, mapping: _Mapping) -> pa.Table:
    """Columns mapped with a unit (``duration=pulse_ms:ms``) divided into the schema's unit."""
    for name, unit in mapping.units.items():
        divisor = UNITS[name][unit]
        if divisor == 1.0:
            continue
        i = table.column_names.index(name)
        column = _one_array(table.column(i))
        if pa.types.is_list(column.type):
            offsets = pc.subtract(column.offsets, column.offsets[0])
            values = pc.divide(column.flatten(), divisor)
            mask = column.is_null() if column.null_count else None
            converted = pa.ListArray.from_arrays(offsets, values, mask=mask)
        else:
            converted = pc.divide(column, divisor)
        table = table.set_column(i, table.schema.field(i), converted)
    return table


def parse_mapping(items: Sequence[str]) -> dict[str, str]:
    """Parse ``canonical=source[:unit]`` column mappings (``final_position=theta_end``).

    Parameters
    ----------
    items : sequence of str
        The ``--map`` arguments, each ``CANONICAL=SOURCE`` or ``CANONICAL=SOURCE:UNIT``: a column
        of the experiments schema, the name the rig logs it under, and the unit the rig logs it
        in when that is not the schema's (``duration=pulse_ms:ms``). Units: ``s``, ``ms``, ``us``
        (``µs``) for ``duration`` and ``sample_period``; ``N·m``, ``mN·m`` (also ``Nm``, ``N*m``,
        ``N.m``, ``mNm``) for ``amplitude`` and ``torque``; only ``counts`` for the positions.
        The unit is what follows the last ``:``; a column name that holds a ``:`` ends with one
        (``rig=lab:A:``). ``duration=:ms`` keeps the column's name. Spaces around names are
        ignored.

    Returns
    -------
    dict of str to str
        Canonical column name -> ``SOURCE`` or ``SOURCE:UNIT`` (the last one given for a
        column), the form :func:`read_experiments` takes: its values are read and divided into
        the schema's unit (``{"duration": "pulse_ms:ms"}``; ``{"duration": "pulse"}`` is in s).

    Raises
    ------
    UsageError
        For an item without ``=`` or a name, a canonical name not in the experiments schema, or
        a unit its column does not take (naming the column and the units it allows).
    """
    mapping: dict[str, str] = {}
    for item in items:
        canonical, sep, source = item.partition("=")
        canonical, source = canonical.strip(), source.strip()
        if not sep or not canonical or not source:
            raise UsageError(
                f"--map {item!r}: expected CANONICAL=SOURCE, e.g. final_position=theta"
            )
        _resolve({canonical: source})  # the name and its unit, checked
        name, unit = _split_source(canonical, source, item)
        mapping[canonical] = f"{name}:{unit}" if unit else (f"{name}:" if ":" in name else name)
    return mapping
