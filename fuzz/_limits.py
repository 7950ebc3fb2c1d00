"""Inputs too costly to run in a fuzz loop: valid artefacts that only take long, not findings.

A pulse of millions of samples (a list column that Parquet compresses to a few bytes, or a
rectangular pulse of 10 ms at a sample period of 1 ns) makes ``design`` validate and write a table
of millions of samples: minutes per input (12 for that one), for a file that is well-formed. The
harnesses skip such inputs (they count as passed), so the fuzzer spends its time on the readers'
checks.
"""

from __future__ import annotations

import io

__all__ = ["LONGEST_LIST", "too_long"]

#: The longest list (torque samples, position record) a harness runs [elements].
LONGEST_LIST = 4096


def too_long(data: bytes) -> bool:
    """Whether a Parquet input holds a list, or a rectangular pulse (``duration`` over
    ``sample_period``), longer than :data:`LONGEST_LIST`.

    Parameters
    ----------
    data : bytes
        The input.

    Returns
    -------
    bool
        False for anything pyarrow cannot read (the readers refuse it at once).
    """
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(io.BytesIO(data))
        for column in table.columns:
            if pa.types.is_list(column.type) or pa.types.is_large_list(column.type):
                longest = pc.max(pc.list_value_length(column)).as_py()
                if longest is not None and longest > LONGEST_LIST:
                    return True
        if {"duration", "sample_period"} <= set(table.column_names):
            samples = pc.abs(
                pc.divide(
                    pc.cast(table.column("duration"), pa.float64()),
                    pc.cast(table.column("sample_period"), pa.float64()),
                )
            )
            finite = pc.filter(samples, pc.is_finite(samples))  # inf: refused at once
            longest = pc.max(finite).as_py()
            if longest is not None and longest > LONGEST_LIST:
                return True
    except Exception:  # any damage: the reader's to report
        return False
    return False
