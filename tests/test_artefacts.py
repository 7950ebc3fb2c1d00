"""Tests of toolkit.artefacts: which artefact a file is, the wrong-stage error, and the check that
an output is none of the inputs; and of the stages' readers, which raise that error."""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tests.conftest import synthetic_experiments
from tests.toy import synthetic_response
from toolkit.artefacts import (
    WrongArtefactError,
    check,
    refuse_overwrite,
    table_kind,
    what,
    wrong_stage,
)
from toolkit.errors import DataError, MissingFileError, UsageError
from toolkit.schemas import RESPONSE


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One file of each artefact, as the toolkit writes them, and files that are none."""
    import numpy as np

    from toolkit.certify import plan_validation
    from toolkit.design import design

    folder = tmp_path_factory.mktemp("artefacts")
    out = {name: folder / name for name in ("experiments.parquet", "response.parquet")}
    pq.write_table(
        synthetic_experiments(np.array([-9.0, 9.0]), np.array([0.002])), out["experiments.parquet"]
    )
    response = synthetic_response(seed=6)
    pq.write_table(pa.Table.from_pandas(response, schema=RESPONSE), out["response.parquet"])
    table = design(response, alpha=0.5, range=128).table
    out["controller.json"] = folder / "controller.json"
    table.write(out["controller.json"])
    out["plan.parquet"] = folder / "plan.parquet"
    plan_validation(table, repeats=3).write(out["plan.parquet"])
    out["log.csv"] = folder / "log.csv"
    out["log.csv"].write_text("experiment_id,amplitude,duration\na,1.0,0.001\n")
    out["other.json"] = folder / "other.json"
    out["other.json"].write_text('{"nodes": 3}')
    out["broken.json"] = folder / "broken.json"
    out["broken.json"].write_text("{not json")
    out["notes.txt"] = folder / "notes.txt"
    out["notes.txt"].write_text("no commas here\n")
    out["blob.bin"] = folder / "blob.bin"
    out["blob.bin"].write_bytes(bytes(range(256)))
    out["table.parquet"] = folder / "table.parquet"
    pq.write_table(pa.table({"x": [1, 2]}), out["table.parquet"])
    return out


@pytest.mark.parametrize(
    ("name", "kind"),
    [
        ("experiments.parquet", "experiments"),
        ("response.parquet", "response"),
        ("plan.parquet", "plan"),
        ("controller.json", "controller"),
        ("log.csv", "csv"),
        ("other.json", None),
        ("broken.json", None),
        ("notes.txt", None),
        ("blob.bin", None),
        ("table.parquet", None),
    ],
)
def test_what_tells_each_artefact(files: dict[str, Path], name: str, kind: str | None) -> None:
    assert what(files[name]) == kind
    assert what(str(files[name])) == kind


def test_what_of_a_folder_or_a_missing_file_is_none(tmp_path: Path) -> None:
    assert what(tmp_path) is None
    assert what(tmp_path / "absent.parquet") is None


@pytest.mark.parametrize(
    ("names", "metadata", "kind"),
    [
        (["experiment_id", "amplitude", "duration"], None, "experiments"),
        (["shape_id", "centre", "amplitude"], None, "response"),
        (["x"], {b"toolkit.response": b"{}"}, "response"),
        (["amplitude", "duration", "repeats"], None, "plan"),
        (["torque", "sample_period", "repeats"], None, "plan"),
        (["x"], {b"toolkit.plan": b"{}"}, "plan"),
        (["amplitude", "duration"], None, None),  # a hand-made plan without repeats: unknown
        (["experiment_id", "amplitude", "duration", "repeats"], None, "experiments"),
    ],
)
def test_table_kind_reads_the_schema_alone(names, metadata, kind) -> None:
    schema = pa.schema([(n, pa.float64()) for n in names], metadata=metadata)
    assert table_kind(schema) == kind


def test_wrong_stage_message_names_the_file_the_stage_and_what_to_run() -> None:
    err = wrong_stage("r.parquet", "export", "controller", found="response")
    assert isinstance(err, WrongArtefactError) and isinstance(err, UsageError)
    assert isinstance(err, ValueError) and err.exit_code == 2
    assert str(err) == (
        "r.parquet is a response table (Parquet); export expects a controller table (JSON): "
        "run toolkit design first"
    )
    assert str(err.at("verify")).startswith("r.parquet is a response table (Parquet); verify ")
    library = WrongArtefactError("e.parquet", "experiments", "response")
    assert str(library) == (
        "e.parquet is an experiments log (Parquet), not a response table (Parquet): "
        "run toolkit ingest first"
    )
    memory = WrongArtefactError(None, "experiments", "response")
    assert str(memory) == (
        "the table given is an experiments log, not a response table: run toolkit ingest first"
    )
    both = WrongArtefactError("c.json", "controller", ("experiments", "response"), "certify")
    assert str(both) == (
        "c.json is a controller table (JSON); certify expects an experiments log (Parquet) or a "
        "response table (Parquet): toolkit simulate (or a rig's logger) writes one"
    )
    plan = WrongArtefactError("c.json", "controller", "response", "plan")
    assert str(plan).endswith(": give --validate to plan the validation of a controller table")


def test_wrong_stage_is_none_for_the_artefact_expected_or_an_unknown_file(files) -> None:
    assert wrong_stage(files["response.parquet"], "design", "response") is None
    assert wrong_stage(files["log.csv"], "ingest", ("experiments", "csv")) is None
    assert wrong_stage(files["table.parquet"], "design", "response") is None  # reader says why
    assert wrong_stage(files["blob.bin"], "export", "controller") is None
    err = wrong_stage(files["response.parquet"], "ingest", "experiments")
    assert str(err) == (
        f"{files['response.parquet']} is a response table (Parquet); ingest expects an "
        "experiments log (Parquet): it is ingested already: give it to toolkit design"
    )
    with pytest.raises(UsageError, match="unknown artefact 'table'"):
        wrong_stage(files["response.parquet"], "design", "table")
    check(files["controller.json"], "controller")
    with pytest.raises(WrongArtefactError, match="is a controller table"):
        check(files["controller.json"], "plan")


# ---------------------------------------------------------------------------------------------
# The stages' readers
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("response.parquet", "is a response table (Parquet), not a controller table (JSON): run "
         "toolkit design first"),
        ("experiments.parquet", "is an experiments log (Parquet), not a controller table (JSON): "
         "run toolkit ingest, then toolkit design, first"),
        ("plan.parquet", "is a plan (Parquet), not a controller table (JSON): toolkit design "
         "writes one"),
        ("log.csv", "is a CSV file, not a controller table (JSON): run toolkit ingest, then "
         "toolkit design, first"),
    ],
)  # fmt: skip
def test_load_controller_names_the_artefact_it_was_given(files, name: str, message: str) -> None:
    from toolkit.controller import as_controller, load_controller

    for load in (load_controller, as_controller):
        with pytest.raises(WrongArtefactError) as err:
            load(files[name])
        assert str(err.value) == f"{files[name]} {message}"


def test_load_controller_of_other_files(files, tmp_path: Path) -> None:
    from toolkit.controller import as_controller, load_controller

    with pytest.raises(DataError, match=r"blob\.bin: not JSON \(not UTF-8 text\)"):
        load_controller(files["blob.bin"])
    with pytest.raises(DataError, match=r"table\.parquet: not JSON \(not UTF-8 text\)"):
        load_controller(files["table.parquet"])
    with pytest.raises(DataError, match="not JSON"):
        load_controller(files["broken.json"])
    with pytest.raises(DataError, match="a folder, not a controller table"):
        load_controller(tmp_path)
    with pytest.raises(UsageError, match="not int"):
        as_controller(3)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("experiments.parquet", "is an experiments log (Parquet), not a response table (Parquet): "
         "run toolkit ingest first"),
        ("plan.parquet", "is a plan (Parquet), not a response table (Parquet): measure it "
         "(toolkit simulate --plan, or the rig), then run toolkit ingest"),
        ("controller.json", "is a controller table (JSON), not a response table (Parquet): "
         "toolkit ingest writes one"),
        ("log.csv", "is a CSV file, not a response table (Parquet): run toolkit ingest first"),
    ],
)  # fmt: skip
def test_read_response_names_the_artefact_it_was_given(files, name: str, message: str) -> None:
    from toolkit.design import design
    from toolkit.response import read_response

    with pytest.raises(WrongArtefactError) as err:
        read_response(files[name])
    assert str(err.value) == f"{files[name]} {message}"
    with pytest.raises(WrongArtefactError):
        design(files[name], alpha=0.5, range=128)  # the library stage, through its reader


def test_a_table_in_memory_that_is_no_response_says_what_it_is() -> None:
    from toolkit.response import as_response

    log = synthetic_experiments(reps=1).to_pandas()
    with pytest.raises(WrongArtefactError) as err:
        as_response(log)
    assert str(err.value) == (
        "the table given is an experiments log, not a response table: run toolkit ingest first"
    )
    with pytest.raises(DataError, match="not a response table: required column is missing"):
        as_response(pd.DataFrame({"x": [1]}))


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("experiments.parquet", "is an experiments log (Parquet), not a plan (Parquet): toolkit "
         "plan writes one"),
        ("response.parquet", "is a response table (Parquet), not a plan (Parquet): run toolkit "
         "plan first"),
        ("controller.json", "is a controller table (JSON), not a plan (Parquet): run toolkit plan "
         "--validate first"),
    ],
)  # fmt: skip
def test_read_plan_names_the_artefact_it_was_given(files, name: str, message: str) -> None:
    from toolkit.plans import read_plan
    from toolkit.sim import simulate

    with pytest.raises(WrongArtefactError) as err:
        read_plan(files[name])
    assert str(err.value) == f"{files[name]} {message}"
    with pytest.raises(WrongArtefactError):
        simulate("paper", files[name])  # the rig, through the same reader


def test_the_readers_still_read_their_own_artefact(files) -> None:
    from toolkit.controller import load_controller
    from toolkit.plans import read_plan
    from toolkit.response import read_response

    assert len(read_plan(files["plan.parquet"])) > 0
    assert len(read_response(files["response.parquet"]).table) > 0
    assert load_controller(files["controller.json"]).range == 128


# ---------------------------------------------------------------------------------------------
# An output is none of the inputs
# ---------------------------------------------------------------------------------------------
def test_refuse_overwrite_compares_resolved_paths(tmp_path: Path, monkeypatch) -> None:
    data = tmp_path / "data.parquet"
    data.write_bytes(b"x")
    monkeypatch.chdir(tmp_path)
    message = "--out {} is also an input; write the output elsewhere"
    for spelling in (data, Path("data.parquet"), Path("./sub/../data.parquet")):
        (tmp_path / "sub").mkdir(exist_ok=True)
        with pytest.raises(UsageError) as err:
            refuse_overwrite("--out", spelling, [None, data])
        assert str(err.value) == message.format(spelling)
    link = tmp_path / "link.parquet"
    link.symlink_to(data)
    with pytest.raises(UsageError, match="is also an input"):
        refuse_overwrite("--out", link, [data])  # the same file under another name
    with pytest.raises(UsageError, match="is also an input"):
        refuse_overwrite("--out", tmp_path / "new.parquet", ["new.parquet"])  # neither exists
    refuse_overwrite("--out", tmp_path / "other.parquet", [data])
    refuse_overwrite("--out", None, [data])
    assert data.read_bytes() == b"x"


def test_refuse_overwrite_of_folders(tmp_path: Path) -> None:
    table = tmp_path / "run" / "controller.json"
    table.parent.mkdir()
    table.write_text("{}")
    with pytest.raises(UsageError) as err:
        refuse_overwrite("--out", tmp_path, [table], folder=True)
    assert str(err.value) == (
        f"--out {tmp_path} contains the input {table}; write the output elsewhere"
    )
    refuse_overwrite("--out", tmp_path, [table])  # a file written into it replaces nothing
    refuse_overwrite("--out", tmp_path / "export", [table], folder=True)
    dataset = tmp_path / "run"
    with pytest.raises(UsageError) as err:
        refuse_overwrite("--out", dataset / "deep" / "r.parquet", [dataset])
    assert str(err.value) == (
        f"--out {dataset / 'deep' / 'r.parquet'} is inside the input folder {dataset}; write the "
        "output elsewhere"
    )
    assert os.listdir(dataset) == ["controller.json"]


def test_campaign_shapes_names_an_unknown_grid(tmp_path: Path, files) -> None:
    from toolkit.sim.campaign import campaign_shapes

    with pytest.raises(UsageError) as err:
        campaign_shapes("coarse")
    assert str(err.value) == "unknown grid 'coarse' (paper, fine), or a plan file"
    with pytest.raises(MissingFileError, match="no such file"):
        campaign_shapes(tmp_path / "coarse")  # a Path is always a plan
    assert len(campaign_shapes(str(files["plan.parquet"]))) > 0  # a str naming a file is a plan


def test_what_tells_the_other_files_and_folders_the_toolkit_writes(files, tmp_path: Path) -> None:
    """A plan as JSON, an export folder and its manifest, a ROS bag by its name, a ROS 2 bag
    folder; any other folder is still None."""
    from toolkit.controller import load_controller
    from toolkit.export import export
    from toolkit.plans import read_plan

    plan_json = tmp_path / "plan.json"
    read_plan(files["plan.parquet"]).write(plan_json)
    export(
        load_controller(files["controller.json"]),
        target="python",
        uncertified=True,
        out=tmp_path / "py",
    )
    bag2 = tmp_path / "bag2"
    bag2.mkdir()
    (bag2 / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    found = {
        plan_json: "plan_json",
        tmp_path / "py": "export",
        tmp_path / "py" / ".toolkit-manifest.json": "manifest",
        tmp_path / "run.bag": "bag",
        tmp_path / "run.mcap": "bag",
        bag2: "bag",
        tmp_path: None,
    }
    assert {path: what(path) for path in found} == found


def test_check_inputs_names_what_to_give_instead(files, tmp_path: Path) -> None:
    """Each command's files are checked against COMMAND_INPUTS before it runs: the message names
    the file, what it is, what the command reads and, where the toolkit wrote one, the file to
    give; a file the check does not know is left to the command's reader."""
    from toolkit.artefacts import COMMAND_INPUTS, check_inputs
    from toolkit.controller import load_controller
    from toolkit.export import export
    from toolkit.plans import read_plan

    twin = tmp_path / "plan.parquet"
    read_plan(files["plan.parquet"]).write(twin)
    read_plan(twin).write(tmp_path / "plan.json")
    lone = tmp_path / "lone.json"
    read_plan(twin).write(lone)
    py = tmp_path / "py"
    export(load_controller(files["controller.json"]), target="python", uncertified=True, out=py)
    manifest = py / ".toolkit-manifest.json"
    cases = [
        ("simulate", {"plan": tmp_path / "plan.json"},
         f"{tmp_path / 'plan.json'} is a plan (JSON); simulate expects a plan (Parquet): give "
         f"{twin}, the same plan as Parquet"),
        ("simulate", {"plan": lone},
         f"{lone} is a plan (JSON); simulate expects a plan (Parquet): toolkit plan writes a plan "
         "as Parquet when --out does not end in .json"),
        ("verify", {"controller": py},
         f"{py} is an export folder; verify expects a controller table (JSON): verify the "
         f"controller table it was exported from, with --export {py}"),
        ("verify", {"controller": files["controller.json"], "export": [manifest]},
         f"{manifest} is an output folder's manifest (JSON); verify --export "
         f"expects an export folder: give its folder, {py}"),
        ("design", {"response": files["plan.parquet"]},
         f"{files['plan.parquet']} is a plan (Parquet); design expects a response table (Parquet)"),
    ]  # fmt: skip
    for command, arguments, message in cases:
        assert command in COMMAND_INPUTS
        with pytest.raises(WrongArtefactError) as err:
            check_inputs(command, arguments)
        # named with the command by the CLI (an option's error names it already)
        told = err.value if err.value.stage else err.value.at(command)
        assert str(told).startswith(message), (command, str(told))
    # What the command reads, or anything the check does not know, passes to the reader.
    check_inputs("verify", {"controller": files["controller.json"], "export": [py]})
    check_inputs("ingest", {"experiments": [files["log.csv"], tmp_path / "run.bag"]})
    check_inputs("export", {"controller": files["notes.txt"]})
    check_inputs("export", {"controller": tmp_path / "absent.json"})
    check_inputs("plan", {"source": files["controller.json"], "validate": True})
    with pytest.raises(WrongArtefactError, match="not a controller table"):
        check_inputs("plan", {"source": files["response.parquet"], "validate": True})
