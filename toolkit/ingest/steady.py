"""The steady state of each experiment: its displacement, its settling time, whether at rest.

The displacement is final − initial position [counts]; where a row logged a position record and
no final position, the record's last sample is the final position when the record is at rest by
its end (its samples over the last ``settle_window`` within ``settle_band``), and the experiment is
excluded otherwise. A final position logged beside a record at rest must be that rest position.
Displacements beyond the runtimes' int32 are refused. Part of the experiments reader
(:mod:`toolkit.ingest.experiments`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa

from toolkit.errors import DataError
from toolkit.ingest.rules import _null

if TYPE_CHECKING:
    from toolkit.ingest.log import Experiments

__all__ = ["SETTLE_WINDOW"]


#: A trajectory has settled when its last samples over this window stay within the band [s].
SETTLE_WINDOW = 0.02


#: Largest displacement the runtimes take: their errors are int32 (±(2**31 - 1)) [counts].
_INT32_LIMIT = 2**31 - 1


def _steady_state(exp: Experiments, window: float, band: int) -> None:
    """Displacement, settling time and rest of every experiment (trajectories where logged)."""
    t = exp.table
    initial = t.column("initial_position").to_numpy()
    final_null = _null(t, "final_position")
    final = t.column("final_position")
    final = final.fill_null(0).to_numpy() if final_null.any() else final.to_numpy()
    pos_null = _null(t, "position")
    if not pos_null.all():
        rows = np.flatnonzero(~pos_null)
        positions = t.column("position").take(pa.array(rows)).combine_chunks()
        period = t.column("sample_period").to_numpy()[rows]
        rest, at_rest, settling = _trajectory_rest(positions, period, window, band)
        exp.settling_time = np.full(t.num_rows, np.nan)
        exp.settling_time[rows] = settling
        use = final_null[rows]
        # A final_position logged beside a record that ends at rest must be that rest position.
        contradicts = ~use & at_rest & (np.abs(final[rows] - rest) > band)
        if contradicts.any():
            k = int(np.flatnonzero(contradicts)[0])
            file, row = exp.where(int(rows[k]))
            within = f" (settle band ±{band} counts)" if band else ""
            raise DataError(
                f"final_position {int(final[rows[k]])} counts contradicts the row's position "
                f"record, at rest at {int(rest[k])} counts by its end{within}",
                file=file,
                column="final_position",
                row=row,
            )
        final = final.copy()
        final[rows[use]] = rest[use]
        exp.settled[rows[use]] = at_rest[use]
        unsettled = int((~at_rest[use]).sum())
        if unsettled:
            exp.notes.append(
                f"{unsettled} experiment(s) not at rest by the end of their position record "
                "were excluded"
            )
    with np.errstate(over="ignore"):
        displacement = np.subtract(final, initial, dtype=np.int64)  # wraps on overflow
    overflow = ((final ^ initial) & (final ^ displacement)) < 0
    beyond = exp.settled & (
        overflow | (displacement < -_INT32_LIMIT) | (displacement > _INT32_LIMIT)
    )
    if beyond.any():
        k = int(np.flatnonzero(beyond)[0])
        file, row = exp.where(k)
        what = "final_position" if not final_null[k] else "the rest of the position record"
        raise DataError(
            f"displacement {int(final[k]) - int(initial[k])} counts ({what} minus "
            f"initial_position) is beyond the ±{_INT32_LIMIT} counts the runtimes take (int32)",
            file=file,
            column="final_position" if not final_null[k] else "position",
            row=row,
        )
    if not exp.settled.all():
        displacement[~exp.settled] = 0
    exp.displacement = displacement


def _trajectory_rest(
    positions: pa.ListArray, period: np.ndarray, window: float, band: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest position, whether at rest, and settling time of each logged trajectory.

    Returns
    -------
    rest : ndarray of int64
        The last sample [counts].
    at_rest : ndarray of bool
        The samples of the last ``window`` [s] span at most ``band`` counts.
    settling : ndarray of float64
        Time of the first sample after the last movement [s].
    """
    # a sliced list array keeps its parent's values and offsets: take this slice's samples only
    offsets = positions.offsets.to_numpy().astype(np.int64)
    flat = positions.values.to_numpy()[offsets[0] : offsets[-1]]
    offsets = offsets - offsets[0]
    lengths = np.diff(offsets)
    ends = offsets[1:]
    n = len(lengths)
    with np.errstate(over="ignore"):
        periods = window / period  # inf for a period below window / 1.8e308
    # a window longer than the record needs more samples than it has: capped there, it still does
    periods = np.minimum(periods - 1e-9, lengths)
    need = np.maximum(np.ceil(periods).astype(np.int64), 1) + 1
    long_enough = lengths >= need
    rest = np.where(lengths > 0, flat[np.maximum(ends - 1, 0)], 0)
    at_rest = long_enough.copy()
    # The spread over the final window, row by row in a vectorised sweep over the window offsets.
    spread_hi = rest.copy()
    spread_lo = rest.copy()
    for k in range(2, int(need[long_enough].max(initial=1)) + 1):
        take = long_enough & (need >= k)
        v = flat[np.where(take, ends - k, 0)]
        spread_hi = np.where(take, np.maximum(spread_hi, v), spread_hi)
        spread_lo = np.where(take, np.minimum(spread_lo, v), spread_lo)
    at_rest &= (spread_hi - spread_lo) <= band
    # Settling: the first sample of the final run of samples equal to the rest position.
    row_of = np.repeat(np.arange(n), lengths)
    local = np.arange(len(flat)) - offsets[row_of]
    moving = flat != rest[row_of]
    last_moving = np.full(n, -1, dtype=np.int64)
    np.maximum.at(last_moving, row_of[moving], local[moving])
    settling = (last_moving + 1) * period
    return rest.astype(np.int64), at_rest, settling
