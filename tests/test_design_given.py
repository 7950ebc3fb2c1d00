"""Tests of toolkit.design.given: a controller table from given nodes (the paper's Table 2)."""

from __future__ import annotations

import functools
import itertools
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from toolkit.condition import max_pulses
from toolkit.controller import load_controller, pulse
from toolkit.design import GivenTable, given_nodes, nodes_text
from toolkit.design.given import read_nodes
from toolkit.errors import DataError, MissingFileError, UsageError
from toolkit.ingest import ingest
from toolkit.sim.calibration import TABLE_2

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "sample_data"
TOOLKIT = [sys.executable, "-m", "toolkit"]
#: The settings of the committed table (the Makefile's TABLE2): the paper's.
SETTINGS = {"alpha": 0.5, "range": 128, "deadzone": 4, "statistics": "raw", "pulse_period": 0.1}


@functools.lru_cache(maxsize=1)
def response_file() -> Path:
    """The paper grid of the sample campaign, ingested to a file (as `make sample-data`)."""
    folder = Path(tempfile.mkdtemp(prefix="table2-"))
    ingest([SAMPLE / "paper_campaign.parquet"]).write(folder / "response_paper.parquet")
    return folder / "response_paper.parquet"


@functools.lru_cache(maxsize=1)
def response() -> pd.DataFrame:
    return pd.read_parquet(response_file())


@functools.lru_cache(maxsize=1)
def table2() -> GivenTable:
    nodes = read_nodes(SAMPLE / "paper_table2.csv")
    return given_nodes(response_file(), nodes, **SETTINGS)


def test_the_node_file_is_the_papers_table_2() -> None:
    assert read_nodes(SAMPLE / "paper_table2.csv") == list(TABLE_2)
    g = table2()
    assert nodes_text(g.nodes).splitlines()[1].split()[2:] == [
        "-135", "-21", "-13", "-3", "-1", "0", "1", "5", "8", "34", "151",
    ]  # fmt: skip
    assert len(g.table.displacements) == 11
    assert g.table.max_pulses == max_pulses(0.5, 4, 128) == 6  # the paper's "no more than 6"
    assert g.table.pulse_period == 0.1  # the paper's 100 ms between pulses


def test_the_committed_table_is_what_the_demo_computes() -> None:
    """sample_data/paper_table2.json comes from `make sample-data`; the same call gives it."""
    committed = (SAMPLE / "paper_table2.json").read_text(encoding="utf-8")
    doc = json.loads(table2().to_json())
    assert doc["provenance"]["input"].endswith("response_paper.parquet")
    doc["provenance"]["input"] = json.loads(committed)["provenance"]["input"]  # a path only
    assert json.loads(committed) == doc
    assert load_controller(SAMPLE / "paper_table2.json").to_dict()["nodes"] == doc["nodes"]


def test_node_bounds_are_the_raw_extremes_of_their_measured_shape() -> None:
    g = table2()
    frame = response()
    for _, node in g.nodes.iterrows():
        if node["displacement"] == 0:
            assert node["shape_id"] is None and node["lower"] == node["upper"] == 0.0
            continue
        row = frame[frame["shape_id"] == node["shape_id"]].iloc[0]
        assert row["amplitude"] == node["amplitude"] and row["duration"] == node["duration"]
        assert (node["lower"], node["upper"]) == (row["min"], row["max"])


def test_certificate_is_condition_10_of_the_emitted_pulses_and_its_gaps_are_the_blends() -> None:
    """Independently of the design code: where the runtime emits a measured rectangular pulse,
    lhs = max(max - d, d - min) / |d| from the response table's raw extremes; the unmeasured d
    are exactly those between two nodes of different durations (their blends)."""
    g = table2()
    cert = g.table.to_dict()["certificate"]
    d_all = np.array(cert["displacement"])
    nodes = sorted([*((d, t) for _, t, d in TABLE_2), (0, 0.0)])
    blends = set()
    for (d0, t0), (d1, t1) in itertools.pairwise(nodes):
        if t0 and t1 and t0 != t1:
            blends.update(range(d0 + 1, d1))
    blends = {d for d in blends if 4 < abs(d) <= 128}
    assert set(g.unmeasured) == blends == set(range(-20, -13)) | set(range(9, 34))
    rect = response()
    rect = rect[rect["amplitude"].notna()]
    for d, lhs in zip(d_all, cert["lhs"], strict=True):
        if abs(d) <= 4 or d in blends:
            assert lhs is None
            continue
        q = np.trim_zeros(pulse(g.table, int(d)), "b")
        a = float(q[0])
        assert np.all(q == q[0])  # within one duration the runtime emits a rectangular pulse
        same = rect[np.isclose(rect["duration"], q.size * 1e-3)].sort_values("amplitude")
        amps = same["amplitude"].to_numpy()
        if a in amps:
            lo, hi = same.loc[same["amplitude"] == a, ["min", "max"]].to_numpy()[0]
        else:  # between two measured amplitudes: the bounds linearly between theirs
            i = int(np.searchsorted(amps, a)) - 1
            t = (a - amps[i]) / (amps[i + 1] - amps[i])
            lo, hi = (1 - t) * same[["min", "max"]].to_numpy()[i] + t * same[
                ["min", "max"]
            ].to_numpy()[i + 1]
        assert lhs == pytest.approx(max(hi - d, d - lo) / abs(d), rel=1e-6), d
    # the failures are the measured d at or above alpha, and the unmeasured ones
    lhs = g.certificate["lhs"].to_numpy()
    expected = [int(d) for d, v in zip(d_all, lhs, strict=True) if v == v and v >= 0.5]
    assert len(expected) > len(blends)  # (10) also fails where measured, on today's preset
    assert g.failures == expected
    assert set(g.unmeasured) <= set(g.failures)
    assert cert["worst"] == max(v for v in cert["lhs"] if v is not None)
    assert cert["objective"] == {"name": "given"}


def test_summary_says_where_it_fails_and_what_to_measure() -> None:
    text = table2().summary()
    assert "11 given nodes at alpha 0.5, range 128: deadzone 4 counts, max_pulses 6" in text
    assert "32 emitted pulses never measured (-20..-14, 9..33)" in text
    assert "toolkit plan --validate" in text


def test_bad_nodes(tmp_path: Path) -> None:
    rect = list(TABLE_2)
    with pytest.raises(DataError, match="not a whole number of sample periods"):
        given_nodes(response(), [(20.0, 0.0055, -135)], **SETTINGS)
    with pytest.raises(DataError) as err:  # refused before a pulse of 10**9 samples is built
        given_nodes(response(), [(20.0, 1e6, -135)], **SETTINGS)
    assert str(err.value) == (
        "node -135: duration 1e+06 s is 1e+09 sample periods of 0.001 s, beyond the 10000 "
        "samples a pulse may last (MAX_PULSE_SAMPLES)"
    )
    with pytest.raises(DataError, match=r"node -135 \(20.5 N·m, 5 ms\) is not in the response"):
        given_nodes(response(), [(20.5, 0.005, -135)], **SETTINGS)
    with pytest.raises(DataError, match="two nodes at one displacement"):
        given_nodes(response(), [*rect, (19.0, 0.005, -135)], **SETTINGS)
    with pytest.raises(DataError, match=r"does not fit in the pulse period 0\.005 s"):
        given_nodes(response(), rect, **{**SETTINGS, "pulse_period": 0.005})
    with pytest.raises(UsageError, match="deadzone"):
        given_nodes(response(), rect, **{**SETTINGS, "deadzone": "auto"})
    with pytest.raises(MissingFileError):
        read_nodes(tmp_path / "none.csv")
    cases = {
        "amplitude,duration\n20,0.005\n": ("column 'displacement'", "missing"),
        "amplitude,duration,displacement\n": (None, "no nodes"),
        "amplitude,duration,displacement\n20,0.005,-135\n8,5ms,-21\n": (
            "column 'duration', row 1",
            "'5ms' is not a finite number",
        ),
        "amplitude,duration,displacement\n20,0.005,-135.5\n": (
            "column 'displacement', row 0",
            "'-135.5' is not an integer count",
        ),
        "amplitude,duration,displacement\nnan,0.005,-135\n": (
            "column 'amplitude', row 0",
            "'nan' is not a finite number",
        ),
    }
    for k, (text, (where, message)) in enumerate(cases.items()):
        path = tmp_path / f"nodes{k}.csv"
        path.write_text(text, encoding="utf-8")
        with pytest.raises(DataError, match=message) as err:
            read_nodes(path)
        assert where is None or where in str(err.value)


@pytest.mark.slow
def test_cli_writes_the_table_and_refuses_bad_input(tmp_path: Path) -> None:
    resp = response_file()
    out = tmp_path / "table2.json"
    args = [*TOOLKIT, "design", str(resp), "--nodes", str(SAMPLE / "paper_table2.csv")]
    opts = ["--deadzone", "4", "--statistics", "raw", "--pulse-period", "0.1", "--out", str(out)]
    run = subprocess.run([*args, *opts], capture_output=True, text=True, check=False)
    assert run.returncode == 0, run.stderr
    assert "Δθ [counts]  -135  -21  -13" in run.stdout and "never measured" in run.stdout
    assert load_controller(out).to_dict()["nodes"] == table2().table.to_dict()["nodes"]
    out.unlink()
    run = subprocess.run([*args, "--out", str(out)], capture_output=True, text=True, check=False)
    assert run.returncode == 2 and not out.exists()
    assert run.stderr.strip().splitlines() == [
        "error: --nodes needs an integer --deadzone (no deadzone is chosen for them)"
    ]
    bad = tmp_path / "bad.csv"
    bad.write_text("amplitude,duration,displacement\n20,0.005,x\n", encoding="utf-8")
    run = subprocess.run(
        [*TOOLKIT, "design", str(resp), "--nodes", str(bad), *opts],
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 2 and not out.exists()
    assert len(run.stderr.strip().splitlines()) == 1
    assert "bad.csv" in run.stderr and "displacement" in run.stderr and "row 0" in run.stderr
