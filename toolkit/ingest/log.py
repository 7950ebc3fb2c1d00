"""The validated experiments log: what :func:`toolkit.ingest.read_experiments` returns.

:class:`Experiments` holds the rows of every file read, in the canonical schema, with each
experiment's steady-state displacement and where each row came from (:meth:`Experiments.where`);
:class:`SourceFile` is one file (or table in memory) that was read. The reader's steps
(:mod:`toolkit.ingest.rules`, :mod:`toolkit.ingest.steady`) fill them in.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import pyarrow as pa

__all__ = ["Experiments", "SourceFile"]


@dataclass(frozen=True)
class SourceFile:
    """One file (or table in memory) that was read.

    Attributes
    ----------
    path : str
        The file, as found from the paths given (a directory's files in sorted order), or
        ``<DataFrame>`` / ``<Arrow table>`` for a table given in memory.
    rows : int
        Experiments read from it [-].
    sha256 : str
        SHA-256 of the file's data (a Parquet file's content, a CSV file's bytes; a table's
        content, :func:`toolkit.io.content_sha256`), in hexadecimal; empty
        until :meth:`Experiments.finish` has run when the file was read with ``defer=True``.
    """

    path: str
    rows: int
    sha256: str


@dataclass
class Experiments:
    """Validated experiments of one or more files, in the canonical schema.

    Attributes
    ----------
    table : pyarrow.Table
        All rows, in the order of the files, cast to ``toolkit.schemas.EXPERIMENTS``.
    files : list of SourceFile
        The files read, in order.
    starts : ndarray of int64
        The index in :attr:`table` of each file's first row [-] (see :meth:`where`).
    displacement : ndarray of int64
        Steady-state displacement, final − initial position [counts] (0 where not settled).
    settling_time : ndarray of float64 or None
        Time from the pulse start to rest [s]; NaN where no trajectory was logged, and None when
        no experiment logged one.
    settled : ndarray of bool
        False for experiments whose trajectory had not come to rest by the end of its record.
    notes : list of str
        Remarks on the reading for the response metadata: units converted, what later stages
        will need that the log lacks (``no sample_period: give it with --sample-period ...``),
        how many experiments were excluded as not at rest.
    finish : callable
        Waits for the work :func:`read_experiments` left on the background worker with
        ``defer=True`` (the duplicate-id check, the file hashes in :attr:`files`) and raises the
        duplicate-id error; a no-op otherwise.
    """

    table: pa.Table
    files: list[SourceFile]
    starts: np.ndarray
    displacement: np.ndarray
    settling_time: np.ndarray | None
    settled: np.ndarray
    notes: list[str] = field(default_factory=list)
    finish: Callable[[], None] = field(default=lambda: None, repr=False)

    def where(self, row: int) -> tuple[str, int]:
        """File and row within that file of a row of :attr:`table`.

        Parameters
        ----------
        row : int
            Index of a row of :attr:`table`, counted from 0 over all files.

        Returns
        -------
        file : str
            The path of the file the row came from.
        row : int
            Its row in that file, counted from 0.
        """
        index = int(np.searchsorted(self.starts, row, side="right")) - 1
        return self.files[index].path, int(row - self.starts[index])

    def excluded(self) -> pd.DataFrame:
        """The experiments left out of the statistics, with the file, the row and the reason."""
        rows = np.flatnonzero(~self.settled)
        ids = self.table.column("experiment_id").take(pa.array(rows)).to_pylist()
        return pd.DataFrame(
            {
                "experiment_id": ids,
                "file": [self.where(r)[0] for r in rows],
                "row": np.array([self.where(r)[1] for r in rows], dtype=np.int64),
                "reason": "not at rest by the end of its position record",
            }
        )
