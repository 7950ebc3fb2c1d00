"""The plan artefact: the pulse shapes to measure on a rig, one row per shape.

A plan is a Parquet file (``toolkit.schemas.PLAN``) with one row per pulse shape, read by
``toolkit simulate --plan`` or by a real rig's logger:
``torque`` (list<float64>, N·m per sample) with ``sample_period`` [s], or ``amplitude`` [N·m]
and ``duration`` [s] for a rectangular pulse, and ``repeats``. The file's schema metadata holds
``toolkit.plan`` (JSON): the kind of plan, the desired displacements each row serves, and its
provenance. Plans are deterministic: the same inputs give the same bytes.

Two stages write plans: the blends worth measuring (:func:`toolkit.design.blends.plan_blends`) and
the validation of a controller table (:func:`toolkit.certify.plan_validation`). This module is the
one reader and writer of the artefact, shared by them and by the bundled rig.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from toolkit.artefacts import WrongArtefactError, check, table_kind
from toolkit.errors import DataError, UsageError
from toolkit.io import (
    check_column_names,
    input_error,
    jsonable,
    one_line,
    write_json,
    write_parquet,
)
from toolkit.schemas import PLAN, PLAN_COLUMNS, conform

__all__ = ["METADATA_KEY", "Plan", "PulseSet", "plan_frame", "read_plan"]

METADATA_KEY = "toolkit.plan"
"""Key of the plan's JSON metadata in the Parquet schema metadata."""


@dataclass
class Plan:
    """Pulse shapes to measure.

    Attributes
    ----------
    frame : pandas.DataFrame
        One row per shape: amplitude [N·m], duration [s], torque (N·m per sample),
        sample_period [s], repeats.
    metadata : dict
        ``kind`` ("blends" or "validation"), ``desired`` (the displacements each row serves,
        [counts]), provenance and, for blends, the segments and what they would allow.
    segments : pandas.DataFrame
        For a blend plan, the segments between nodes whose blends it measures (empty otherwise).
    """

    frame: pd.DataFrame
    metadata: dict[str, Any]
    segments: pd.DataFrame = field(default_factory=pd.DataFrame)

    def __len__(self) -> int:
        return len(self.frame)

    def to_arrow(self) -> pa.Table:
        """The plan as an Arrow table with its metadata."""
        f = self.frame
        torque = [None if t is None else [float(x) for x in t] for t in f["torque"]]
        arrays = [
            pa.array(f["amplitude"].to_numpy(dtype=np.float64), mask=f["amplitude"].isna()),
            pa.array(f["duration"].to_numpy(dtype=np.float64), mask=f["duration"].isna()),
            pa.array(torque, type=pa.list_(pa.float64())),
            pa.array(f["sample_period"].to_numpy(dtype=np.float64), mask=f["sample_period"].isna()),
            pa.array(f["repeats"].to_numpy(dtype=np.int64, na_value=0), mask=f["repeats"].isna()),
        ]
        text = json.dumps(self.metadata, sort_keys=True, ensure_ascii=False)
        return pa.Table.from_arrays(arrays, schema=PLAN.with_metadata({METADATA_KEY: text}))

    def to_json(self) -> dict[str, Any]:
        """The plan as plain JSON, for experiment runners without pyarrow.

        Returns
        -------
        dict
            ``{"metadata": ..., "shapes": [...]}``; each shape has ``amplitude`` [N·m],
            ``duration`` [s] (null for a general pulse), ``torque`` (its samples as planned, or
            null), ``samples`` (the torque samples to emit, one per sample period [N·m]: a
            rectangular pulse's amplitude duration/sample_period times), ``sample_period`` [s]
            and ``repeats``. Floats are written exactly (shortest round-trip repr).
        """
        shapes = []
        for row in self.frame.itertuples(index=False):
            torque = None if row.torque is None else [float(x) for x in row.torque]
            amp = None if pd.isna(row.amplitude) else float(row.amplitude)
            dur = None if pd.isna(row.duration) else float(row.duration)
            period = float(row.sample_period)
            if torque is None and not math.isfinite(period):
                raise UsageError(
                    "the plan's rectangular pulses have no sample period, which the JSON form "
                    "needs to list their samples: give the rig's --sample-period (to campaign: "
                    "its identification plan then carries it), or read the Parquet plan ({plan})"
                )
            samples = torque if torque is not None else [amp] * round(dur / period)  # type: ignore[operator]
            shapes.append(
                {
                    "amplitude": amp,
                    "duration": dur,
                    "torque": torque,
                    "samples": samples,
                    "sample_period": period,
                    "repeats": int(row.repeats),
                }
            )
        return {"metadata": self.metadata, "shapes": shapes}

    def write(self, path: str | os.PathLike[str]) -> None:
        """Write the plan atomically and byte-reproducibly: as JSON (:meth:`to_json`) when the
        name ends ``.json``, as Parquet otherwise.

        Parameters
        ----------
        path : path-like
            The file to write.
        """
        if Path(path).suffix.lower() == ".json":
            write_json(jsonable(self.to_json()), path)
        else:
            write_parquet(self.to_arrow(), path)

    def summary(self) -> str:
        """One paragraph for the terminal."""
        m = self.metadata
        n_exp = int(self.frame["repeats"].sum()) if len(self.frame) else 0
        head = f"{len(self.frame)} pulse shapes, {n_exp} experiments"
        if m.get("kind") == "validation":
            return (
                f"validation plan: {head}: the pulses emitted for every d with "
                f"{m['deadzone']} < |d| <= {m['range']}"
            )
        return f"blend plan: {head}. {m.get('gain', '')}".rstrip()


def read_plan(path: str | os.PathLike[str]) -> Plan:
    """Read a plan: one row per pulse shape to measure.

    The one reader of the plan contract, for ``toolkit simulate --plan`` as for the toolkit's own
    plans. Columns: ``torque`` (list<float64>, N·m per sample) with ``sample_period`` [s], or
    ``amplitude`` [N·m] with ``duration`` [s]; ``repeats`` (experiments of the shape; null or
    absent: the campaign's default). A row may give both forms when they describe the same
    rectangular pulse. The metadata a plan was written with is optional.

    Parameters
    ----------
    path : path-like
        The Parquet plan.

    Returns
    -------
    Plan

    Raises
    ------
    MissingFileError
        The file does not exist.
    WrongArtefactError
        The file is another artefact of the pipeline (an experiments log or a response table,
        whose columns would read as pulse shapes; a controller table, CSV): the message says
        which, and what to run (:mod:`toolkit.artefacts`).
    DataError
        Not Parquet, or a column or row that breaks the plan contract (file, column, row).
    """
    path = Path(path)
    file = str(path)
    try:
        table = pq.read_table(path)
    except FileNotFoundError:
        raise input_error(path) from None  # a symbolic link loop reads as no file here
    except (pa.ArrowException, OSError) as err:  # ArrowNotImplementedError too (int128 ...)
        check(path, "plan")  # a controller table or CSV says so
        raise DataError(f"not a Parquet file ({one_line(err)})", file=file) from None
    check_column_names(table.schema, file)
    found = table_kind(table.schema)
    if found in ("experiments", "response"):  # their columns would read as pulse shapes
        raise WrongArtefactError(file, found, "plan")
    names = set(table.column_names)
    has_torque, has_rect = "torque" in names, bool({"amplitude", "duration"} & names)
    if not (has_torque or has_rect):
        raise DataError(
            "a plan needs columns 'torque' and 'sample_period', or 'amplitude' and 'duration'",
            file=file,
        )
    for col in ("amplitude", "duration") if has_rect else ():
        if col not in names:
            raise DataError("required column is missing", file=file, column=col)
    if has_torque and "sample_period" not in names:
        raise DataError("required with 'torque'", file=file, column="sample_period")
    raw = (table.schema.metadata or {}).get(METADATA_KEY.encode())
    meta = _metadata(raw, file) if raw else {}
    conformed = conform(_nan_as_null(table), PLAN_COLUMNS, file)
    frame = conformed.to_pandas()
    # From the int64 values: through pandas' float64 (for the nulls) 2**63 - 1 is not a whole int
    frame["repeats"] = pd.array(conformed.column("repeats").to_pylist(), dtype="Int64")
    frame["torque"] = [
        None if t is None else np.asarray(t, dtype=np.float64) for t in frame["torque"]
    ]
    for row in range(len(frame)):
        _check_plan_row(frame, row, file)
    return Plan(frame, meta)


def _metadata(raw: bytes, file: str) -> dict[str, Any]:
    """The ``toolkit.plan`` metadata of a plan: a JSON object (DataError otherwise)."""
    try:
        meta = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as err:  # JSONDecodeError is a ValueError
        raise DataError(
            f"the '{METADATA_KEY}' metadata is not JSON ({one_line(err)})", file=file
        ) from None
    if not isinstance(meta, dict):
        raise DataError(f"the '{METADATA_KEY}' metadata is not a JSON object", file=file)
    return meta


def _nan_as_null(table: pa.Table) -> pa.Table:
    """NaN in a plan's float columns means 'not given' (as a hand-made frame writes it)."""
    for name in ("amplitude", "duration", "sample_period", "repeats"):
        if name in table.column_names and pa.types.is_floating(table.column(name).type):
            col = table.column(name)
            i = table.column_names.index(name)
            table = table.set_column(i, name, pc.if_else(pc.is_nan(col), None, col))
    return table


def _check_plan_row(frame: pd.DataFrame, row: int, file: str) -> None:
    """One row of a plan: a pulse in either form (or both, agreeing), and sane repeats."""
    repeats = frame.at[row, "repeats"]
    if pd.notna(repeats) and repeats < 1:
        raise DataError(
            f"repeats {repeats} must be at least 1", file=file, column="repeats", row=row
        )
    torque, period = frame.at[row, "torque"], frame.at[row, "sample_period"]
    amplitude, duration = frame.at[row, "amplitude"], frame.at[row, "duration"]
    if torque is not None:
        if torque.size == 0:
            raise DataError("empty torque list", file=file, column="torque", row=row)
        bad = np.flatnonzero(~np.isfinite(torque))  # a null element reads as NaN
        if bad.size:
            raise DataError(
                f"torque sample {int(bad[0])} is {float(torque[bad[0]])!r}, not a finite "
                "number [N·m]",
                file=file,
                column="torque",
                row=row,
            )
        if pd.isna(period) or period <= 0:
            raise DataError(
                f"sample_period {period} must be a positive number",
                file=file,
                column="sample_period",
                row=row,
            )
        if pd.notna(amplitude) or pd.notna(duration):
            same = (
                pd.notna(amplitude)
                and pd.notna(duration)
                and bool(np.all(torque == amplitude))
                and abs(torque.size * float(period) - duration) <= 1e-9 * max(1.0, duration)
            )
            if not same:
                raise DataError(
                    "torque samples and amplitude/duration describe different pulses",
                    file=file,
                    column="torque",
                    row=row,
                )
        return
    if pd.isna(amplitude) or pd.isna(duration):
        column = (
            "torque"
            if pd.isna(amplitude) and pd.isna(duration)
            else ("amplitude" if pd.isna(amplitude) else "duration")
        )
        raise DataError(
            "a plan row needs torque samples or amplitude and duration",
            file=file,
            column=column,
            row=row,
        )
    if duration < 0:
        raise DataError(
            f"duration {duration} must be non-negative", file=file, column="duration", row=row
        )


class PulseSet:
    """Distinct pulses in first-seen order, each with the desired displacements it serves."""

    def __init__(self) -> None:
        self._index: dict[bytes, int] = {}
        self.torques: list[np.ndarray] = []
        self.desired: list[list[int]] = []

    def add(self, torque: np.ndarray, desired: int) -> None:
        """Record that a pulse is emitted for a desired displacement.

        Parameters
        ----------
        torque : ndarray
            The pulse's torque samples [N·m].
        desired : int
            The desired displacement it serves [counts].
        """
        k = self._index.setdefault(torque.tobytes(), len(self.torques))
        if k == len(self.torques):
            self.torques.append(torque)
            self.desired.append([])
        self.desired[k].append(desired)


def plan_frame(torques: list[np.ndarray], period: float, repeats: int) -> pd.DataFrame:
    """The rows of a plan of general pulses: one per torque vector, ``repeats`` each.

    Parameters
    ----------
    torques : list of ndarray
        Torque samples of each pulse [N·m].
    period : float
        Their sample period [s].
    repeats : int
        Experiments per pulse.

    Returns
    -------
    pandas.DataFrame
        The plan's columns (``amplitude`` and ``duration`` null).
    """
    return pd.DataFrame(
        {
            "amplitude": pd.Series([np.nan] * len(torques), dtype=np.float64),
            "duration": pd.Series([np.nan] * len(torques), dtype=np.float64),
            "torque": [np.asarray(t, dtype=np.float64) for t in torques],
            "sample_period": pd.Series([period] * len(torques), dtype=np.float64),
            "repeats": pd.Series([repeats] * len(torques), dtype=np.int64),
        }
    )
