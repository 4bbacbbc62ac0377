"""The scenario schema as a whole: every bound enforced, every key documented, hostile values refused.

The hypothesis tests draw values for every key of every section (valid, on a bound, beyond it, of
the wrong type, non-finite, huge) and require what a user relies on: the run completes with metrics
that are valid JSON, or it is refused with one line — within a time bound, and, through the command,
with exit code 2 and no traceback.
"""

import dataclasses
import json
import math
import time
import typing
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pkmctl.errors import PkmctlError, ScenarioError
from pkmctl.experiments import paper_scenario
from pkmctl.loop import simulate
from pkmctl.scenario import _FIXED, _REGISTRIES, reference_markdown, scenario_from_dict
from pkmctl.schema import key_of
from tests.cli_server import pkmctl

ROOT = Path(__file__).resolve().parents[1]
SECTIONS = [(sec, cls) for sec, cls in _FIXED.items()] + [
    (sec, cls) for sec, reg in _REGISTRIES.items() for cls in reg.values()]
KEYS = [(sec, cls, f) for sec, cls in SECTIONS for f in dataclasses.fields(cls)]


def _body(sec, cls, key, value):
    body = {key: value}
    if hasattr(cls, "kind"):
        body["kind"] = cls.kind
    return {"name": "schema", sec: body}


def _beyond(meta):
    """Values just outside each numeric bound of a field."""
    for word, step in (("gt", 0.0), ("min", -1.0), ("lt", 0.0), ("max", 1.0)):
        if word in meta:
            b = meta[word]
            yield word, (b if step == 0.0 else (b - 1 if step < 0 else b + 1) if isinstance(b, int)
                         else b + step * max(1e-9, 1e-6 * abs(b)))


@pytest.mark.parametrize("sec, cls, f", KEYS, ids=[f"{s}.{c.__name__}.{f.name}" for s, c, f in KEYS])
def test_every_bound_and_choice_of_the_schema_is_enforced(sec, cls, f):
    key = key_of(f)
    for _, value in _beyond(f.metadata):
        with pytest.raises(ScenarioError, match=rf"{sec}\.{key}(\[0\])? must be"):
            data = _body(sec, cls, key, [value, value] if typing.get_origin(
                typing.get_type_hints(cls)[f.name]) is tuple else value)
            scenario_from_dict(data)
    if "choices" in f.metadata:
        with pytest.raises(ScenarioError, match=rf"{sec}\.{key} must be one of"):
            scenario_from_dict(_body(sec, cls, key, "not-a-choice"))
    with pytest.raises(ScenarioError, match=rf"{sec}\.{key}"):
        scenario_from_dict(_body(sec, cls, key, {"a": "table"}))


def test_every_key_has_a_unit_entry_and_a_meaning():
    for sec, _, f in KEYS:
        assert "unit" in f.metadata, f"{sec}.{key_of(f)} has no unit metadata"
    reference = reference_markdown()
    for sec, _, f in KEYS:
        row = next(line for line in reference.splitlines() if line.startswith(f"| `{key_of(f)}` |"))
        assert row.rstrip(" |").split("|")[-1].strip(), f"{sec}.{key_of(f)} has no meaning in its docstring"


def _numeric(cls, f) -> bool:
    hint = typing.get_type_hints(cls)[f.name]
    args = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]
    return any(a in (int, float) or typing.get_origin(a) is tuple for a in args)


NUMERIC = [(sec, cls, f) for sec, cls, f in KEYS if _numeric(cls, f) and "choices" not in f.metadata]


@pytest.mark.parametrize("sec, cls, f", NUMERIC, ids=[f"{s}.{c.__name__}.{f.name}" for s, c, f in NUMERIC])
def test_every_numeric_key_is_bounded_on_both_sides(sec, cls, f):
    """A physically absurd value is refused where it enters: no numeric key is open-ended."""
    meta = f.metadata
    assert {"min", "gt"} & set(meta), f"{sec}.{key_of(f)} has no lower bound"
    assert {"max", "lt"} & set(meta), f"{sec}.{key_of(f)} has no upper bound"
    if isinstance(default := f.default, int | float) and not isinstance(default, bool):
        upper = meta.get("max", meta.get("lt"))
        assert default <= upper / 10 or upper <= 1e4, (
            f"{sec}.{key_of(f)}: its default {default} is within a factor 10 of its bound {upper}")


@pytest.mark.parametrize("key, value", [("robot.l", 50.0), ("robot.M_tp", 1e3), ("robot.g", 98.1),
                                        ("plant.tau_max", 1e7), ("plant.payload", 500.0),
                                        ("model.f_c", [-0.5, 0.5]), ("model.I_a", [1e3, 0.2]),
                                        ("controller.K", 1e9), ("safety.v_max", 1e5),
                                        ("trajectory.stroke", 30.0)])
def test_a_physically_absurd_value_is_refused_naming_the_key(key, value):
    """A value no real robot has (a 50 m arm, a negative Coulomb friction) is refused, not simulated."""
    with pytest.raises(ScenarioError, match=rf"{key.replace('.', r'[.]')}(\[\d\])? must be"):
        paper_scenario("table4_dm").set(key, value)


def test_the_key_reference_gives_the_reason_of_a_shared_bound():
    row = next(line for line in reference_markdown().splitlines() if line.startswith("| `M_tp` |"))
    assert "≤ 100" in row and "heavier than any link" in row


def test_the_shipped_key_reference_is_the_schemas():
    assert (ROOT / "docs" / "scenario-reference.md").read_text(encoding="utf-8") == reference_markdown()


def _large(meta, default):
    """A large value the schema may accept: the upper bound, else 35 000 times the default (or 35 000)."""
    for word in ("max", "lt"):
        if word in meta:
            return meta[word]
    return 3.5e4 * abs(default) if isinstance(default, int | float) and default else 3.5e4


NUMERIC = [(sec, cls, f) for sec, cls, f in KEYS if typing.get_type_hints(cls)[f.name] in (int, float)]
MEMORY_BOUND = 512 * 2**20  # B: a run of the short scenario needs a few MiB


_COMPILED: set = set()
"""The sections' kinds whose kernels :func:`_compiled_outside_tracemalloc` has compiled."""


def _with_section(sec, cls, values: dict) -> dict:
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in SHORT.items()}
    data[sec] = {**({"kind": cls.kind} if hasattr(cls, "kind") else {}), **values}
    return data


def _compiled_outside_tracemalloc(sec, cls) -> None:
    """Run the short scenario once with the section's kind at its defaults, so that its kernels compile
    before tracemalloc traces: under it Numba's compiler ran 3 times slower (160 s against 55 s for the
    flexible plant's loop, measured on a fresh cache), and what it allocates is not the run's."""
    if (sec, cls) not in _COMPILED:
        _COMPILED.add((sec, cls))
        try:
            simulate(scenario_from_dict(_with_section(sec, cls, {})))
        except PkmctlError:  # a kind that needs other keys: the test's own run is refused the same way
            pass


@pytest.mark.parametrize("sec, cls, f", NUMERIC, ids=[f"{s}.{c.__name__}.{f.name}" for s, c, f in NUMERIC])
def test_a_large_value_of_any_key_is_refused_or_runs_in_bounded_memory(sec, cls, f):
    """No key's size may drive an allocation (a grid, a buffer) beyond what the run itself needs."""
    import tracemalloc

    value = _large(f.metadata, f.default)
    if typing.get_type_hints(cls)[f.name] is int:
        value = int(value)
    _compiled_outside_tracemalloc(sec, cls)
    data = _with_section(sec, cls, {key_of(f): value})
    tracemalloc.start()
    try:
        simulate(scenario_from_dict(data))
    except PkmctlError:
        pass
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert peak < MEMORY_BOUND, f"{sec}.{key_of(f)} = {value:g} allocated {peak / 2**20:.0f} MiB"


def _hostile(meta, hint):
    hint = typing.get_args(hint)[0] if typing.get_origin(hint) in (typing.Union, type(int | None)) else hint
    numbers = [st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**20, 10**20),
               st.sampled_from([0, 1, -1, 1e300, 1e-300, 2**63])]
    for word in ("gt", "min", "lt", "max"):
        if word in meta:
            b = float(meta[word])
            numbers.append(st.floats(b - abs(b) - 1, b + abs(b) + 1))
    if hint is bool:
        return st.one_of(st.booleans(), st.integers(0, 1), st.text(max_size=3))
    if hint is str:
        return st.one_of(st.sampled_from(list(meta.get("choices", ["x"]))), st.text(max_size=8), *numbers)
    if typing.get_origin(hint) is tuple:
        return st.one_of(st.lists(st.one_of(*numbers), max_size=5), st.text(max_size=3))
    return st.one_of(*numbers, st.text(max_size=3), st.booleans())


def _draw_case():
    return st.sampled_from(KEYS).flatmap(
        lambda k: st.tuples(st.just(k), _hostile(k[2].metadata, typing.get_type_hints(k[1])[k[2].name])))


SHORT = paper_scenario("table4_dm", ["trajectory.cycles=1"]).to_dict()
TIME_BOUND = 120.0  # s for one example: a hang guard (a refusal is immediate, a run a few seconds)


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_draw_case())
def test_any_value_of_any_key_runs_or_is_refused_with_one_line(case):
    (sec, cls, f), value = case
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in SHORT.items()}
    body = {key_of(f): value}
    if hasattr(cls, "kind"):
        body = {"kind": cls.kind, **body}
    data[sec] = body
    start = time.perf_counter()
    try:
        run = simulate(scenario_from_dict(data))
    except PkmctlError as err:
        assert str(err) and "\n" not in str(err)
    else:
        json.dumps(run.metrics(), allow_nan=False)  # never NaN where a JSON number is expected
    assert time.perf_counter() - start < TIME_BOUND


def _cli_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, float) and not math.isfinite(value):
        return {math.inf: "inf", -math.inf: "-inf"}.get(value, "nan")
    if isinstance(value, list):
        return "[" + ", ".join(_cli_value(v) for v in value) + "]"
    return repr(value)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(_draw_case())
def test_the_command_exits_0_or_2_with_one_line_and_no_traceback(tmp_path, case):
    (sec, cls, f), value = case
    sets = ["--set", "trajectory.cycles=1", "--set", f"{sec}.{key_of(f)}={_cli_value(value)}"]
    if hasattr(cls, "kind"):
        sets += ["--set", f"{sec}.kind={cls.kind}"]
    out = tmp_path / f"o{time.monotonic_ns()}"
    res = pkmctl("run", "table4_dm", "--out", str(out), *sets, timeout=TIME_BOUND + 30)
    lines = [ln for ln in res.stderr.splitlines() if not ln.startswith(("pkmctl: note:", "pkmctl: warning:"))]
    assert "Traceback" not in res.stderr
    if res.returncode == 0:
        assert (out / "table4_dm_metrics.json").exists()
        json.loads((out / "table4_dm_metrics.json").read_text())
    else:
        assert res.returncode == 2 and len(lines) == 1 and lines[0].startswith("pkmctl: error:"), res.stderr
        assert not out.exists()


def test_a_value_checked_before_is_normalised_and_refused_as_the_first_time():
    from pkmctl.scenario import load_scenario

    base = load_scenario("table4_dm")
    for _ in range(2):  # the second time every value comes from the checked values
        zero = base.set("plant.payload", 0.0).plant.payload
        negative_zero = base.set("plant.payload", -0.0).plant.payload
        assert (math.copysign(1.0, zero), math.copysign(1.0, negative_zero)) == (1.0, -1.0)
        as_int = base.set("plant.payload", 1).plant.payload
        assert type(as_int) is float and as_int == 1.0
        offsets = base.set("plant.torque_offset", [-0.0, 2]).plant.torque_offset
        assert [math.copysign(1.0, v) for v in offsets] == [-1.0, 1.0] and type(offsets) is tuple
        with pytest.raises(ScenarioError, match="plant.payload must be ≥ 0"):
            base.set("plant.payload", -1.0)
        with pytest.raises(ScenarioError, match="plant.payload"):
            base.set("plant.payload", True)


def test_a_value_derived_from_a_section_is_built_once_per_section_object():
    from pkmctl.loop import nominal_robot
    from pkmctl.scenario import load_scenario

    base = load_scenario("table4_dm")
    point = base.set("plant.payload", 0.5)
    assert nominal_robot(point) is nominal_robot(base)  # the robot section is shared
    other = base.set("robot.M_tp", 0.6)
    assert nominal_robot(other) is not nominal_robot(base)
    assert nominal_robot(other).dynamics.M_tp == 0.6 and nominal_robot(base).dynamics.M_tp == 0.5
    d = base.to_dict()
    d["controller"]["theta0"].append(9.0)
    assert base.to_dict() != d  # to_dict's lists are the caller's own


def test_only_values_the_check_converts_are_remembered():
    from pkmctl.schema import _converted

    assert all(_converted(h) for h in (bool, str, int, float, float | None, tuple[float, ...]))
    assert not any(_converted(h) for h in (list[float], dict, object))
