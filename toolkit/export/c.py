"""Export target ``c``: the C99 runtime, its generated table, build files, example and tests.

The folder holds the hand-written runtime ``pulse_controller.h`` / ``pulse_controller.c``
(copied verbatim from ``templates/c``), the generated ``pulse_table.c`` (the const table, every
number a C99 hexadecimal floating constant, exact in float32) and ``pulse_table.h`` (its
declaration, capacity, deadzone, range and pulse count), and nothing with a ``main``;
``examples/main.c`` (a control-loop skeleton with stubs for the encoder, the amplifier and the
timer, and a simulated joint behind ``PC_EXAMPLE_SIMULATE``) and ``tests/test_pulse_controller.c``
live below it, with ``CMakeLists.txt``, ``Makefile`` and ``test_vectors/``.

The no-FPU option (``dac_bits``, ``dac_full_scale``) adds an integer table of DAC codes and its
own vectors. Its arithmetic, implemented by ``pc_pulse_dac`` and referenced here by
:func:`pulse_dac`, is exact integer arithmetic:

- node codes ``C_j[i] = round(Q_j[i] · code_max / full_scale)`` with ``code_max = 2^(bits−1) − 1``,
  rounding halves away from zero, computed with exact rationals at export time;
- the same deadzone, ends and bracket as the float runtime; in the bracket
  ``d_j <= e < d_{j+1}``, with ``num = e − d_j`` and ``den = d_{j+1} − d_j``:
  ``code[i] = C_j[i] + round(num · (C_{j+1}[i] − C_j[i]) / den)``, halves away from zero, in
  64-bit integers (``num < 2^24``, ``|difference| < 2^25``: the product stays below 2^49).

Each DAC sample is then within one code (one LSB, ``full_scale / code_max`` [N·m]) of the float
pulse: half a code from rounding the nodes, half a code from rounding the blend.

:class:`CRuntime` compiles an export back into a shared library (``gcc``, :data:`CFLAGS`) and
calls it through ``ctypes``, for ``toolkit verify``.
"""

from __future__ import annotations

import ctypes
import math
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.controller import (
    EXHAUSTIVE_BEYOND,
    INT32_MAX,
    INT32_MIN,
    ControllerTable,
    agreement_errors,
    agreement_window,
    pulse,
    saturate_int32,
)
from toolkit.errors import DataError, UsageError
from toolkit.export.common import (
    Bundle,
    Provenance,
    Runtime,
    bits_hex,
    c_float,
    check_c_identifier,
    f32_bits,
    provenance,
    read_provenance,
    render,
    template_text,
    wrap,
)

__all__ = [
    "CFLAGS",
    "COMPILER",
    "DEFAULT_NAME",
    "OPTIONS",
    "VECTOR_MARGIN",
    "CRuntime",
    "DacTable",
    "build",
    "dac_table",
    "find_compiler",
    "pulse_dac",
    "pulse_table_sources",
    "torque_direction",
    "vector_coverage",
    "vector_errors",
    "vector_span",
]

DEFAULT_NAME = "PC_TABLE"
OPTIONS: dict[str, str] = {
    "dac_bits": "width of a signed DAC for the integer (no-FPU) runtime, 2..24 [bits]",
    "dac_full_scale": "torque of the DAC's largest code, at least every node torque [N·m]",
}
"""Target options: option name -> description."""

VECTOR_MARGIN = 50
"""Test vectors cover every error within the range (or the outermost node) plus this [counts]."""

MAX_PERIOD_NS = 2**32 - 1
"""Largest period the DAC table holds, in nanoseconds in a uint32 [ns]."""

COMPILER = "gcc"
"""The compiler :class:`CRuntime` builds an export with."""
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-pedantic")
"""How :class:`CRuntime` compiles the C export (``-std=c99`` also turns floating-point
contraction off)."""


# ---------------------------------------------------------------------------------------------
# The integer DAC runtime: its table and its reference
# ---------------------------------------------------------------------------------------------
def _round_half_away(value: Fraction) -> int:
    """The nearest integer to an exact rational, halves away from zero."""
    magnitude = abs(value)
    n = math.floor(magnitude + Fraction(1, 2))
    return n if value >= 0 else -n


def _div_round(a: int, b: int) -> int:
    """round(a / b) for integers with b > 0, halves away from zero (``pc_div_round``)."""
    if b <= 0:
        raise ValueError("the divisor must be positive")
    if a >= 0:
        return (2 * a + b) // (2 * b)
    return -((-2 * a + b) // (2 * b))


@dataclass(frozen=True)
class DacTable:
    """The controller table in signed DAC codes, for firmware without an FPU.

    Parameters
    ----------
    dac_bits : int
        DAC width [bits].
    full_scale : float
        Torque of the code ``code_max`` [N·m].
    code_max : int
        ``2^(dac_bits − 1) − 1``.
    displacements : tuple of int
        Node displacements [counts].
    codes : tuple of tuple of int
        Node pulses in DAC codes, one per sample period.
    deadzone : int
        No pulse for ``|error| <= deadzone`` [counts].
    sample_period_ns, pulse_period_ns : int
        The periods, rounded to the nanosecond [ns].
    """

    dac_bits: int
    full_scale: float
    code_max: int
    displacements: tuple[int, ...]
    codes: tuple[tuple[int, ...], ...]
    deadzone: int
    sample_period_ns: int
    pulse_period_ns: int

    @property
    def lsb(self) -> float:
        """Torque of one code [N·m]."""
        return self.full_scale / self.code_max

    @property
    def capacity(self) -> int:
        """Longest pulse [samples]."""
        return max(len(c) for c in self.codes)


def _period_ns(seconds: float, what: str) -> int:
    ns = round(Fraction(seconds) * 10**9)
    if not 0 < ns <= MAX_PERIOD_NS:
        raise UsageError(f"{what} {seconds} s does not fit the DAC table's uint32 nanoseconds")
    return ns


def dac_table(table: ControllerTable, dac_bits: int, full_scale: float) -> DacTable:
    """Round a controller table's node pulses to DAC codes.

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    dac_bits : int
        Width of the signed DAC, 2..24 [bits].
    full_scale : float
        Torque of the largest code ``2^(dac_bits − 1) − 1`` [N·m].

    Raises
    ------
    UsageError
        For bits out of range, a full scale that is not positive, or a node torque beyond the full
        scale (clipping a node would break the certificate of condition (10)).
    """
    if isinstance(dac_bits, bool) or not isinstance(dac_bits, int | np.integer):
        raise UsageError(f"dac_bits must be an integer, got {dac_bits!r}")
    if not 2 <= int(dac_bits) <= 24:
        raise UsageError(f"dac_bits must be between 2 and 24, got {dac_bits}")
    try:
        fs = float(full_scale)
    except (TypeError, ValueError):
        raise UsageError(f"dac_full_scale must be a number, got {full_scale!r}") from None
    if not (math.isfinite(fs) and fs > 0):
        raise UsageError(f"dac_full_scale must be a positive torque [N·m], got {full_scale!r}")
    bits = int(dac_bits)
    code_max = 2 ** (bits - 1) - 1
    scale = Fraction(code_max) / Fraction(fs)
    codes = []
    for k, q in enumerate(table.torques):
        peak = float(np.max(np.abs(q))) if q.size else 0.0
        if peak > fs:
            raise UsageError(
                f"node {k + 1} has a torque of {peak:g} N·m beyond the DAC full scale {fs:g} N·m "
                "(clipping would change the pulse and void condition (10)); raise dac_full_scale"
            )
        codes.append(tuple(_round_half_away(Fraction(float(v)) * scale) for v in q))
    return DacTable(
        dac_bits=bits,
        full_scale=fs,
        code_max=code_max,
        displacements=tuple(int(d) for d in table.displacements),
        codes=tuple(codes),
        deadzone=table.deadzone,
        sample_period_ns=_period_ns(table.sample_period, "sample_period"),
        pulse_period_ns=_period_ns(table.pulse_period, "pulse_period"),
    )


def pulse_dac(dac: DacTable, error_counts: int) -> list[int]:
    """Reference of ``pc_pulse_dac``: the pulse for an error in DAC codes (exact integers).

    Parameters
    ----------
    dac : DacTable
        The DAC table.
    error_counts : int
        Desired minus measured position [counts]; saturated to int32.

    Returns
    -------
    list of int
        DAC codes, one per sample period; empty inside the deadzone.
    """
    e = saturate_int32(error_counts)
    if -dac.deadzone <= e <= dac.deadzone:
        return []
    d = dac.displacements
    if e < d[0]:
        return list(dac.codes[0])
    if e >= d[-1]:
        return list(dac.codes[-1])
    j = int(np.searchsorted(np.asarray(d), e, side="right")) - 1
    left, right = dac.codes[j], dac.codes[j + 1]
    n = max(len(left), len(right))
    lp = list(left) + [0] * (n - len(left))
    rp = list(right) + [0] * (n - len(right))
    num, den = e - d[j], d[j + 1] - d[j]
    return [a + _div_round(num * (b - a), den) for a, b in zip(lp, rp, strict=True)]


# ---------------------------------------------------------------------------------------------
# Test vectors
# ---------------------------------------------------------------------------------------------
def vector_span(table: ControllerTable) -> int:
    """R: the vectors cover every error in [-R, R] and the int32 extremes [counts].

    Parameters
    ----------
    table : ControllerTable
        The controller table.

    Returns
    -------
    int
        The larger of the range and the outermost node's displacement, plus
        :data:`VECTOR_MARGIN` [counts].
    """
    outer = int(np.max(np.abs(table.displacements)))
    return max(table.range, outer) + VECTOR_MARGIN


def vector_errors(table: ControllerTable) -> list[int]:
    """Every error the vectors list, in order: -R .. R, then INT32_MIN and INT32_MAX.

    Beyond the range plus :data:`VECTOR_MARGIN` and
    :data:`toolkit.controller.EXHAUSTIVE_BEYOND`, the errors between -R and R are sampled
    (:func:`toolkit.controller.agreement_errors`): a node 2**23 counts out would otherwise take
    2**24 records.

    Parameters
    ----------
    table : ControllerTable
        The controller table; R is its :func:`vector_span`.

    Returns
    -------
    list of int
        The errors [counts].
    """
    return agreement_errors(table, VECTOR_MARGIN)


def vector_coverage(table: ControllerTable) -> str:
    """What the vectors cover, in words: ``every error in ±178 counts`` (or, with nodes far
    beyond the range, where the sampled errors begin).

    Parameters
    ----------
    table : ControllerTable
        The controller table.

    Returns
    -------
    str
        The phrase, for the summary and the export's README.
    """
    every, span = agreement_window(table, VECTOR_MARGIN)
    if every == span:
        return f"every error in ±{span} counts"
    return (
        f"every error in ±{every} counts and, out to ±{span}, those within {VECTOR_MARGIN} of "
        f"a node and {EXHAUSTIVE_BEYOND} spread between neighbouring nodes"
    )


def _runs(errors: list[int], values: list[tuple[Any, ...]]) -> list[tuple[int, int, tuple]]:
    """Consecutive errors with equal values merged into (first, last, values)."""
    out: list[tuple[int, int, tuple]] = []
    for e, v in zip(errors, values, strict=True):
        if out and out[-1][1] == e - 1 and out[-1][2] == v:
            out[-1] = (out[-1][0], e, v)
        else:
            out.append((e, e, v))
    return out


_VECTOR_HEADER = """\
# {title}
# Generated by `toolkit export --target c` (pulse-toolkit {version}) from the reference
# {reference}.
{provenance}
#
# Format: text, one record per line, fields separated by single spaces; lines starting with '#'
# are comments. A record is
#     FIRST LAST N S1 S2 ... SN
# meaning: for every integer error e with FIRST <= e <= LAST, {call} returns
# N samples equal to S1 .. SN. {sample}
# The records cover {coverage}
"""


def _vectors(
    table: ControllerTable,
    prov: Provenance,
    values: list[tuple[str, ...]],
    *,
    title: str,
    reference: str,
    call: str,
    sample: str,
) -> str:
    """A test-vector file: the header, then runs of errors with the same expected samples."""
    every, span = agreement_window(table, VECTOR_MARGIN)
    extremes = f"the int32 extremes {INT32_MIN} and {INT32_MAX}."
    if every == span:
        coverage = (
            f"every integer error from -{span} to {span} (the range or the outermost node,\n"
            f"# plus {VECTOR_MARGIN}) and {extremes}"
        )
    else:
        coverage = (
            f"every integer error from -{every} to {every} (the range plus {VECTOR_MARGIN}\n"
            f"# and {EXHAUSTIVE_BEYOND}); out to the outermost node plus {VECTOR_MARGIN}, "
            f"±{span}, those within\n# {VECTOR_MARGIN} of a node and {EXHAUSTIVE_BEYOND} spread "
            f"evenly between neighbouring nodes; and\n# {extremes}"
        )
    head = _VECTOR_HEADER.format(
        title=title,
        version=prov.exported_with,
        reference=reference,
        provenance=prov.comment("# "),
        call=call,
        sample=sample,
        coverage=coverage,
    )
    runs = _runs(vector_errors(table), values)
    lines = [f"{a} {b} {len(v)}" + "".join(f" {s}" for s in v) for a, b, v in runs]
    return head + "\n".join(lines) + "\n"


def _float_vectors(table: ControllerTable, prov: Provenance) -> str:
    """The float runtime's test vectors (``test_vectors/pulse.txt``).

    Parameters
    ----------
    table : ControllerTable
        The controller table; the expected pulses are the reference
        :func:`toolkit.controller.pulse`.
    prov : Provenance
        The table's provenance, for the header.

    Returns
    -------
    str
        The file: its header, then one record per run of errors with the same samples, each
        sample the binary32 bit pattern in hexadecimal.
    """
    values = [tuple(bits_hex(v) for v in pulse(table, e)) for e in vector_errors(table)]
    return _vectors(
        table,
        prov,
        values,
        title="pulse_controller test vectors: pc_pulse (float32)",
        reference="toolkit.controller.pulse",
        call="pc_pulse(&table, e, torque, capacity)",
        sample="Each S is the IEEE-754 binary32\n# bit pattern of a torque sample [N*m], "
        "8 hexadecimal digits, most significant first.",
    )


def _dac_vectors(table: ControllerTable, dac: DacTable, prov: Provenance) -> str:
    """The DAC runtime's test vectors (``test_vectors/pulse_dac.txt``).

    Parameters
    ----------
    table : ControllerTable
        The controller table (the errors the vectors cover).
    dac : DacTable
        The table in DAC codes; the expected pulses are :func:`pulse_dac`.
    prov : Provenance
        The table's provenance, for the header.

    Returns
    -------
    str
        The file: its header, then one record per run of errors with the same codes, each code
        a signed decimal integer.
    """
    values = [tuple(str(c) for c in pulse_dac(dac, e)) for e in vector_errors(table)]
    return _vectors(
        table,
        prov,
        values,
        title=f"pulse_controller test vectors: pc_pulse_dac ({dac.dac_bits}-bit DAC codes)",
        reference="toolkit.export.c.pulse_dac",
        call="pc_pulse_dac(&table, e, codes, capacity)",
        sample=f"Each S is a signed DAC code in decimal\n# (code {dac.code_max} = "
        f"{dac.full_scale!r} N*m).",
    )


# ---------------------------------------------------------------------------------------------
# Sources
# ---------------------------------------------------------------------------------------------
def _node_label(table: ControllerTable, k: int) -> str:
    node = table.to_dict()["nodes"][k]
    amp, dur = node.get("amplitude"), node.get("duration")
    shape = f", {amp:g} N*m x {dur:g} s" if amp is not None and dur is not None else ""
    return f"node {k + 1}: displacement {int(table.displacements[k])} counts{shape}"


def _array_body(table: ControllerTable, literal: list[list[str]]) -> str:
    """Per-node rows of an initializer, each node behind a comment."""
    rows = []
    for k, items in enumerate(literal):
        rows.append(f"    /* {_node_label(table, k)}, {len(items)} samples */")
        if items:
            rows.append(wrap(items, indent="    ", width=96, sep=", ") + ",")
    if not any(literal):
        rows.append("    0 /* no samples: placeholder, never read */")
    return "\n".join(rows)


def _macro(symbol: str, suffix: str) -> str:
    return f"{symbol.upper()}_{suffix}"


def pulse_table_sources(
    table: ControllerTable, symbol: str, dac: DacTable | None, prov: Provenance
) -> tuple[str, str]:
    """``pulse_table.c`` and ``pulse_table.h`` for a table.

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    symbol : str
        Symbol of the generated table, a checked C identifier (:func:`check_c_identifier`).
    dac : DacTable or None
        The table in DAC codes, defined as ``SYMBOL_DAC``; None for the float table only.
    prov : Provenance
        The table's provenance, for the header comments.

    Returns
    -------
    source, header : str
        The text of ``pulse_table.c`` and of ``pulse_table.h``.
    """
    prefix = symbol.lower() + "_"
    offsets = np.concatenate([[0], np.cumsum([len(q) for q in table.torques])]).astype(int)
    n_samples = max(int(offsets[-1]), 1)
    dac_symbol = f"{symbol}_DAC"
    common = {
        "toolkit_version": prov.exported_with,
        "provenance": prov.comment(" * "),
        "prefix": prefix,
        "symbol": symbol,
        "n_nodes": len(table.torques),
        "n_offsets": len(offsets),
        "n_samples": n_samples,
        "deadzone": table.deadzone,
        "capacity": table.capacity,
    }
    dac_block = ""
    dac_declaration = ""
    if dac is not None:
        dac_block = render(
            "c/pulse_table_dac.c.in",
            {
                **common,
                "dac_symbol": dac_symbol,
                "dac_bits": dac.dac_bits,
                "code_max": dac.code_max,
                "full_scale": f"{dac.full_scale!r}",
                "lsb": f"{dac.lsb:.9g}",
                "codes": _array_body(table, [[str(v) for v in c] for c in dac.codes]),
                "sample_period_ns": dac.sample_period_ns,
                "pulse_period_ns": dac.pulse_period_ns,
            },
        )
        dac_declaration = (
            f"/* The same table in {dac.dac_bits}-bit DAC codes (code {dac.code_max} = "
            f"{dac.full_scale!r} N*m). */\nextern const pc_dac_table {dac_symbol};\n"
        )
    source = render(
        "c/pulse_table.c.in",
        {
            **common,
            "displacements": wrap(
                [str(int(d)) for d in table.displacements], indent="    ", width=96
            ),
            "offsets": wrap([str(int(o)) for o in offsets], indent="    ", width=96),
            "torques": _array_body(table, [[c_float(v) for v in q] for q in table.torques]),
            "sample_period": c_float(table.sample_period),
            "pulse_period": c_float(table.pulse_period),
            "sample_period_dec": f"{table.sample_period!r}",
            "pulse_period_dec": f"{table.pulse_period!r}",
            "dac_block": dac_block,
        },
    )
    header = render(
        "c/pulse_table.h.in",
        {
            **common,
            "guard": f"PULSE_TABLE_{symbol.upper()}_H",
            "capacity_macro": _macro(symbol, "CAPACITY"),
            "deadzone_macro": _macro(symbol, "DEADZONE"),
            "range_macro": _macro(symbol, "RANGE"),
            "range": table.range,
            "max_pulses_macro": _macro(symbol, "MAX_PULSES"),
            "max_pulses": table.max_pulses,
            "dac_declaration": dac_declaration,
        },
    )
    return source, header


def _example_errors(table: ControllerTable) -> list[int]:
    """Default targets of ``examples/main.c``: the deadzone, within the range, beyond it."""
    r, dz = table.range, table.deadzone
    picks = {-(r + 1), -r, -(r // 2), -(dz + 1), 0, dz + 1, r // 2, r, r + 1}
    return sorted(int(e) for e in picks)


def torque_direction(table: ControllerTable) -> str:
    """Which way positive torque moves the encoder in a table, as its nodes show it.

    Node ``j``'s pulse moved the joint by ``d_j`` counts on the rig, so a node with ``d_j > 0``
    and positive torque says that positive torque makes the encoder count up.

    Parameters
    ----------
    table : ControllerTable
        The controller table.

    Returns
    -------
    str
        A sentence for the generated comments and README, e.g. ``"Here positive torque makes
        the encoder count down (see the node torques)."``.
    """
    signs = set()
    for d, q in zip(table.displacements, table.torques, strict=True):
        total = float(np.sum(q, dtype=np.float64))
        if d != 0 and total != 0.0 and math.isfinite(total):
            signs.add(int(np.sign(d)) * (1 if total > 0 else -1))
    if signs == {1}:
        return "Here positive torque makes the encoder count up (see the node torques)."
    if signs == {-1}:
        return "Here positive torque makes the encoder count down (see the node torques)."
    return "Here the node torques have mixed signs: the table alone sets the direction."


def build(
    table: ControllerTable,
    *,
    name: str | None = None,
    dac_bits: int | None = None,
    dac_full_scale: float | None = None,
) -> Bundle:
    """The files of the C export.

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    name : str, optional
        Symbol of the generated table (default ``PC_TABLE``): a C identifier. The DAC table is
        ``NAME_DAC``; macros ``NAME_CAPACITY``, ``NAME_DEADZONE``, ``NAME_RANGE`` and
        ``NAME_MAX_PULSES`` (upper case).
    dac_bits : int, optional
        Width of a signed DAC for the integer runtime ``pc_pulse_dac``, 2..24 [bits].
    dac_full_scale : float, optional
        Torque of the DAC's largest code [N·m]; with ``dac_bits``.
    """
    symbol = check_c_identifier(DEFAULT_NAME if name is None else name, what="table symbol")
    if (dac_bits is None) != (dac_full_scale is None):
        raise UsageError("the DAC runtime needs both dac_bits and dac_full_scale")
    dac = None if dac_bits is None else dac_table(table, dac_bits, dac_full_scale)  # type: ignore[arg-type]
    prov = provenance(table)
    source, header = pulse_table_sources(table, symbol, dac, prov)
    capacity_macro = _macro(symbol, "CAPACITY")
    values = {
        "toolkit_version": prov.exported_with,
        "symbol": symbol,
        "dac_symbol": f"{symbol}_DAC",
        "have_dac": 1 if dac is not None else 0,
        "capacity_macro": capacity_macro,
        "deadzone_macro": _macro(symbol, "DEADZONE"),
        "range_macro": _macro(symbol, "RANGE"),
        "max_pulses_macro": _macro(symbol, "MAX_PULSES"),
        "direction": torque_direction(table),
        "sample_period_bits": f"0x{f32_bits(table.sample_period):08x}",
        "pulse_period_bits": f"0x{f32_bits(table.pulse_period):08x}",
        "sample_period_ns": dac.sample_period_ns if dac else 0,
        "pulse_period_ns": dac.pulse_period_ns if dac else 0,
        "example_errors": ", ".join(str(e) for e in _example_errors(table)),
    }
    bundle = Bundle()
    bundle.add("pulse_controller.h", template_text("c/pulse_controller.h"))
    bundle.add("pulse_controller.c", template_text("c/pulse_controller.c"))
    bundle.add("pulse_table.c", source)
    bundle.add("pulse_table.h", header)
    bundle.add(
        "tests/test_pulse_controller.c",
        render(
            "c/tests/test_pulse_controller.c.in",
            {**values, "provenance": prov.comment(" * ")},
        ),
    )
    bundle.add("examples/main.c", render("c/examples/main.c.in", values))
    bundle.add(
        "CMakeLists.txt",
        render("c/CMakeLists.txt.in", {**values, "provenance": prov.comment("# ")}),
    )
    bundle.add("Makefile", render("c/Makefile.in", {**values, "provenance": prov.comment("# ")}))
    bundle.add("test_vectors/pulse.txt", _float_vectors(table, prov))
    if dac is not None:
        bundle.add("test_vectors/pulse_dac.txt", _dac_vectors(table, dac, prov))
    bundle.add("README.md", _readme(table, symbol, dac, prov))
    dac_note = (
        f"; DAC runtime pc_pulse_dac ({dac.dac_bits} bits, full scale {dac.full_scale:g} N·m, "
        f"1 code = {dac.lsb:.6g} N·m)"
        if dac
        else ""
    )
    bundle.summary = (
        f"C runtime: table {symbol} with {len(table.torques)} nodes, deadzone {table.deadzone} "
        f"counts, pulses of up to {table.capacity} samples{dac_note}; test vectors for "
        f"{vector_coverage(table)} and the int32 extremes; table sha256 "
        f"{prov.table_sha256}"
    )
    return bundle


def _readme(table: ControllerTable, symbol: str, dac: DacTable | None, prov: Provenance) -> str:
    """The README of the C export.

    Parameters
    ----------
    table : ControllerTable
        The controller table.
    symbol : str
        Symbol of the generated table.
    dac : DacTable or None
        The table in DAC codes; None when the export has no DAC runtime.
    prov : Provenance
        The table's provenance.

    Returns
    -------
    str
        ``README.md`` in Markdown.
    """
    if dac is None:
        dac_section = (
            "This export has no DAC table. Export with `dac_bits` and `dac_full_scale` for\n"
            "firmware without an FPU (`pc_pulse_dac`, integer arithmetic only)."
        )
    else:
        dac_section = render(
            "c/README_dac.md.in",
            {
                "dac_symbol": f"{symbol}_DAC",
                "dac_symbol_capacity": _macro(symbol, "CAPACITY"),
                "dac_bits": dac.dac_bits,
                "code_max": dac.code_max,
                "full_scale": f"{dac.full_scale!r}",
                "lsb": f"{dac.lsb:.9g}",
            },
        )
    return render(
        "c/README.md.in",
        {
            "symbol": symbol,
            "capacity_macro": _macro(symbol, "CAPACITY"),
            "provenance": prov.comment("    "),
            "deadzone": table.deadzone,
            "range": table.range,
            "range_macro": _macro(symbol, "RANGE"),
            "deadzone_macro": _macro(symbol, "DEADZONE"),
            "max_pulses": table.max_pulses,
            "max_pulses_macro": _macro(symbol, "MAX_PULSES"),
            "direction": torque_direction(table),
            "capacity": table.capacity,
            "coverage": vector_coverage(table),
            "sample_period": f"{table.sample_period!r}",
            "pulse_period": f"{table.pulse_period!r}",
            "dac_section": dac_section,
        },
    )


# ---------------------------------------------------------------------------------------------
# Running the export back
# ---------------------------------------------------------------------------------------------
def find_compiler() -> str:
    """The path of ``gcc``, or UsageError saying how to install it."""
    path = shutil.which(COMPILER)
    if path is None:
        raise UsageError(
            f"the c runtime is compiled with {COMPILER}, which is not installed: install it with "
            f"`apt-get install {COMPILER}` (or leave c out of --runtime)"
        )
    return path


_TABLE_SYMBOL = re.compile(r"^const\s+pc_table\s+([A-Za-z_][A-Za-z0-9_]*)\s*=", re.MULTILINE)


class CRuntime(Runtime):
    """The C export, compiled into a shared library and called through ``ctypes``.

    Parameters
    ----------
    folder : path
        The export folder (``pulse_controller.h``, ``pulse_controller.c``, ``pulse_table.c``).
    workdir : path
        Where the shared library is built.
    """

    name = "c"

    def __init__(self, folder: str | os.PathLike[str], workdir: str | os.PathLike[str]) -> None:
        super().__init__()
        self.folder = Path(folder)
        sources = [self.folder / "pulse_controller.c", self.folder / "pulse_table.c"]
        for src in [self.folder / "pulse_controller.h", *sources]:
            if not src.is_file():
                raise DataError(f"the C export lacks {src.name}", file=str(self.folder))
        table_text = sources[1].read_text(encoding="utf-8")
        symbols = _TABLE_SYMBOL.findall(table_text)
        if len(symbols) != 1:
            raise DataError(
                f"expected one `const pc_table NAME = ...` definition, found {len(symbols)}",
                file=str(sources[1]),
            )
        self.symbol = symbols[0]
        self.table_sha256, self.input_sha256 = read_provenance(table_text)
        compiler = find_compiler()
        build = Path(tempfile.mkdtemp(prefix="c-runtime-", dir=workdir))
        library = build / "libpulse_controller.so"
        command = [compiler, *CFLAGS, "-I", str(self.folder), "-o", str(library)]
        command += [str(s) for s in sources]
        done = subprocess.run(command, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            first = "; ".join(done.stderr.strip().splitlines()[:3])
            raise DataError(
                f"{COMPILER} could not compile the C export: {first}", file=str(self.folder)
            )
        self._lib = ctypes.CDLL(str(library))
        self._lib.pc_pulse.argtypes = [
            ctypes.c_void_p,
            ctypes.c_int32,
            ctypes.POINTER(ctypes.c_float),
            ctypes.c_int32,
        ]
        self._lib.pc_pulse.restype = ctypes.c_int32
        for fn in ("pc_sample_period", "pc_pulse_period"):
            getattr(self._lib, fn).argtypes = [ctypes.c_void_p]
            getattr(self._lib, fn).restype = ctypes.c_float
        self._lib.pc_capacity.argtypes = [ctypes.c_void_p]
        self._lib.pc_capacity.restype = ctypes.c_int32
        self._table = ctypes.c_void_p(
            ctypes.addressof(ctypes.c_char.in_dll(self._lib, self.symbol))
        )
        self.capacity = int(self._lib.pc_capacity(self._table))
        if self.capacity < 0:
            raise DataError(f"pc_capacity returned {self.capacity}", file=str(sources[1]))
        self._buffer = (ctypes.c_float * max(self.capacity, 1))()
        self._view = np.frombuffer(self._buffer, dtype=np.float32)
        self.description = f"{sources[0].name} + {sources[1].name} ({self.symbol}), {COMPILER} -O2"

    def constants(self) -> dict[str, float]:
        """The table's sample period and pulse period as the library reports them [s]."""
        return {
            "sample_period": float(self._lib.pc_sample_period(self._table)),
            "pulse_period": float(self._lib.pc_pulse_period(self._table)),
        }

    def pulse(self, error_counts: int) -> np.ndarray:
        """The pulse ``pc_pulse`` writes for an error.

        Parameters
        ----------
        error_counts : int
            Desired minus measured position [counts]; saturated to int32 before the call.

        Returns
        -------
        ndarray
            Torque samples [N·m], one per sample period (the library's float32 values as
            float64); empty inside the deadzone.

        Raises
        ------
        DataError
            ``pc_pulse`` returned an error code.
        """
        e = min(max(int(error_counts), INT32_MIN), INT32_MAX)
        n = self._lib.pc_pulse(self._table, e, self._buffer, self.capacity)
        if n < 0:
            raise DataError(
                f"pc_pulse returned the error code {n} for error {e}", file=str(self.folder)
            )
        return self._view[:n].astype(np.float64)
