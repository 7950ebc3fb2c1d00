"""Write the seed corpora of the fuzz targets, byte for byte the same on every run.

Seeds are real artefacts of the pipeline, kept small: a few experiments of the bundled paper rig
(``sample_data/`` sliced, and short simulated campaigns), the responses ``ingest`` makes of
them, plans ``toolkit plan`` writes (a few rows of each), controller tables ``design`` and
``certify`` write, the tests' toy and awkward tables (``tests/test_export_c.py``), and inputs
of the C harness at every edge of those tables. Only files named ``seed-*`` are written
(other corpus files, the regressions of findings, stay as they are); run with ``--check`` to
verify that the committed seeds are what this script writes. The check compares a Parquet seed by
its content (:func:`toolkit.io.content_sha256`), any other by its bytes: the committed bytes are
those of the locked pyarrow (``constraints.txt``), and another release writes the same tables as
other bytes.

Usage::

    python fuzz/make_seeds.py [--check]
"""

from __future__ import annotations

import argparse
import copy
import csv
import io
import json
import struct
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pyarrow as pa  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

FUZZ = ROOT / "fuzz"
CORPUS = FUZZ / "corpus"
DATA = FUZZ / "data"
#: The tables compiled into the C harness: name -> (controller seed, --dac-bits, full scale [N·m]).
C_TABLES: dict[str, tuple[str, int, float]] = {
    "toy": ("seed-toy.json", 12, 25.0),
    "awkward": ("seed-awkward.json", 24, 3.4e38),
    "wide": ("seed-wide.json", 16, 100.0),
}

__all__ = ["CORPUS", "C_TABLES", "DATA", "pulse_record", "seeds"]


def _parquet(table: pa.Table) -> bytes:
    from toolkit.io import write_parquet

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "t.parquet"
        write_parquet(table, path)
        return path.read_bytes()


def _content(data: bytes) -> str:
    """What a seed holds: a Parquet file's table by its content hash, any other file as bytes."""
    from toolkit.io import content_sha256

    if data.startswith(b"PAR1"):
        try:
            return content_sha256(pq.read_table(io.BytesIO(data)))
        except (pa.ArrowException, OSError, UnicodeDecodeError):
            pass
    return data.hex()


def _file_bytes(write: Callable[[Path], None], name: str) -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        write(path)
        return path.read_bytes()


def _experiments() -> dict[str, bytes]:
    from toolkit.sim import load_rig, simulate_campaign
    from toolkit.sim.shapes import PulseShape

    paper = pq.read_table(ROOT / "sample_data" / "paper_campaign.parquet")
    rows = pa.array(np.arange(0, paper.num_rows, 450)[:10], type=pa.int64())  # every 45th shape
    sliced = paper.take(rows)
    rig = load_rig("paper")
    rect = [PulseShape(amplitude=a, duration=d) for a, d in ((12.0, 0.004), (-15.0, 0.006))]
    general = [
        PulseShape(torque=(14.0, 9.0, 4.0), sample_period=0.001),
        PulseShape(torque=(-10.0, -16.0), sample_period=0.002),
    ]
    out = {
        "seed-paper-slice.parquet": _parquet(sliced),
        "seed-final-only.parquet": _parquet(simulate_campaign(rig, rect, reps=3, seed=5)),
        "seed-general.parquet": _parquet(
            simulate_campaign(rig, general, reps=2, seed=6, trajectories=True)
        ),
    }
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    columns = ["experiment_id", "amplitude", "duration", "initial_position", "position"]
    writer.writerow([*columns, "sample_period", "rig"])
    for r in sliced.slice(0, 4).to_pylist():
        position = " ".join(str(p) for p in r["position"][:40])
        writer.writerow([*(r[c] for c in columns[:4]), position, r["sample_period"], r["rig"]])
    out["seed-trajectories.csv"] = text.getvalue().encode("utf-8")
    return out


def _design_campaign() -> pa.Table:
    """A short campaign on the paper rig wide enough for a design at range 128."""
    from toolkit.sim import load_rig, simulate_campaign
    from toolkit.sim.shapes import PulseShape

    amplitudes = (-20.0, -15.0, -12.0, -10.0, -8.0, 8.0, 10.0, 12.0, 15.0, 20.0)
    shapes = [
        PulseShape(amplitude=a, duration=d) for d in (0.001, 0.003, 0.005, 0.01) for a in amplitudes
    ]
    return simulate_campaign(load_rig("paper"), shapes, reps=3, seed=3, trajectories=True)


def seeds() -> dict[str, dict[str, bytes]]:
    """Every seed file: corpus folder (or ``data``) -> file name -> bytes.

    Returns
    -------
    dict
        ``{"experiments": {...}, "response": {...}, "plan": {...}, "controller": {...},
        "pulse": {...}, "data": {"validation.parquet": ...}}``.
    """
    from tests.test_export_c import awkward_table, toy_table
    from tests.toy import sealed
    from toolkit.certify import certify, plan_validation
    from toolkit.condition import max_pulses
    from toolkit.controller import ControllerTable
    from toolkit.design import design
    from toolkit.design.blends import plan_blends
    from toolkit.ingest import ingest
    from toolkit.plans import METADATA_KEY as PLAN_KEY
    from toolkit.response import METADATA_KEY as RESPONSE_KEY
    from toolkit.sim import load_rig, simulate_campaign
    from toolkit.sim.shapes import read_plan

    out: dict[str, dict[str, bytes]] = {"experiments": _experiments()}

    campaign = _design_campaign()
    response = ingest(campaign)
    general = ingest(pq.read_table(io.BytesIO(out["experiments"]["seed-general.parquet"])))
    nofit = ingest(campaign.slice(0, 60), fit=False, bounds=False)
    response_file = _file_bytes(response.write, "response.parquet")
    bare = pq.read_table(io.BytesIO(response_file))
    bare = bare.replace_schema_metadata(
        {k: v for k, v in (bare.schema.metadata or {}).items() if k != RESPONSE_KEY.encode()}
    )
    out["response"] = {
        "seed-design.parquet": response_file,
        "seed-general.parquet": _file_bytes(general.write, "response.parquet"),
        "seed-nofit.parquet": _file_bytes(nofit.write, "response.parquet"),
        "seed-no-metadata.parquet": _parquet(bare),
    }

    with tempfile.TemporaryDirectory() as tmp:
        response_path = Path(tmp) / "response.parquet"
        response_path.write_bytes(response_file)
        designed = design(response_path, alpha=0.5, range=128, allow_few_repeats=True)
        table = designed.table
        validation_plan = plan_validation(table, repeats=2)
        shapes = read_plan(_store(validation_plan, Path(tmp) / "validation_plan.parquet"))
        validation = simulate_campaign(load_rig("paper"), shapes, reps=2, seed=4)
        validation_file = _parquet(validation)
        validation_path = Path(tmp) / "validation.parquet"
        validation_path.write_bytes(validation_file)
        certified = certify(table, validation_path)
        blends = plan_blends(response_path, alpha=0.5, range=128)
    out["data"] = {"validation.parquet": validation_file}

    out["plan"] = {
        "seed-validation.parquet": _plan_rows(validation_plan, 4, PLAN_KEY),
        "seed-blends.parquet": _plan_rows(blends, 3, PLAN_KEY),
        "seed-rect.parquet": _rect_plan(),
    }

    toy = toy_table()
    doc = toy.to_dict()
    cert = doc["certificate"]
    r = doc["range"]
    keep = slice(r - 1, r + 2)
    doc.update(range=1, deadzone=0, max_pulses=max_pulses(doc["alpha"], 0, 1))
    doc["certificate"] = {
        **cert,
        "deadzone": 0,
        **{k: cert[k][keep] for k in ("displacement", "lhs", "lower", "upper", "amplitude")},
        **{k: cert[k][keep] for k in ("duration", "evidence")},
        "worst": None,
        "worst_displacement": None,
    }
    # evidence made by hand: each of d = -1, 1 measured exactly, (10)'s left-hand side 0
    cert = doc["certificate"]
    cert.update(lower=[-1.0, None, 1.0], upper=[-1.0, None, 1.0], lhs=[0.0, None, 0.0])
    doc["nodes"] = [
        {"displacement": -(2**23), "torque": [1.5, -2.25], "amplitude": None, "duration": None},
        {"displacement": 0, "torque": [], "amplitude": None, "duration": None},
        {"displacement": 2**23, "torque": [-3.0], "amplitude": None, "duration": None},
    ]
    wide = ControllerTable(sealed(doc))
    out["controller"] = {
        "seed-design.json": designed.to_json().encode("utf-8"),
        "seed-certified.json": certified.to_json().encode("utf-8"),
        "seed-toy.json": _json(toy),
        "seed-awkward.json": _json(awkward_table(5, huge=True)),
        "seed-wide.json": _json(wide),
        **_hostile_seeds(wide.to_dict()),
    }
    tables = {"toy": toy, "awkward": awkward_table(5, huge=True), "wide": wide}
    out["pulse"] = {
        f"seed-{name}.bin": _pulse_seed(i, t) for i, (name, t) in enumerate(tables.items())
    }
    out["pulse"]["seed-argument-errors.bin"] = b"".join(
        pulse_record(table, mode, e, cap)
        for table in range(len(tables))
        for mode in range(18)
        for e, cap in ((5, 64), (0, -1))
    )
    return out


def _hostile_seeds(doc: dict[str, Any]) -> dict[str, bytes]:
    """The wide seed with hostile text (:data:`fuzz._inert.HOSTILE`): where it is refused
    (the version, written into generated comments) and where it is data (a shape, the input's
    name, an option's key), which the exports must leave out of their code."""
    from fuzz._inert import HOSTILE

    version = copy.deepcopy(doc)
    version["provenance"]["toolkit_version"] = HOSTILE[0]
    text = copy.deepcopy(doc)
    text["nodes"][1]["shape_id"] = HOSTILE[2]
    text["certificate"]["evidence"][0] = HOSTILE[11]
    text["provenance"]["input"] = HOSTILE[1]
    text["provenance"]["options"][HOSTILE[9]] = HOSTILE[5]
    return {
        "seed-hostile-version.json": json.dumps(
            version, sort_keys=True, separators=(",", ":")
        ).encode(),
        "seed-hostile-text.json": json.dumps(text, sort_keys=True, separators=(",", ":")).encode(),
    }


def _store(plan: object, path: Path) -> Path:
    plan.write(path)  # type: ignore[attr-defined]
    return path


def _plan_rows(plan: object, rows: int, key: str) -> bytes:
    """The first rows of a plan the toolkit wrote, 2 repeats each, its metadata kept."""
    arrow = plan.to_arrow()  # type: ignore[attr-defined]
    head = arrow.slice(0, rows)
    head = head.set_column(4, "repeats", pa.array([2] * head.num_rows, type=pa.int64()))
    head = head.replace_schema_metadata(arrow.schema.metadata)
    assert key.encode() in (head.schema.metadata or {})
    return _parquet(head)


def _rect_plan() -> bytes:
    from toolkit.plans import Plan

    frame = pd.DataFrame(
        {
            "amplitude": [10.0, -12.0, 15.0],
            "duration": [0.003, 0.005, 0.002],
            "torque": [None, np.array([-12.0] * 5), None],
            "sample_period": [np.nan, 0.001, np.nan],
            "repeats": pd.Series([2, None, 3], dtype="Int64"),
        }
    )
    return _file_bytes(Plan(frame, {"kind": "blends", "desired": [[40], [-60], [70]]}).write, "p")


def _json(table: object) -> bytes:
    from toolkit.controller import canonical_json

    return canonical_json(table)  # type: ignore[arg-type]


def pulse_record(table: int, mode: int, error: int, capacity: int) -> bytes:
    """One call of the C harness: table index, mode, error [counts], capacity [samples].

    Parameters
    ----------
    table : int
        Index of the table in :data:`C_TABLES` (taken modulo their number).
    mode : int
        Bit 0: the DAC table; ``mode >> 1``: the argument variant (0 as given, 1 NULL table,
        2 NULL buffer, 3..8 a malformed copy of the table; see ``fuzz_pulse.c``).
    error : int
        The error, an int32 [counts].
    capacity : int
        The capacity passed, an int32 [samples].

    Returns
    -------
    bytes
        The 10-byte record.
    """
    return struct.pack("<BBii", table, mode, error, capacity)


def _pulse_seed(index: int, table: object) -> bytes:
    """Calls at every edge of a table: deadzone, nodes, ends, int32 extremes, each capacity."""
    d = [int(v) for v in table.displacements]  # type: ignore[attr-defined]
    dz = int(table.deadzone)  # type: ignore[attr-defined]
    cap = int(table.capacity)  # type: ignore[attr-defined]
    errors = {0, dz, -dz, dz + 1, -dz - 1, -(2**31), 2**31 - 1}
    for v in d:
        errors |= {v - 1, v, v + 1}
    errors = {e for e in errors if -(2**31) <= e < 2**31}
    capacities = (cap, 0, cap - 1, -1, 2**31 - 1)
    records = [
        pulse_record(index, dac, e, c)
        for e in sorted(errors)
        for c in capacities
        for dac in (0, 1)
        if c >= 0 or e == 0
    ]
    return b"".join(records)


def main(argv: list[str] | None = None) -> int:
    """Write (or with ``--check`` compare) the seed files; exit 1 when a committed seed differs."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--check", action="store_true", help="compare, write nothing")
    args = parser.parse_args(argv)
    differ = []
    total = 0
    for folder, files in seeds().items():
        base = DATA if folder == "data" else CORPUS / folder
        for name, data in sorted(files.items()):
            path = base / name
            total += len(data)
            if args.check:
                if not path.is_file() or _content(path.read_bytes()) != _content(data):
                    differ.append(str(path.relative_to(ROOT)))
                continue
            path.parent.mkdir(parents=True, exist_ok=True)
            if not path.is_file() or path.read_bytes() != data:
                path.write_bytes(data)
                print(f"wrote {path.relative_to(ROOT)} ({len(data)} bytes)")
    print(f"{total} bytes of seeds")
    for path in differ:
        print(f"differs: {path}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
