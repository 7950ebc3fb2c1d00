"""tools/mutate.py: the survivors docs/mutants.md already names are told from the new ones."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))

import mutate

DOC = """# Mutation testing

## toolkit/condition.py

| `x_f__mutmut_3`, `_5` | ... |
| `x_g__mutmut_7` .. `_9`, `x_h__mutmut_1` and `_4` | ... |

## toolkit/controller.py

| `x_f__mutmut_11` | ... |
| `xǁTableǁ__init____mutmut_2`, `_4` | ... |
"""


def test_listed_reads_full_names_short_numbers_and_ranges_of_one_section() -> None:
    names = mutate.listed("toolkit/condition.py", DOC)
    short = sorted(n.removeprefix("toolkit.condition.") for n in names)
    assert short == [
        "x_f__mutmut_3",
        "x_f__mutmut_5",
        "x_g__mutmut_7",
        "x_g__mutmut_8",
        "x_g__mutmut_9",
        "x_h__mutmut_1",
        "x_h__mutmut_4",
    ]
    assert mutate.listed("toolkit/controller.py", DOC) == {
        "toolkit.controller.x_f__mutmut_11",
        "toolkit.controller.xǁTableǁ__init____mutmut_2",
        "toolkit.controller.xǁTableǁ__init____mutmut_4",
    }
    assert mutate.listed("toolkit/certify.py", DOC) == set()


def test_every_module_has_its_section_in_docs_mutants() -> None:
    for module, _ in mutate.MODULES.values():
        assert mutate.listed(module), module
