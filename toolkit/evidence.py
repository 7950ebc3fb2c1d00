"""A table's promise held against the evidence it carries: condition (10) recomputed (section 2.3).

A controller table states a deadzone Δo, a range Θ* and ``max_pulses`` (Corollary 2.1). Its
certificates list, for every d in [-range, range], the displacement bounds of the pulse emitted
for d: the design's (``certificate``, from the response table) and, after ``toolkit certify``,
the fresh one (``out_of_sample``, from a validation log). Each also records the digest of the
nodes whose pulses it measured (:func:`nodes_sha256`), and the design records the strongest and
the longest pulse it had measured (``certificate.measured``).

:func:`check_evidence` recomputes the left-hand side of (10) from those bounds and refuses a table
whose statement they do not support: a deadzone or range edited by hand, nodes other than the
measured ones (a torque changed to 1e30 N·m), a node stronger or longer than any pulse measured,
a fresh certificate without experiments where it promises. ``toolkit export`` and ``toolkit
verify`` run it on every table they read.

It checks that the table is consistent with its evidence, not who wrote it: whoever rewrites
bounds, digests and limits consistently forges the evidence too. The validation log's own digest
(``out_of_sample.input_sha256``) names the log to certify the table against again.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from toolkit.condition import lhs_bounds
from toolkit.controller import ControllerTable, float32_list
from toolkit.errors import EvidenceError

__all__ = ["LHS_TOLERANCE", "check_evidence", "measured_limits", "nodes_sha256"]

LHS_TOLERANCE = 1e-9
"""Relative tolerance between a stated left-hand side of (10) and the one recomputed [-]."""


def nodes_sha256(nodes: Sequence[Mapping[str, Any]]) -> str:
    """SHA-256 of the nodes' displacements and float32 torque samples: what the runtime emits.

    Parameters
    ----------
    nodes : sequence of mapping
        The node documents of a controller table (``displacement`` [counts], ``torque`` [N·m]).

    Returns
    -------
    str
        The hash in hexadecimal, of compact JSON ``[[displacement, [torque, ...]], ...]``.
    """
    body = [[int(n["displacement"]), float32_list(n["torque"])] for n in nodes]
    text = json.dumps(body, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def measured_limits(amplitudes: np.ndarray, durations: np.ndarray) -> dict[str, float]:
    """The strongest and the longest pulse measured, for ``certificate.measured``.

    Parameters
    ----------
    amplitudes : ndarray
        Largest |torque| of each measured pulse shape [N·m].
    durations : ndarray
        Duration of each measured pulse shape [s].

    Returns
    -------
    dict
        ``torque``, the largest |torque| [N·m], and ``duration``, the longest pulse [s]; 0 when
        nothing was measured.
    """
    amp = np.abs(np.asarray(amplitudes, dtype=np.float64))
    dur = np.asarray(durations, dtype=np.float64)
    amp, dur = amp[np.isfinite(amp)], dur[np.isfinite(dur)]
    return {
        "torque": float(amp.max()) if amp.size else 0.0,
        "duration": float(dur.max()) if dur.size else 0.0,
    }


def _refuse(table: ControllerTable, column: str, message: str) -> EvidenceError:
    return EvidenceError(message, file=table.file, column=column)


def _check_nodes(table: ControllerTable, key: str, cert: Mapping[str, Any], digest: str) -> None:
    """The certificate measured the table's nodes (their digest), none beyond what was measured."""
    stated = cert.get("nodes_sha256")
    if stated is None:
        raise _refuse(
            table,
            f"{key}/nodes_sha256",
            "the certificate names no digest of the nodes it measured (a table of an older "
            "toolkit, or edited): design and certify it again",
        )
    if stated != digest:
        raise _refuse(
            table,
            "nodes",
            f"the nodes are not the ones the {_what(key)} measured (their digest differs from "
            f"{key}.nodes_sha256): the table was edited after it was made; design or certify it "
            "again",
        )
    measured = cert.get("measured")
    if key != "certificate" or measured is None:
        return
    strongest, longest = float(measured["torque"]), float(measured["duration"])
    for i, torque in enumerate(table.torques):
        peak = float(np.max(np.abs(torque))) if torque.size else 0.0
        if peak > strongest * (1 + 2.0**-22) + 1e-30:
            raise _refuse(
                table,
                f"nodes/{i}/torque",
                f"node {i + 1} pulses {peak:g} N·m, stronger than any pulse measured "
                f"({strongest:g} N·m)",
            )
        length = torque.size * table.sample_period
        if length > longest + 0.5 * table.sample_period:
            raise _refuse(
                table,
                f"nodes/{i}/torque",
                f"node {i + 1} lasts {length:g} s, longer than any pulse measured ({longest:g} s)",
            )


def _what(key: str) -> str:
    return "design" if key == "certificate" else "fresh validation (toolkit certify)"


def _check_bounds(
    table: ControllerTable, key: str, cert: Mapping[str, Any], *, promise: bool
) -> None:
    """Recompute (10) from the bounds; where ``promise``, it must hold outside the deadzone."""
    d = np.asarray(cert["displacement"], dtype=np.int64)
    lower = np.array([np.nan if v is None else v for v in cert["lower"]], dtype=np.float64)
    upper = np.array([np.nan if v is None else v for v in cert["upper"]], dtype=np.float64)
    stated = np.array([np.nan if v is None else v for v in cert["lhs"]], dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        lhs = np.where(d == 0, np.nan, lhs_bounds(lower, upper, np.where(d == 0, 1, d)))
    inverted = np.flatnonzero(lower > upper)
    if inverted.size:
        j = int(inverted[0])
        raise _refuse(
            table,
            f"{key}/lower/{j}",
            f"the lower bound for d = {int(d[j])}, {lower[j]:g}, lies above the upper, "
            f"{upper[j]:g}: the certificate was edited",
        )
    known = np.isfinite(stated)
    off = known & ~np.isclose(stated, lhs, rtol=LHS_TOLERANCE, atol=0.0)
    if np.any(off):
        j = int(np.flatnonzero(off)[0])
        raise _refuse(
            table,
            f"{key}/lhs/{j}",
            f"the left-hand side of (10) stated for d = {int(d[j])}, {stated[j]:.6g}, is not the "
            f"one its bounds give, {lhs[j]:.6g}: the certificate was edited",
        )
    if not promise:
        return
    alpha, dz = table.alpha, table.deadzone
    outside = np.abs(d) > dz
    missing = outside & ~(np.isfinite(lower) & np.isfinite(upper))
    if key == "out_of_sample":
        n = np.array([0 if v is None else v for v in cert["n"]], dtype=np.int64)
        missing |= outside & (n < 1)
    broken = outside & ~missing & ~(lhs < alpha)
    for bad, why in ((missing, "has no measurement"), (broken, "breaks condition (10)")):
        if np.any(bad):
            ds = d[bad]
            shown = ", ".join(str(int(v)) for v in ds[:8]) + (" ..." if ds.size > 8 else "")
            need = int(np.max(np.abs(ds)))
            raise _refuse(
                table,
                "deadzone",
                f"the table states deadzone {dz} within range {table.range} (max_pulses "
                f"{table.max_pulses}), but its {_what(key)} {why} at alpha {alpha:g} for "
                f"d = {shown}: the evidence supports no deadzone below {need}",
            )


def check_evidence(table: ControllerTable) -> None:
    """Refuse a table whose deadzone, range or nodes its own certificates do not support.

    Checks, for the design certificate and (if any) the out-of-sample one: the nodes are those
    it measured (:func:`nodes_sha256`); no node is stronger or longer than any pulse the design
    measured; every stated left-hand side of (10) is the one its bounds give (eq. 10 with the
    midrange centre); and, in the certificate that carries the promise (the out-of-sample one
    of a certified table, else the design's unless its nodes were given), (10) holds with a
    measurement for every d with deadzone < |d| <= range. ``max_pulses`` against Corollary 2.1
    and the certificates' extent against the range are checked on load
    (:func:`toolkit.controller.validate_controller`).

    Parameters
    ----------
    table : ControllerTable
        The table to check.

    Raises
    ------
    EvidenceError
        Naming the file, the field and what the evidence supports instead.
    """
    oos = table.out_of_sample
    cert = table.certificate
    given = cert.get("objective", {}).get("name") == "given"
    nodes = zip(table.displacements, table.torques, strict=True)
    digest = nodes_sha256([{"displacement": d, "torque": t} for d, t in nodes])
    for key, doc in (("certificate", cert), ("out_of_sample", oos)):
        if doc is None:
            continue
        _check_nodes(table, key, doc, digest)
        promise = key == "out_of_sample" if oos is not None else not given
        _check_bounds(table, key, doc, promise=promise)
    if oos is not None and table.deadzone < int(oos["deadzone"]):
        raise _refuse(
            table,
            "deadzone",
            f"the table states deadzone {table.deadzone}, below the {oos['deadzone']} its fresh "
            "validation certified",
        )
