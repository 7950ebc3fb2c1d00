"""Replay of the fuzz corpora (``fuzz/corpus/``): every committed input through its harness's
property check, in-process and without atheris, and the C runtime's libFuzzer harness built with
clang (ASan, UBSan) and run over its corpus. ``make fuzz`` fuzzes; this keeps what it found fixed.

A corpus file named ``open-*`` reproduces a finding not fixed yet (its fix belongs to another
change): it is listed in :data:`OPEN` and expected to fail, strictly, so that the fix shows.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest

from fuzz import fuzz_controller, fuzz_experiments, fuzz_plan, fuzz_response
from fuzz._cli import ContractViolation, run_checked, workdir
from fuzz.build_pulse import build, find_clang, libfuzzer_missing
from fuzz.make_seeds import CORPUS
from fuzz.make_seeds import main as make_seeds
from tests.conftest import IN_CI

CHECKS: dict[str, Callable[[bytes], None]] = {
    "experiments": fuzz_experiments.check,
    "response": fuzz_response.check,
    "plan": fuzz_plan.check,
    "controller": fuzz_controller.check,
}
OPEN: dict[str, str] = {}
"""Corpus files of findings not fixed yet -> why (the file and the change that fixes them)."""


def _cases() -> list[tuple[str, Path]]:
    return [(t, p) for t in CHECKS for p in sorted((CORPUS / t).iterdir()) if p.is_file()]


@pytest.mark.parametrize("target, path", _cases(), ids=[f"{t}/{p.name}" for t, p in _cases()])
def test_corpus_keeps_the_error_contract(
    target: str, path: Path, request: pytest.FixtureRequest
) -> None:
    key = f"{target}/{path.name}"
    if key in OPEN:
        request.applymarker(pytest.mark.xfail(reason=OPEN[key], strict=True))
    CHECKS[target](path.read_bytes())


def test_corpus_folders_hold_seeds_and_named_findings() -> None:
    for target in (*CHECKS, "pulse"):
        names = sorted(p.name for p in (CORPUS / target).iterdir())
        assert any(n.startswith("seed-") for n in names), target
        for name in names:
            assert re.fullmatch(r"(seed|regress|open)-[a-z0-9.-]+", name), f"{target}/{name}"
            assert not name.startswith("open-") or f"{target}/{name}" in OPEN, name
    for key in OPEN:
        assert (CORPUS / key).is_file(), key
    size = sum(p.stat().st_size for p in CORPUS.rglob("*") if p.is_file())
    assert size < 400_000, f"the corpora hold {size} bytes: keep them small"


def test_seeds_are_what_make_seeds_writes(capsys: pytest.CaptureFixture[str]) -> None:
    assert make_seeds(["--check"]) == 0, capsys.readouterr().out


# ---------------------------------------------------------------------------------------------
# The property check itself fails where it must
# ---------------------------------------------------------------------------------------------
def test_contract_refuses_an_error_on_more_than_one_line() -> None:
    """A click usage error (``Usage: ...``, then ``Error: ...``) is not the toolkit's one line."""
    with workdir() as work, pytest.raises(ContractViolation, match="exactly one line"):
        run_checked(["ingest"], work=work)


def test_contract_refuses_a_success_that_wrote_nothing() -> None:
    with workdir() as work, pytest.raises(ContractViolation, match="without writing"):
        run_checked(["--version"], work=work, outputs=["out.json"])


def test_contract_refuses_files_left_beside_the_outputs() -> None:
    """A file the command wrote that is none of its outputs (a temporary file left behind)."""
    table = str(CORPUS / "controller" / "seed-wide.json")
    with workdir() as work:
        args = ["export", table, "--uncertified", "--target", "python", "--out", str(work / "py")]
        with pytest.raises(ContractViolation, match=r"left behind \['py'\]"):
            run_checked(args, work=work, outputs=[])


def test_verify_verdict_is_not_an_error_but_must_say_failed() -> None:
    # a design-only table whose one episode here misses its deadzone: a verdict, not an error
    table = CORPUS / "controller" / "seed-design.json"
    args = ["verify", str(table), "--runtime", "reference", "--episodes", "1", "--targets", "3"]
    args += ["--baseline", "none"]
    with workdir() as work:
        assert run_checked(args, work=work, verdict="FAILED").code == 1
        with pytest.raises(ContractViolation, match="line and its diagnosis"):
            run_checked(args, work=work)


# ---------------------------------------------------------------------------------------------
# The structure-aware mutators (atheris: in the test extra on x86-64 Linux)
# ---------------------------------------------------------------------------------------------
def test_mutators_change_the_seeds_into_documents_that_still_parse() -> None:
    """The structure-aware halves (libFuzzer's byte mutation needs a running fuzzer)."""
    try:
        import atheris  # noqa: F401 (the mutators draw their choices through it)
    except ImportError:
        if IN_CI:
            pytest.fail("atheris is not installed: the test extra installs it on x86-64 Linux")
        pytest.skip("atheris is not installed (pip install .[fuzz])")
    import io

    import pyarrow.parquet as pq

    from fuzz._mutate import Choices, mutate_json_document, mutate_parquet_table

    for target, mutate, parse in (
        ("experiments", mutate_parquet_table, lambda b: pq.ParquetFile(io.BytesIO(b)).read()),
        ("response", mutate_parquet_table, lambda b: pq.ParquetFile(io.BytesIO(b)).read()),
        ("plan", mutate_parquet_table, lambda b: pq.ParquetFile(io.BytesIO(b)).read()),
        ("controller", mutate_json_document, json.loads),
    ):
        for seed_file in sorted((CORPUS / target).glob("seed-*")):
            data = seed_file.read_bytes()
            limit = 8 * len(data) + 8192  # as fuzz/run.py's MAX_LEN
            outputs = [mutate(data, limit, Choices(seed)) for seed in range(16)]
            if seed_file.suffix == ".csv":
                assert outputs == [None] * 16  # not Parquet: libFuzzer's byte mutation
                continue
            made = [o for o in outputs if o is not None]
            assert len(made) >= 12 and all(len(o) <= limit for o in made), seed_file.name
            assert len(set(made) - {data}) >= 10, seed_file.name  # they do change the input
            for out in made:
                parse(out)


def test_the_json_mutator_takes_integers_beyond_the_float64_range() -> None:
    """Found by a 900 s run: an integer of 2**1024 in the working corpus, turned into a float by
    the mutator, raised OverflowError inside the fuzzer, which stopped at 212 s and was reported
    as a clean run (fuzz/run.py now reports a harness that stops without a finding)."""
    if not IN_CI:
        pytest.importorskip("atheris", reason="atheris is not installed (pip install .[fuzz])")
    from fuzz._mutate import Choices, Raw, _json_scalar

    outs = [_json_scalar(2**1024, Choices(seed)) for seed in range(200)]
    assert any(isinstance(o, int) and o != 2**1024 for o in outs)  # mutated as an integer
    as_float = next(seed for seed in range(200) if outs[seed] == "1e400")  # as a float
    assert isinstance(outs[as_float], Raw)
    assert _json_scalar(-(2**1024), Choices(as_float)) == Raw("-1e400")


# ---------------------------------------------------------------------------------------------
# The C runtime under libFuzzer, ASan and UBSan
# ---------------------------------------------------------------------------------------------
def _clang_or_skip() -> str:
    clang = find_clang()
    why = "clang is not installed (apt-get install clang)" if clang is None else None
    if clang is not None:
        missing = libfuzzer_missing(clang)
        why = (
            f"clang cannot link libFuzzer ({missing}; apt-get install libclang-rt-14-dev)"
            if missing
            else None
        )
    if why is not None:
        if IN_CI:
            pytest.fail(f"{why}: .ci/run must install it")
        pytest.skip(why)
    assert clang is not None
    return clang


@pytest.fixture(scope="module")
def fuzz_pulse(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The harness built from fresh exports of its tables."""
    return build(tmp_path_factory.mktemp("fuzz_pulse"), _clang_or_skip())


def _replay(exe: Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    files = [str(p) for p in sorted((CORPUS / "pulse").iterdir())]
    return subprocess.run(
        [str(exe), *files], cwd=cwd, capture_output=True, text=True, timeout=300, check=False
    )


@pytest.mark.cross
def test_pulse_corpus_keeps_its_properties_under_sanitizers(fuzz_pulse: Path) -> None:
    result = _replay(fuzz_pulse, fuzz_pulse.parent)
    assert result.returncode == 0, result.stderr[-4000:]
    executed = re.findall(r"^Executed .* in \d+ ms$", result.stderr, re.MULTILINE)
    assert len(executed) == len(list((CORPUS / "pulse").iterdir()))


@pytest.mark.cross
def test_pulse_harness_catches_a_write_past_the_capacity(fuzz_pulse: Path, tmp_path: Path) -> None:
    """A runtime whose capacity check is off by one: the corpus makes the harness abort."""
    clang = _clang_or_skip()
    build_dir = fuzz_pulse.parent
    broken = tmp_path / "toy"
    shutil.copytree(build_dir / "toy", broken)
    source = (broken / "pulse_controller.c").read_text()
    assert source.count("if (len > capacity) {") == 4
    (broken / "pulse_controller.c").write_text(
        source.replace("if (len > capacity) {", "if (len - 1 > capacity) {")
    )
    exe = tmp_path / "fuzz_pulse_broken"
    tables = [str(build_dir / name / "pulse_table.c") for name in ("toy", "awkward", "wide")]
    from fuzz.build_pulse import FLAGS

    command = [clang, *FLAGS, "-I", str(broken), "-o", str(exe)]
    sources = [str(Path(__file__).resolve().parents[1] / "fuzz" / "fuzz_pulse.c")]
    subprocess.run(
        [*command, *sources, str(broken / "pulse_controller.c"), *tables],
        check=True,
        capture_output=True,
        timeout=300,
    )
    result = _replay(exe, tmp_path)
    assert result.returncode != 0
    assert "heap-buffer-overflow" in result.stderr or "fuzz_pulse: wrong return" in result.stderr
