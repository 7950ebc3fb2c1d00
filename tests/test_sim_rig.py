"""Rig presets: loading, unit and domain checks, perturbation, the two bundled rigs, and the
friction law."""

from __future__ import annotations

import math
import tomllib
from dataclasses import fields, replace
from pathlib import Path

import pytest

from toolkit.errors import DataError, MissingFileError, UsageError
from toolkit.sim.rig import FRICTION_LAWS, RIG_DIR, Rig, bundled_rigs, load_rig, rig_from_dict

PAPER_TOML = RIG_DIR / "paper.toml"


def _paper_dict() -> dict:
    return tomllib.loads(PAPER_TOML.read_text(encoding="utf-8"))


def _write(tmp_path: Path, data: dict) -> Path:
    """Write a preset dictionary back as TOML (two levels of tables, inline parameters)."""
    lines = []
    scalars = {k: v for k, v in data.items() if not isinstance(v, dict)}
    for k, v in scalars.items():
        lines.append(f"{k} = {_toml_value(v)}")

    def table(prefix: str, node: dict) -> None:
        params = {k: v for k, v in node.items() if isinstance(v, dict) and "value" in v}
        subs = {k: v for k, v in node.items() if isinstance(v, dict) and "value" not in v}
        others = {k: v for k, v in node.items() if not isinstance(v, dict)}
        lines.append(f"[{prefix}]")
        for k, v in others.items():
            lines.append(f"{k} = {_toml_value(v)}")
        for k, v in params.items():
            inner = ", ".join(f"{kk} = {_toml_value(vv)}" for kk, vv in v.items())
            lines.append(f"{k} = {{ {inner} }}")
        for k, v in subs.items():
            table(f"{prefix}.{k}", v)

    for k, v in data.items():
        if isinstance(v, dict):
            table(k, v)
    path = tmp_path / "rig.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _toml_value(v: object) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v)


def test_paper_preset_has_the_papers_hardware_figures() -> None:
    rig = load_rig("paper")
    assert isinstance(rig, Rig)
    assert rig.name == "paper"
    assert rig.counts_per_rev == 1_024_000
    assert rig.count_angle == pytest.approx(6.136e-6, rel=1e-3)
    assert rig.sample_period == pytest.approx(0.001)
    assert rig.max_torque == pytest.approx(50.0)
    assert rig.record_length == pytest.approx(0.1)
    # Positive torque makes the paper's encoder count down (Table 2).
    assert rig.encoder_direction == -1
    assert rig.substeps * rig.integration_step == pytest.approx(rig.sample_period)


def test_bundled_presets_and_path_loading(tmp_path: Path) -> None:
    assert {"paper", "benchtop"} <= set(bundled_rigs())
    copy = tmp_path / "mine.toml"
    copy.write_text(PAPER_TOML.read_text(encoding="utf-8"), encoding="utf-8")
    assert load_rig(str(copy)) == load_rig("paper")
    assert _write(tmp_path, _paper_dict()).exists()
    assert load_rig(_write(tmp_path, _paper_dict())) == load_rig("paper")


def test_unknown_rig_name_is_a_usage_error() -> None:
    with pytest.raises(UsageError, match=r"unknown rig 'nosuchrig'.*paper"):
        load_rig("nosuchrig")
    with pytest.raises(MissingFileError, match="no such file"):
        load_rig("missing/dir/rig.toml")


def test_missing_parameter_names_file_and_parameter(tmp_path: Path) -> None:
    data = _paper_dict()
    del data["mechanism"]["inertia"]
    path = _write(tmp_path, data)
    with pytest.raises(DataError) as err:
        load_rig(path)
    assert str(path) in str(err.value)
    assert "mechanism.inertia" in str(err.value)
    assert "missing" in str(err.value)


def test_wrong_unit_is_refused(tmp_path: Path) -> None:
    data = _paper_dict()
    data["mechanism"]["inertia"]["unit"] = "kg"
    with pytest.raises(DataError, match=r"mechanism\.inertia.*unit 'kg'.*kg·m²"):
        load_rig(_write(tmp_path, data))
    data = _paper_dict()
    data["amplifier"]["time_constant"]["unit"] = "ms"
    with pytest.raises(DataError, match=r"amplifier\.time_constant"):
        load_rig(_write(tmp_path, data))


def test_ascii_unit_spellings_are_accepted(tmp_path: Path) -> None:
    data = _paper_dict()
    data["mechanism"]["inertia"]["unit"] = "kg*m^2"
    data["amplifier"]["max_torque"]["unit"] = "N m"
    assert load_rig(_write(tmp_path, data)) == load_rig("paper")


@pytest.mark.parametrize(
    ("section", "key", "value", "message"),
    [
        (("mechanism",), "inertia", -0.5, "must be positive"),
        (("amplifier",), "max_torque", 0.0, "must be positive"),
        (("friction", "positive"), "viscous", -1.0, "must not be negative"),
        (("random",), "roughness", 1.5, r"\[0, 1\)"),
        (("encoder",), "direction", 2, r"\+1 or -1"),
        (("encoder",), "counts_per_rev", 1000.5, "not an integer"),
        (("mechanism",), "inertia", "heavy", "not a number"),
    ],
)
def test_values_out_of_domain_are_refused(
    tmp_path: Path, section: tuple[str, ...], key: str, value: object, message: str
) -> None:
    data = _paper_dict()
    node = data
    for part in section:
        node = node[part]
    node[key]["value"] = value
    with pytest.raises(DataError, match=message) as err:
        load_rig(_write(tmp_path, data))
    assert ".".join((*section, key)) in str(err.value)


def test_inconsistent_parameters_are_refused(tmp_path: Path) -> None:
    data = _paper_dict()
    data["friction"]["negative"]["coulomb"]["value"] = 99.0
    with pytest.raises(DataError, match=r"friction\.negative\.coulomb.*exceeds"):
        load_rig(_write(tmp_path, data))
    data = _paper_dict()
    data["integration"]["step"]["value"] = 3e-4
    with pytest.raises(DataError, match="integer multiple"):
        load_rig(_write(tmp_path, data))


def test_unknown_parameter_and_bad_toml_are_refused(tmp_path: Path) -> None:
    data = _paper_dict()
    data["mechanism"]["inertai"] = {"value": 1.0, "unit": "kg·m²"}
    with pytest.raises(DataError, match=r"unknown parameter 'mechanism\.inertai'"):
        load_rig(_write(tmp_path, data))
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n", encoding="utf-8")
    with pytest.raises(DataError, match="not a valid TOML"):
        load_rig(bad)
    with pytest.raises(DataError, match="'name'"):
        rig_from_dict({k: v for k, v in _paper_dict().items() if k != "name"})


def test_perturbation_stays_within_the_fraction_and_is_seeded() -> None:
    rig = load_rig("paper")
    names = [
        "inertia",
        "static_friction_positive",
        "coulomb_friction_positive",
        "viscous_friction_positive",
        "static_friction_negative",
        "coulomb_friction_negative",
        "viscous_friction_negative",
    ]
    changed = set()
    for seed in range(20):
        p = rig.with_perturbation(0.1, seed)
        for n in names:
            ratio = getattr(p, n) / getattr(rig, n)
            assert 0.9 - 1e-12 <= ratio <= 1.1 + 1e-12, (n, ratio)
            if abs(ratio - 1.0) > 1e-3:
                changed.add(n)
        assert p.coulomb_friction_positive <= p.static_friction_positive
        assert p.counts_per_rev == rig.counts_per_rev
        assert p.sample_period == rig.sample_period
    assert changed == set(names)
    assert rig.with_perturbation(0.1, 3) == rig.with_perturbation(0.1, 3)
    assert rig.with_perturbation(0.1, 3) != rig.with_perturbation(0.1, 4)
    assert rig.with_perturbation(0.0, 3).inertia == rig.inertia
    for bad in (-0.1, 1.0, math.nan):
        with pytest.raises(UsageError):
            rig.with_perturbation(bad, 0)


def test_second_preset_differs_in_every_respect_that_matters() -> None:
    paper, other = load_rig("paper"), load_rig("benchtop")
    assert other.counts_per_rev != paper.counts_per_rev
    assert other.encoder_direction != paper.encoder_direction
    assert other.sample_period != paper.sample_period
    assert other.max_torque != paper.max_torque
    assert other.amplifier_time_constant != paper.amplifier_time_constant
    assert not 0.5 < other.inertia / paper.inertia < 2.0
    for name in ("static", "coulomb", "viscous"):
        for d in ("positive", "negative"):
            key = f"{name}_friction_{d}"
            assert getattr(other, key) != pytest.approx(getattr(paper, key), rel=0.1), key
    # Asymmetry the other way round: the paper's rig is stiffer in the negative direction.
    assert paper.coulomb_friction_negative > paper.coulomb_friction_positive
    assert other.coulomb_friction_positive > other.coulomb_friction_negative
    assert other.static_friction_positive > other.static_friction_negative
    assert other.surface_seed != paper.surface_seed


def test_friction_law_is_optional_and_defaults_to_elastoplastic(tmp_path: Path) -> None:
    rig = load_rig("paper")
    assert rig.friction_law == "elastoplastic" == FRICTION_LAWS[0]
    assert load_rig("benchtop").friction_law == "elastoplastic"
    data = _paper_dict()
    del data["friction"]["law"]  # a preset written before the key
    assert load_rig(_write(tmp_path, data)) == rig
    # Built in code, the law is a keyword with the same default; the other fields keep their
    # positions.
    values = {f.name: getattr(rig, f.name) for f in fields(rig) if f.name != "friction_law"}
    assert Rig(**values) == rig
    assert rig.to_dict()["friction_law"] == "elastoplastic"


def test_dahl_law_parses_from_a_preset(tmp_path: Path) -> None:
    data = _paper_dict()
    data["friction"]["law"] = "dahl"
    rig = load_rig(_write(tmp_path, data))
    assert rig.friction_law == "dahl"
    assert rig == replace(load_rig("paper"), friction_law="dahl")
    assert rig != load_rig("paper") and hash(rig) != hash(load_rig("paper"))


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("lugre", r"'friction\.law' is 'lugre'; allowed values: \"elastoplastic\", \"dahl\""),
        ("Dahl", r"'friction\.law' is 'Dahl'; allowed values: \"elastoplastic\", \"dahl\""),
        (1, r"'friction\.law' must be a string, one of \"elastoplastic\", \"dahl\""),
        ({"value": "dahl", "unit": "1"}, r"'friction\.law' must be a string.*law = \"dahl\""),
    ],
)
def test_a_bad_friction_law_names_the_file_the_key_and_the_allowed_values(
    tmp_path: Path, value: object, message: str
) -> None:
    data = _paper_dict()
    if isinstance(value, dict):
        # the table form, as the quantities are written: refused with the plain form to use
        path = tmp_path / "rig.toml"
        text = PAPER_TOML.read_text(encoding="utf-8")
        path.write_text(
            text.replace('law = "elastoplastic"', 'law = { value = "dahl", unit = "1" }'),
            encoding="utf-8",
        )
    else:
        data["friction"]["law"] = value
        path = _write(tmp_path, data)
    with pytest.raises(DataError, match=message) as err:
        load_rig(path)
    assert str(err.value).startswith(str(path))
    with pytest.raises(UsageError, match=r"friction\.law.*allowed values"):
        replace(load_rig("paper"), friction_law="coulomb")
