"""The ``toolkit`` command: each command parses, calls one library function and prints.

Errors of the toolkit become one line on stderr and an exit code: 2 for usage and data errors, 1
for a well-posed problem without a solution (no design at the requested alpha).
"""

from __future__ import annotations

import functools
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from toolkit.errors import ToolkitError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Precise positioning with fuzzy-logic torque pulses: simulate, ingest, design, export, "
    "verify.",
)

F = TypeVar("F", bound=Callable[..., Any])


@app.callback()
def _root() -> None:
    """Precise positioning with fuzzy-logic torque pulses (Popović, Gorinevsky, Goldenberg)."""


def _fail(message: str, code: int) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def handles_errors(command: F) -> F:
    """Turn the toolkit's exceptions into one line on stderr and their exit code."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except ToolkitError as err:
            _fail(str(err), err.exit_code)
        except (FileExistsError, FileNotFoundError, IsADirectoryError, PermissionError) as err:
            _fail(str(err), 2)

    return wrapper  # type: ignore[return-value]


@app.command()
@handles_errors
def ingest(
    experiments: Annotated[
        list[Path], typer.Argument(help="Parquet files or directory datasets of experiments.")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="The response table to write.")],
    map_: Annotated[
        list[str] | None,
        typer.Option(
            "--map", help="Column mapping CANONICAL=SOURCE, e.g. final_position=theta_end."
        ),
    ] = None,
    centre: Annotated[
        str, typer.Option(help="Centre of the distribution: midrange, median or mean.")
    ] = "midrange",
    coverage: Annotated[
        float | None, typer.Option(help="Coverage of the inflated bounds (0..1).")
    ] = None,
    confidence: Annotated[
        float | None, typer.Option(help="Confidence of the inflated bounds (0..1).")
    ] = None,
    window: Annotated[
        int | None, typer.Option(help="Neighbouring amplitudes pooled per side for the bounds.")
    ] = None,
    bounds: Annotated[bool, typer.Option(help="Compute the inflated bounds.")] = True,
    fit: Annotated[bool, typer.Option(help="Fit monotone centre curves and envelopes.")] = True,
    amplitude_decimals: Annotated[
        int, typer.Option(help="Pulse shapes match on amplitude rounded to this many decimals.")
    ] = 6,
    duration_decimals: Annotated[
        int, typer.Option(help="... and on duration [s] rounded to this many decimals.")
    ] = 7,
    settle_window: Annotated[
        float, typer.Option(help="A logged trajectory is at rest over its last window [s].")
    ] = 0.02,
    settle_band: Annotated[
        int, typer.Option(help="Largest spread over that window counted as rest [counts].")
    ] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Validate experiment logs and write the displacement statistics per pulse shape."""
    from toolkit.ingest import ingest as run
    from toolkit.ingest import parse_mapping

    response = run(
        experiments,
        mapping=parse_mapping(map_ or []),
        centre=centre,
        coverage=coverage,
        confidence=confidence,
        window=window,
        bounds=bounds,
        fit=fit,
        amplitude_decimals=amplitude_decimals,
        duration_decimals=duration_decimals,
        settle_window=settle_window,
        settle_band=settle_band,
    )
    response.write(out)
    if as_json:
        typer.echo(json.dumps(response.to_json(), indent=2, sort_keys=True, allow_nan=False))
    else:
        typer.echo(response.summary())
        for warning in response.warnings:
            typer.echo(f"warning: {warning}", err=True)
        typer.echo(f"wrote {out}")


def main() -> None:
    """Console-script entry point."""
    app(prog_name="toolkit")


if __name__ == "__main__":
    sys.exit(main())
