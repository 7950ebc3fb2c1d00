"""Fuzz harness of the plan reader: the input is a plan given to ``simulate --plan``.

``toolkit simulate --plan plan.parquet --reps 2 --out experiments.parquet`` (the one command that
reads a plan back; ``toolkit campaign`` reads only the plans it wrote, through the same reader).
A plan whose simulation would be long (more than :data:`MOST_EXPERIMENTS` experiments, or a pulse
of more than :data:`MOST_SAMPLES` control samples) is a valid plan, not a finding: it is read
through the library's reader (:func:`toolkit.sim.shapes.read_plan`, which must return or raise a
toolkit error) and not simulated. Structure-aware mutations: :func:`fuzz._mutate.mutate_parquet`
(cells, types, columns, rows, the ``toolkit.plan`` metadata JSON, writer options).

Run: ``python -m fuzz.fuzz_plan [libFuzzer options] [corpus ...]``.
"""

from __future__ import annotations

import math
from pathlib import Path

from fuzz._cli import run_checked, workdir
from fuzz._mutate import mutate_parquet

__all__ = ["MOST_EXPERIMENTS", "MOST_SAMPLES", "REPS", "TARGET", "check", "mutate"]

TARGET = "plan"
mutate = mutate_parquet
#: ``--reps``: the repeats of a row whose ``repeats`` is null [-].
REPS = 2
#: The most experiments a plan may ask for to be simulated in a fuzz run [-].
MOST_EXPERIMENTS = 24
#: The longest pulse simulated in a fuzz run [control samples of the paper rig] (a pulse of 1 s
#: took 8 s per experiment).
MOST_SAMPLES = 100


def _cheap(path: Path) -> bool:
    """Whether the plan is refused by its reader or is quick to simulate on the paper rig."""
    from toolkit.errors import ToolkitError
    from toolkit.sim import load_rig
    from toolkit.sim.shapes import read_plan

    try:
        shapes = read_plan(path)
    except ToolkitError:
        return True  # the command fails the same way, at once
    except Exception:
        return True  # a finding: the command shows its traceback
    period = load_rig("paper").sample_period
    experiments, longest = 0, 0.0
    for shape in shapes:
        experiments += REPS if shape.repeats is None else shape.repeats
        if shape.rectangular:
            samples = (shape.duration or 0.0) / period
        else:
            samples = len(shape.torque or ()) * (shape.sample_period or 0.0) / period
        longest = max(longest, samples if math.isfinite(samples) else 0.0)
    return experiments <= MOST_EXPERIMENTS and longest <= MOST_SAMPLES


def check(data: bytes) -> None:
    """Run ``toolkit simulate --plan`` on the input and assert the command line's error contract.

    Parameters
    ----------
    data : bytes
        The bytes of a plan (Parquet).

    Raises
    ------
    fuzz._cli.ContractViolation
        On a finding; any other exception escaping the command (or the reader) is one too.
    """
    with workdir() as work:
        plan = work / "plan.parquet"
        plan.write_bytes(data)
        if not _cheap(plan):
            return
        run_checked(
            [
                "simulate",
                "--plan",
                str(plan),
                "--reps",
                str(REPS),
                "--out",
                str(work / "experiments.parquet"),
            ],
            work=work,
            outputs=["experiments.parquet"],
        )


if __name__ == "__main__":
    from fuzz._atheris import fuzz

    fuzz(check, mutate)
