"""The ingest stage: experiment logs in, the displacement statistics per pulse shape out.

:func:`ingest` reads and validates the experiments (:func:`toolkit.ingest.read_experiments`),
matches them to pulse shapes (:func:`toolkit.ingest.match_shapes`), and summarises each shape
(:func:`toolkit.response.build_response`), with the files read, the tolerances, the exclusions and
the notes of the reading in the response's metadata.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import pyarrow as pa

from toolkit.errors import ToolkitError, UsageError
from toolkit.ingest.bags import BagOptions
from toolkit.ingest.experiments import (
    AMPLITUDE_DECIMALS,
    DURATION_DECIMALS,
    SETTLE_WINDOW,
    read_experiments,
)
from toolkit.ingest.matching import match_shapes
from toolkit.io import write_parquet

if TYPE_CHECKING:
    from toolkit.response import Response

__all__ = ["ingest"]


def ingest(
    paths: str | os.PathLike[str] | pd.DataFrame | pa.Table | Sequence[Any],
    *,
    mapping: Mapping[str, str] | None = None,
    centre: str = "midrange",
    coverage: float | None = None,
    confidence: float | None = None,
    window: int | None = None,
    bounds: bool = True,
    fit: bool = True,
    amplitude_decimals: int = AMPLITUDE_DECIMALS,
    duration_decimals: int = DURATION_DECIMALS,
    settle_window: float = SETTLE_WINDOW,
    settle_band: int = 0,
    bag: BagOptions | None = None,
    save_experiments: str | os.PathLike[str] | None = None,
    sample_period: float | None = None,
) -> Response:
    """Experiments in, the displacement statistics per pulse shape out (paper, section 3).

    Parameters
    ----------
    paths : path, DataFrame, pyarrow.Table or a sequence of them
        Parquet or CSV files of experiments, directories of them, or tables in memory (see
        :func:`read_experiments` for the CSV format).
    mapping : mapping, optional
        Canonical column name -> the rig's column name, with its unit after a colon when it is
        not the schema's: ``{"final_position": "theta_end", "duration": "pulse_ms:ms"}``
        (:func:`parse_mapping` makes it from ``--map`` options).
    centre : {"midrange", "median", "mean"}
        Centre of the displacement distribution; midrange minimises the scatter term of (10).
    coverage, confidence : float, optional
        Of the inflated bounds (see :func:`toolkit.response.build_response` for the defaults).
    window : int, optional
        Neighbouring amplitudes pooled on each side of a shape for its inflated bounds [-].
    bounds : bool
        Compute the inflated bounds.
    fit : bool
        Fit the monotone centre curve and the envelopes per duration and direction.
    amplitude_decimals, duration_decimals : int
        Matching tolerance of pulse shapes: amplitudes [N·m] and durations [s] are compared after
        rounding to this many decimals.
    settle_window : float
        Window over which a logged trajectory must be at rest [s].
    settle_band : int
        Largest spread over that window still counted as rest [counts].
    bag : BagOptions, optional
        Topics, joint and counts per revolution [counts/rev] of ROS bags among ``paths``
        (:mod:`toolkit.ingest.bags`); required when a bag is given.
    save_experiments : path, optional
        Write the validated experiments (every input's rows, in the experiments schema) here as
        Parquet: the experiments cut out of bags, kept for later.
    sample_period : float, optional
        Control sample period [s] of the rows that log none; their durations are checked
        against it and the response carries it (``design`` then needs no ``--sample-period``).

    Returns
    -------
    Response
        The response table with its metadata (files, tolerances, exclusions, checks, and notes
        on what the log lacks for later stages).

    Raises
    ------
    UsageError
        An option outside its domain, or a mapping the schema does not allow.
    DataError
        Data that breaks the experiments contract (see :func:`read_experiments`).
    """
    from toolkit.response import build_response

    if centre not in ("midrange", "median", "mean"):
        raise UsageError(f"--centre must be midrange, median or mean, not {centre!r}")
    exp = read_experiments(
        paths,
        mapping=mapping,
        settle_window=settle_window,
        settle_band=settle_band,
        defer=True,
        bag=bag,
        sample_period=sample_period,
    )
    if save_experiments is not None:
        write_parquet(exp.table, save_experiments)
    shapes = match_shapes(
        exp, amplitude_decimals=amplitude_decimals, duration_decimals=duration_decimals
    )
    keep = exp.settled
    if keep.all():
        codes, shape_table = shapes.codes, shapes.table
    else:  # shapes whose every experiment was excluded have no statistics
        used, codes = np.unique(shapes.codes[keep], return_inverse=True)
        shape_table = shapes.table.iloc[used].reset_index(drop=True)
    columns = {
        "shape": codes.astype(np.int64, copy=False),
        "displacement": exp.displacement,
        "initial_position": exp.table.column("initial_position").to_numpy(),
    }
    if exp.settling_time is not None:
        columns["settling_time"] = exp.settling_time
    if not keep.all():
        columns = {
            name: values[keep] if name != "shape" else values for name, values in columns.items()
        }
    samples = pd.DataFrame(columns, copy=False)
    excluded = exp.excluded()
    metadata = {
        "experiments": int(exp.table.num_rows),
        "excluded": {
            "count": len(excluded),
            "experiments": excluded.drop(columns="file")
            .assign(file=[Path(p).name for p in excluded["file"]])
            .to_dict(orient="records"),
        },
        "matching": {
            "amplitude_decimals": amplitude_decimals,
            "duration_decimals": duration_decimals,
        },
        "settling": {"window_s": settle_window, "band_counts": settle_band},
        "mapping": dict(sorted((mapping or {}).items())),
        "notes": list(exp.notes),
    }
    options = {"centre": centre, "fit": fit, "bounds": bounds, "metadata": metadata}
    for name, value in (("coverage", coverage), ("confidence", confidence), ("window", window)):
        if value is not None:
            options[name] = value
    shape_table.index.name = "shape"
    del shapes, columns
    try:
        response = build_response(shape_table, samples, **options)
    except ToolkitError:
        exp.finish()  # a duplicate id is the first error, as if it had been found first
        raise
    exp.finish()  # the files' hashes are ready now (build_response sorts the metadata keys)
    files = [{"name": Path(f.path).name, "rows": f.rows, "sha256": f.sha256} for f in exp.files]
    response.metadata = {"files": files, **response.metadata}
    return response
