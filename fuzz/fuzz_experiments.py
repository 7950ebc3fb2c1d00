"""Fuzz harness of the experiments reader: the input is an experiments log given to ``ingest``.

``toolkit ingest FILE --out response.parquet``: the input is written as ``experiments.parquet``
when it starts with Parquet's magic ``PAR1``, as ``experiments.csv`` otherwise (so the CSV reader
is fuzzed by what the byte mutations make of the text seeds). Structure-aware mutations:
:func:`fuzz._mutate.mutate_parquet` (cells, types, columns, rows, metadata, writer options).

Run: ``python -m fuzz.fuzz_experiments [libFuzzer options] [corpus ...]``.
"""

from __future__ import annotations

from fuzz._cli import run_checked, workdir
from fuzz._limits import too_long
from fuzz._mutate import mutate_parquet

__all__ = ["TARGET", "check", "mutate"]

TARGET = "experiments"
mutate = mutate_parquet


def check(data: bytes) -> None:
    """Run ``toolkit ingest`` on the input and assert the command line's error contract.

    Parameters
    ----------
    data : bytes
        The bytes of an experiments log (Parquet or CSV).

    Raises
    ------
    fuzz._cli.ContractViolation
        On a finding; any other exception escaping the command is one too.
    """
    if too_long(data):  # a valid file that takes minutes: not a finding (fuzz/_limits.py)
        return
    with workdir() as work:
        name = "experiments.parquet" if data[:4] == b"PAR1" else "experiments.csv"
        (work / name).write_bytes(data)
        run_checked(
            ["ingest", str(work / name), "--out", str(work / "response.parquet")],
            work=work,
            outputs=["response.parquet"],
        )


if __name__ == "__main__":
    from fuzz._atheris import fuzz

    fuzz(check, mutate)
