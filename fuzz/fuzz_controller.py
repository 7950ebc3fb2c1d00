"""Fuzz harness of the controller reader: the input is a controller table given to five commands.

Every input is written as ``controller.json`` and read by each command that takes a controller
table (:func:`toolkit.controller.load_controller`):

* ``toolkit export controller.json --uncertified --target python --out python``, and the same
  with ``--target c --dac-bits 16 --dac-full-scale 100``, ``--target ros1 --counts-per-rev 4096
  --joint-name j1`` and ``--target ros2 --counts-per-rev 4096``; each export written must hold no
  hostile text (the marker ``PWNED`` of :data:`fuzz._inert.HOSTILE`, which the mutator puts in
  strings) and every generated file must still parse in its language
  (:func:`fuzz._inert.check_inert`)
* ``toolkit plan controller.json --validate --repeats 1 --out validation_plan.parquet``
* ``toolkit certify controller.json fuzz/data/validation.parquet --out certified.json`` (a
  validation log of the seed table ``seed-design.json``, :mod:`fuzz.make_seeds`)
* ``toolkit verify controller.json --runtime reference --episodes 1 --targets 3 --baseline none``,
  unless the table's ``pulse_period`` exceeds :data:`LONGEST_PULSE_PERIOD` (a valid table, but
  each of its pulses would be simulated for that long: not a finding, just slow)

Structure-aware mutations: :func:`fuzz._mutate.mutate_json` (values replaced by others of their
type or of another, NaN, infinities, 400-digit integers; keys and list items removed or doubled).

Run: ``python -m fuzz.fuzz_controller [libFuzzer options] [corpus ...]``.
"""

from __future__ import annotations

import json
from pathlib import Path

from fuzz._cli import ContractViolation, run_checked, workdir
from fuzz._inert import check_inert
from fuzz._mutate import mutate_json

__all__ = ["LONGEST_PULSE_PERIOD", "TARGET", "VALIDATION", "check", "mutate"]

TARGET = "controller"
mutate = mutate_json
#: The validation log ``certify`` is given beside each input.
VALIDATION = Path(__file__).resolve().parent / "data" / "validation.parquet"
#: ``verify`` simulates each pulse period on the rig: tables with longer ones are not verified [s].
LONGEST_PULSE_PERIOD = 0.2


def _slow_to_verify(data: bytes) -> bool:
    """Whether the document parses and has a pulse period longer than the fuzzer can simulate."""
    try:
        doc = json.loads(data)
    except (ValueError, RecursionError):
        return False  # verify refuses it at once
    period = doc.get("pulse_period") if isinstance(doc, dict) else None
    return isinstance(period, int | float) and period > LONGEST_PULSE_PERIOD


def check(data: bytes) -> None:
    """Run the commands that read a controller table on the input; assert the error contract.

    Parameters
    ----------
    data : bytes
        The bytes of a controller table (JSON).

    Raises
    ------
    fuzz._cli.ContractViolation
        On a finding; any other exception escaping a command is one too.
    """
    with workdir() as work:
        table = str(work / "controller.json")
        (work / "controller.json").write_bytes(data)
        names = ("python", "c", "ros1", "ros2", "plan.parquet", "cert.json")
        out = {name: str(work / name) for name in names}
        exports = {
            "python": [],
            "c": ["--dac-bits", "16", "--dac-full-scale", "100"],
            "ros1": ["--counts-per-rev", "4096", "--joint-name", "j1"],
            "ros2": ["--counts-per-rev", "4096"],
        }
        for target, options in exports.items():
            done = run_checked(
                [
                    *("export", table, "--uncertified", "--target", target),
                    *options,
                    *("--out", out[target]),
                ],
                work=work,
                outputs=[target],
            )
            if done.code == 0:
                try:
                    check_inert(work / target)
                except AssertionError as err:
                    raise ContractViolation(f"export --target {target}: {err}") from None
        run_checked(
            ["plan", table, "--validate", "--repeats", "1", "--out", out["plan.parquet"]],
            work=work,
            outputs=["plan.parquet"],
            written_on_success=False,  # a table without pulses has nothing to validate
        )
        run_checked(
            ["certify", table, str(VALIDATION), "--out", out["cert.json"]],
            work=work,
            outputs=["cert.json"],
        )
        if _slow_to_verify(data):
            return
        run_checked(
            [
                *("verify", table, "--runtime", "reference"),
                *("--episodes", "1", "--targets", "3", "--baseline", "none"),
            ],
            work=work,
            verdict="FAILED",
        )


if __name__ == "__main__":
    from fuzz._atheris import fuzz

    fuzz(check, mutate)
