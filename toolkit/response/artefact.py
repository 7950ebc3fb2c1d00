"""The response artefact: :class:`Response`, its one writer and its one reader.

A :class:`Response` is the table of ``schemas/response.schema.json`` (one row per pulse shape)
with its JSON metadata, the initial-position check and ξ. :meth:`Response.write` writes
``response.parquet``; :func:`read_response` is the one reader of that file, :func:`as_response`
accepts a table in memory too and :func:`from_arrow` checks a table already read into Arrow.
:func:`toolkit.response.build_response` makes one from experiments.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import pyarrow as pa

from toolkit.artefacts import WrongArtefactError, check, table_kind
from toolkit.errors import DataError, UsageError
from toolkit.io import content_sha256, jsonable, read_parquet_hashed, write_parquet
from toolkit.response.position import CHECK_COLUMNS, POSITION_ALPHA
from toolkit.response.summary import summary_text
from toolkit.schemas import RESPONSE, RESPONSE_COLUMNS, RESPONSE_VERSION, conform

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = [
    "IN_MEMORY",
    "KINDS",
    "METADATA_KEY",
    "Response",
    "as_response",
    "from_arrow",
    "read_response",
]

METADATA_KEY = "toolkit.response"
"""Key of the JSON metadata in the Parquet file's schema metadata."""

KINDS = ("rectangular", "general")
"""The kinds of pulse shape a response table holds."""

IN_MEMORY = "<response table>"
"""The name of a response table given in memory, in error messages."""


@dataclass(eq=False)
class Response:
    """The response artefact: statistics per pulse shape, the checks, the fits and the metadata.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per shape, the columns of ``schemas/response.schema.json`` in order, sorted by
        kind, duration, amplitude and shape_id.
    metadata : dict
        JSON-serialisable: schema version, centre rule, bounds rule and settings, xi, the
        initial-position check, the fit settings, warnings, and the keys of the ingest stage.
    position_check : pandas.DataFrame
        The initial-position check, one row per pulse duration [s] (see :func:`position_check`):
        the rows used, the Spearman and Kruskal–Wallis statistics, the p_value, whether the
        duration was tested and whether it warns.
    xi : float
        Estimate of the paper's ξ (see :func:`estimate_xi`); NaN when no shape qualifies.
    warnings : list of str
        Findings a user must see (the assumption check failing, bounds below confidence, ...).
    sha256 : str or None
        SHA-256 of its content (:func:`toolkit.io.content_sha256`), read from a file or given
        in memory; None for a response just built (not yet written or hashed).
    source : str or None
        Base name of the file it was read from.
    file : str
        Where it came from, for error messages.
    """

    table: pd.DataFrame
    metadata: dict[str, Any] | None
    position_check: pd.DataFrame
    xi: float
    warnings: list[str] = field(default_factory=list)
    sha256: str | None = None
    source: str | None = None
    file: str = IN_MEMORY

    def to_frame(self) -> pd.DataFrame:
        """The response table (a copy)."""
        return self.table.copy()

    def to_arrow(self) -> pa.Table:
        """The table with the ``toolkit.schemas.RESPONSE`` schema and the metadata (JSON, sorted
        keys) under ``toolkit.response`` in the schema metadata."""
        t = self.table
        arrays = []
        for column in RESPONSE_COLUMNS:
            values = t[column.name]
            if pa.types.is_list(column.type):
                data = [None if v is None else [float(x) for x in v] for v in values.tolist()]
                arrays.append(pa.array(data, type=column.type))
            elif column.type == pa.string():
                arrays.append(pa.array([str(v) for v in values.tolist()], type=pa.string()))
            elif pa.types.is_integer(column.type):
                arrays.append(pa.array(values.to_numpy(dtype=np.int64)).cast(column.type))
            else:
                v = values.to_numpy(dtype=np.float64)
                arrays.append(pa.array(v, type=pa.float64(), mask=np.isnan(v)))
        schema = RESPONSE
        if self.metadata is not None:
            text = json.dumps(jsonable(self.metadata), sort_keys=True, ensure_ascii=False)
            schema = RESPONSE.with_metadata({METADATA_KEY: text})
        return pa.Table.from_arrays(arrays, schema=schema)

    def write(self, path: str | os.PathLike[str]) -> None:
        """Write ``response.parquet`` atomically and byte-reproducibly.

        Parameters
        ----------
        path : path-like
            The file to write.
        """
        write_parquet(self.to_arrow(), path)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict for ``--json``: the shapes, xi, the check, warnings and metadata."""
        shapes = []
        for rec in self.table.to_dict(orient="records"):
            torque = rec["torque"]
            rec["torque"] = None if torque is None else [float(x) for x in torque]
            shapes.append(jsonable(rec))
        meta = self.metadata or {}
        return {
            "schema": "response",
            "schema_version": RESPONSE_VERSION,
            "shapes": shapes,
            "xi": jsonable(meta.get("xi", {})),
            "position_check": jsonable(self.position_check.to_dict(orient="records")),
            "warnings": list(self.warnings),
            "metadata": jsonable(self.metadata),
        }

    def summary(self, verbose: bool = False) -> str:
        """A short readable summary: what was read, the shapes by kind, xi, the checks, warnings.

        The files read and their rows, the experiments used and excluded, the pulse shapes by
        kind (durations, amplitudes and repeats of the rectangular ones; a few blends), xi, the
        initial-position check, the first warnings and the notes of the reading (what later
        stages will need). A general shape (a blend) is named by its samples wherever the text
        names it, ``2 samples: 20, 8 N·m at 1 ms``; its ``shape_id`` is unchanged in the table
        and in :meth:`to_json`.

        Parameters
        ----------
        verbose : bool
            Add the statistics of every shape, a table per kind and duration, and every warning.

        Returns
        -------
        str
        """
        return summary_text(self.table, self.metadata, self.position_check, self.warnings, verbose)

    def plot(self, durations: Sequence[float] | None = None, ax: Axes | None = None) -> Axes:
        """Centre, min and max (and the fits) against amplitude, a colour per duration (Fig. 6).

        See :func:`toolkit.plots.response_curves`.

        Parameters
        ----------
        durations : sequence of float, optional
            Durations to draw [s]; all rectangular durations by default.
        ax : matplotlib.axes.Axes, optional
            Where to draw; a new Agg figure otherwise (never through pyplot).

        Returns
        -------
        matplotlib.axes.Axes
        """
        from toolkit.plots import response_curves

        return response_curves(self, durations, ax)


def read_response(path: str | os.PathLike[str]) -> Response:
    """Read ``response.parquet``: the one reader of the response artefact.

    The table must have every column of ``schemas/response.schema.json`` in a type it converts
    to. Its ``toolkit.response`` metadata, written by :meth:`Response.write`, is optional (a table
    written by another tool has none); when present it must be a JSON object, of the response
    schema, no newer than this toolkit's.

    Parameters
    ----------
    path : path-like
        The Parquet file.

    Returns
    -------
    Response
        With ``sha256`` the hash of the file's content and ``source`` its base name.

    Raises
    ------
    MissingFileError
        The file does not exist.
    WrongArtefactError
        The file is another artefact of the pipeline (an experiments log, a plan, a controller
        table, CSV): the message says which, and what to run (:mod:`toolkit.artefacts`).
    DataError
        If the file is not Parquet, or not a response table (missing columns or types, metadata
        that is not the response's, a newer schema version, an unknown kind), naming the file,
        the column and the row.
    """
    path = Path(path)
    try:
        table, sha = read_parquet_hashed(path)
    except DataError:  # not Parquet: a controller table or CSV says so
        check(path, "response")
        raise
    return from_arrow(table, file=str(path), sha256=sha, source=path.name)


def as_response(response: Any) -> Response:
    """A response table from a path, a :class:`Response`, a pandas DataFrame or a pyarrow Table.

    Objects with a ``to_arrow()`` method are accepted too. A table given in memory is checked
    exactly as :func:`read_response` checks a file, and hashed by its content.

    Parameters
    ----------
    response : path-like, Response, pandas.DataFrame or pyarrow.Table
        The response table (``toolkit ingest`` output). A DataFrame may carry the metadata in
        ``attrs["toolkit.response"]``.

    Returns
    -------
    Response
        With ``sha256`` set.

    Raises
    ------
    UsageError
        An object that is no table.
    DataError
        As :func:`read_response`.
    """
    if isinstance(response, str | os.PathLike):
        return read_response(response)
    if isinstance(response, Response) and response.sha256 is not None:
        return response
    metadata = None
    if isinstance(response, pd.DataFrame):
        metadata = response.attrs.get(METADATA_KEY)
        table = pa.Table.from_pandas(response, preserve_index=False)
    elif isinstance(response, pa.Table):
        table = response
    elif callable(getattr(response, "to_arrow", None)):
        table = response.to_arrow()
    else:
        raise UsageError(
            f"a response table is a Parquet path, a DataFrame or a pyarrow Table, "
            f"not {type(response).__name__}"
        )
    return from_arrow(table, file=IN_MEMORY, sha256=None, source=None, metadata=metadata)


def from_arrow(
    raw: pa.Table,
    *,
    file: str,
    sha256: str | None,
    source: str | None,
    metadata: dict[str, Any] | None = None,
) -> Response:
    """A response table already read into Arrow: checked as :func:`read_response` checks a file.

    Parameters
    ----------
    raw : pyarrow.Table
        The table as read, with its schema metadata.
    file : str
        Where it came from, for error messages.
    sha256 : str or None
        Content SHA-256 of the file it was read from; None hashes the table given.
    source : str or None
        Base name of that file.
    metadata : dict, optional
        The ``toolkit.response`` metadata, when not in the schema (a DataFrame's ``attrs``).

    Returns
    -------
    Response

    Raises
    ------
    WrongArtefactError
        The table lacks a response column and is an experiments log or a plan
        (:func:`toolkit.artefacts.table_kind`).
    DataError
        As :func:`read_response`.
    """
    if metadata is None:
        metadata = _schema_metadata(raw.schema, file)
    for column in RESPONSE_COLUMNS:
        if column.required and column.name not in raw.column_names:
            found = table_kind(raw.schema)
            if found is not None and found != "response":
                raise WrongArtefactError(None if file == IN_MEMORY else file, found, "response")
            raise DataError(
                "not a response table: required column is missing", file=file, column=column.name
            )
    table = conform(raw, RESPONSE_COLUMNS, file)
    frame = pd.DataFrame(
        {
            c.name: (
                table.column(c.name).to_pylist()
                if c.type == pa.string() or pa.types.is_list(c.type)
                else table.column(c.name).to_numpy()
            )
            for c in RESPONSE_COLUMNS
        }
    )
    frame["torque"] = [None if v is None else tuple(v) for v in frame["torque"]]
    for c in RESPONSE_COLUMNS:
        if c.type == pa.float64():
            frame[c.name] = frame[c.name].astype(np.float64)
    for i, kind in enumerate(frame["kind"]):
        if kind not in KINDS:
            raise DataError(f"unknown kind {kind!r}", file=file, column="kind", row=i)
    meta = metadata or {}
    check_meta = meta.get("position_check", {})
    check = pd.DataFrame.from_records(check_meta.get("durations", []), columns=list(CHECK_COLUMNS))
    check = check.astype({"tested": bool, "warn": bool})
    for col in CHECK_COLUMNS:
        if col not in ("tested", "warn", "note", "rows", "rows_used", "kruskal_bins"):
            check[col] = pd.to_numeric(check[col]).astype(np.float64)
    check.attrs["threshold"] = check_meta.get("threshold", POSITION_ALPHA)
    check.attrs["alpha"] = check_meta.get("alpha", POSITION_ALPHA)
    xi = meta.get("xi", {}).get("value")
    return Response(
        table=frame,
        metadata=metadata,
        position_check=check,
        xi=math.nan if xi is None else float(xi),
        warnings=list(meta.get("warnings", [])),
        sha256=sha256 if sha256 is not None else content_sha256(table),
        source=source,
        file=file,
    )


def _schema_metadata(schema: pa.Schema, file: str) -> dict[str, Any] | None:
    """The ``toolkit.response`` metadata of a table, checked; None when it has none."""
    text = (schema.metadata or {}).get(METADATA_KEY.encode())
    if text is None:
        return None
    try:
        metadata = json.loads(text)
    except ValueError as err:
        raise DataError(f"the '{METADATA_KEY}' metadata is not JSON ({err})", file=file) from None
    if not isinstance(metadata, dict):
        raise DataError(f"the '{METADATA_KEY}' metadata is not a JSON object", file=file)
    kind = metadata.get("schema", "response")
    if kind != "response":
        raise DataError(f"not a response table: its metadata is of schema {kind!r}", file=file)
    version = metadata.get("schema_version")
    if isinstance(version, int) and version > RESPONSE_VERSION:
        raise DataError(
            f"response schema version {version} is newer than this toolkit's {RESPONSE_VERSION}",
            file=file,
        )
    return metadata
