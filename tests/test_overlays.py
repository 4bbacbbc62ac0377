"""Files laid over a scenario with ``--with`` (and scenario files): whatever a file holds — valid TOML of
any shape, keys of the schema with hostile values, unknown sections, deep nesting, random bytes — loading
it either gives a valid scenario or refuses it in one line naming the problem (a ScenarioError), never
another exception."""

from __future__ import annotations

import dataclasses
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pkmctl.errors import PkmctlError
from pkmctl.scenario import _FIXED, _REGISTRIES, load_scenario_data, scenario_from_dict
from pkmctl.schema import key_of

SECTIONS = {**{s: list(c.__dataclass_fields__) for s, c in _FIXED.items()},
            **{s: sorted({key_of(f) for c in reg.values() for f in dataclasses.fields(c)} | {"kind"})
               for s, reg in _REGISTRIES.items()}}

scalars = st.one_of(st.integers(-10**12, 10**12), st.floats(allow_nan=True, allow_infinity=True),
                    st.booleans(), st.text(max_size=12), st.sampled_from(["par2", "delta", "pd", "nan", ""]))
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4), max_leaves=12)


@st.composite
def overlays(draw):
    """A TOML document: some real sections with real and made-up keys, perhaps a made-up section."""
    doc = {}
    for section in draw(st.lists(st.sampled_from(sorted(SECTIONS)), max_size=4, unique=True)):
        keys = draw(st.lists(st.sampled_from(SECTIONS[section]) | st.text("abcxyz_", min_size=1, max_size=6),
                             max_size=4, unique=True))
        doc[section] = {k: draw(values) for k in keys}
    if draw(st.booleans()):
        doc[draw(st.text("abcxyz", min_size=1, max_size=5))] = draw(values)
    return doc


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(repr(value), repr(value))
    if isinstance(value, str):
        return '"' + value.replace("\\\\", "\\\\\\\\").replace('"', '\\\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return str(value)


def _dump(doc: dict) -> str:
    lines = [f"{k} = {_toml(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for section, body in doc.items():
        if isinstance(body, dict):
            lines.append(f"[{section}]")
            lines += [f"{k} = {_toml(v)}" for k, v in body.items()]
    return "\n".join(lines) + "\n"


def _load(path):
    data, _ = load_scenario_data("table4_dm", [], [path])
    return scenario_from_dict(data)


def _one_line_refusal_or_scenario(path) -> None:
    try:
        _load(path)
    except PkmctlError as err:
        assert str(err) and "\n" not in str(err)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(doc=overlays())
def test_any_toml_overlay_loads_or_is_refused_in_one_line(tmp_path, doc):
    path = tmp_path / "overlay.toml"
    text = _dump(doc)
    try:
        tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError):
        return  # a text this test's writer cannot make TOML of (a key TOML refuses): not an overlay
    path.write_text(text, encoding="utf-8")
    _one_line_refusal_or_scenario(path)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(raw=st.binary(max_size=300) | st.text(max_size=300).map(str.encode))
def test_any_bytes_given_as_an_overlay_load_or_are_refused_in_one_line(tmp_path, raw):
    path = tmp_path / "overlay.toml"
    path.write_bytes(raw)
    _one_line_refusal_or_scenario(path)


def test_a_deeply_nested_overlay_is_refused_in_one_line(tmp_path):
    for depth in (20, 800):
        path = tmp_path / f"deep{depth}.toml"
        path.write_text("x = " + "[" * depth + "]" * depth + "\n", encoding="utf-8")
        _one_line_refusal_or_scenario(path)


def test_a_shipped_overlay_is_laid_by_name_in_every_command_s_loader(tmp_path, monkeypatch):
    """``--with par2_real`` names the shipped calibrated Par2 wherever layers are read (run, sweep, rt,
    tune: they all go through one loader); a file of that name in the working folder is not mistaken
    for it only when it has a suffix."""
    from pkmctl.scenario import load_scenario, shipped_files

    assert "par2_real" in shipped_files("overlays")
    monkeypatch.chdir(tmp_path)
    calibrated = load_scenario("table4_dm", layers=["par2_real"])
    assert calibrated.plant.model == "flexible" and calibrated.plant.delay_samples == 2
    (tmp_path / "mine.toml").write_text("[plant]\ndelay_samples = 1\n")
    assert load_scenario("table4_dm", layers=["par2_real", "mine.toml"]).plant.delay_samples == 1
    with pytest.raises(PkmctlError, match="neither a file nor a shipped one"):
        load_scenario("table4_dm", layers=["par2_unreal"])
