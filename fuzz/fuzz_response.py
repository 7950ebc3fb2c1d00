"""Fuzz harness of the response reader: the input is a response table given to ``design``.

``toolkit design response.parquet --alpha 0.5 --range 128 --out controller.json
--allow-few-repeats`` (the design itself, not its refusal of a small log). Structure-aware
mutations: :func:`fuzz._mutate.mutate_parquet` (cells, types, columns, rows, the
``toolkit.response`` metadata JSON, writer options).

Run: ``python -m fuzz.fuzz_response [libFuzzer options] [corpus ...]``.
"""

from __future__ import annotations

from fuzz._cli import run_checked, workdir
from fuzz._limits import too_long
from fuzz._mutate import mutate_parquet

__all__ = ["TARGET", "check", "mutate"]

TARGET = "response"
mutate = mutate_parquet


def check(data: bytes) -> None:
    """Run ``toolkit design`` on the input and assert the command line's error contract.

    Parameters
    ----------
    data : bytes
        The bytes of a response table (Parquet).

    Raises
    ------
    fuzz._cli.ContractViolation
        On a finding; any other exception escaping the command is one too.
    """
    if too_long(data):  # a valid file that takes minutes: not a finding (fuzz/_limits.py)
        return
    with workdir() as work:
        (work / "response.parquet").write_bytes(data)
        run_checked(
            [
                "design",
                str(work / "response.parquet"),
                "--alpha",
                "0.5",
                "--range",
                "128",
                "--out",
                str(work / "controller.json"),
                "--allow-few-repeats",  # fuzz the design, not its refusal of small logs
            ],
            work=work,
            outputs=["controller.json"],
        )


if __name__ == "__main__":
    from fuzz._atheris import fuzz

    fuzz(check, mutate)
