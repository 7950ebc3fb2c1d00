"""The README's promises about the project: its pipeline listing is what `make demo` runs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def demo_commands() -> list[str]:
    """The toolkit commands of the Makefile's demo target, as a user types them."""
    text = (ROOT / "Makefile").read_text(encoding="utf-8")
    recipe = text[text.index("demo: $(VENV)/.installed\n") :].split("\n\n", 1)[0]
    # the Makefile's simple variables (NAME := value), e.g. TABLE2's options
    names = dict(re.findall(r"^([A-Z0-9_]+) +:= +(.*)$", text, flags=re.MULTILINE))
    names.update(TK="toolkit", OUT="out/demo")
    commands = []
    for line in recipe.splitlines():
        line = line.strip()
        if line.startswith("$(TK)"):
            line = re.split(r" (?:>|\| tee) ", line)[0]  # what the Makefile keeps of the output
            commands.append(re.sub(r"\$\((\w+)\)", lambda m: names[m.group(1)], line))
    return commands


def test_the_readme_lists_exactly_what_make_demo_runs() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index("## The pipeline") :]
    listing = section[section.index("```sh\n") + 6 : section.index("\n```", section.index("```sh"))]
    assert listing.splitlines() == demo_commands()
    assert len(demo_commands()) >= 6  # ingest, campaign, four exports, verify


def test_the_readme_starts_with_the_two_commands() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    first_block = readme[readme.index("```") :].split("```")[1]
    assert first_block.split() == ["sh", "make", "demo", "make", "test"]
    assert readme.index("```") < readme.index("\n## ")  # before any section


@pytest.mark.slow
def test_your_rig_in_five_commands(tmp_path) -> None:
    """The README's five commands on a CSV log under a lab's own names, durations in ms, the
    toolkit's simulator as the rig's runner (step 5 on the bundled rig for want of a model)."""
    import shlex
    import subprocess
    import sys

    import pyarrow.compute as pc
    import pyarrow.csv as csv

    from toolkit.sim import simulate

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index("## Your rig in five commands") :]
    block = section[section.index("```sh\n") + 6 : section.index("\n```", section.index("```sh"))]
    lines = block.replace("\\\n", " ").splitlines()
    mapping = lines[0].split('"')[1]
    commands = [line.split("#")[0].replace("$MAP", mapping) for line in lines[1:]]
    assert len(commands) == 5

    log = simulate("paper", "paper", reps=10, seed=1)
    log = log.select(
        ["experiment_id", "amplitude", "duration", "initial_position", "final_position"]
    )
    log = log.set_column(2, "duration", pc.multiply(log.column("duration"), 1000.0))
    csv.write_csv(log.rename_columns(["run", "amp_Nm", "pulse_ms", "enc_start", "enc_end"]),
                  tmp_path / "myrig.csv")  # fmt: skip
    toolkit = shlex.quote(str(Path(sys.executable).with_name("toolkit")))
    runner = f"{toolkit} simulate --rig paper --plan {{plan}} --seed 1{{round}} --trajectories"
    runner += " --out {out}"
    for i, command in enumerate(commands):
        command = command.replace("python my_rig.py --plan {plan} --log {out}", runner)
        command = command.replace("--rig my_rig.toml", "--rig paper --episodes 50")
        command = command.replace("toolkit ", f"{toolkit} ", 1)
        done = subprocess.run(command, shell=True, cwd=tmp_path, capture_output=True, text=True)
        assert done.returncode == 0, f"step {i + 1}: {command}\n{done.stdout}\n{done.stderr}"
    assert (tmp_path / "campaign" / "certified.json").exists()
    assert (tmp_path / "firmware" / "pulse" / "pulse_controller.h").exists()
    assert (tmp_path / "ros" / "pulse_controller" / "package.xml").exists()
    assert "PASSED" in done.stdout
