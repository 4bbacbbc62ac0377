"""Scenarios: every parameter of one simulation, validated, frozen, loadable from TOML.

A scenario file has one section per part of the model, keys named after the paper's symbols::

    [robot]       Table 1–2 parameters and the gear ratio          (RobotConfig)
    [trajectory]  pick-and-place reference, REFERENCE §5           (PickAndPlace)
    [plant]       model, RK4 substeps, torque limit, delay, payload (PlantConfig)
    [sensor]      encoder                                          (SensorConfig)
    [controller]  kind = "pd" | "dual_mode", then its gains        (PD, DualMode)
    [observer]    kind = "high_gain" | "oracle", then its gains    (HighGain, TrueVelocity)
    [simulation]  sampling period                                  (SimulationConfig)

Every section is a frozen dataclass; :func:`section_from_mapping` is the one mechanism that checks
keys, types, ranges and choices from the dataclass fields and their metadata (``key``, ``min``,
``gt``, ``max``, ``choices``), and raises :class:`~pkmctl.errors.ScenarioError` naming the key.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

from pkmctl.control import CONTROLLERS
from pkmctl.errors import ScenarioError
from pkmctl.observers import OBSERVERS
from pkmctl.robots import Par2, Par2Dynamics, Par2Geometry
from pkmctl.trajectory import PickAndPlace


@dataclass(frozen=True)
class RobotConfig:
    """The robot: Par2 with Table 1 geometry, Table 2 dynamics and its gearbox.

    Parameters
    ----------
    name : str
        Robot model (``"par2"``).
    l, L, d_tp, D, z0 : float
        Table 1, m. ``x_p`` (m) defaults to ``D + d_tp/2``.
    I_mot, I_arm : float
        Table 2, kg·m².
    M_arm, M_forearm, M_tp : float
        Table 2, kg.
    f_v : float
        Viscous friction, N·m·s/rad.
    g : float
        Gravity, m/s².
    gear_ratio : float
        Motor turns per joint turn (21 for the TPM 050).
    """

    name: str = field(default="par2", metadata={"choices": ("par2",)})
    l: float = field(default=0.375, metadata={"gt": 0.0})
    L: float = field(default=0.825, metadata={"gt": 0.0})
    d_tp: float = field(default=0.1, metadata={"gt": 0.0})
    D: float = field(default=0.25, metadata={"min": 0.0})
    z0: float = field(default=0.9, metadata={"gt": 0.0})
    x_p: float | None = field(default=None, metadata={"gt": 0.0})
    I_mot: float = field(default=0.19, metadata={"min": 0.0})
    I_arm: float = field(default=0.019, metadata={"min": 0.0})
    M_arm: float = field(default=0.82, metadata={"min": 0.0})
    M_forearm: float = field(default=0.14, metadata={"min": 0.0})
    M_tp: float = field(default=0.5, metadata={"min": 0.0})
    f_v: float = field(default=0.8, metadata={"min": 0.0})
    g: float = field(default=9.81, metadata={"min": 0.0})
    gear_ratio: float = field(default=21.0, metadata={"gt": 0.0})

    def __post_init__(self) -> None:
        self.robot()  # validates the geometry and dynamics together

    def robot(self) -> Par2:
        """The nominal robot (what the controller and observer believe)."""
        geo = Par2Geometry(l=self.l, L=self.L, d_tp=self.d_tp, D=self.D, z0=self.z0, x_p=self.x_p)
        dyn = Par2Dynamics(I_mot=self.I_mot, I_arm=self.I_arm, M_arm=self.M_arm,
                           M_forearm=self.M_forearm, M_tp=self.M_tp, f_v=self.f_v, g=self.g)
        return Par2(geo, dyn)


@dataclass(frozen=True)
class PlantConfig:
    """The simulated real robot.

    Parameters
    ----------
    model : str
        ``"rigid"`` or ``"flexible"`` (compliant motor–arm transmissions, encoders on the motors).
    f_n : float
        Flexible plant: first elastic natural frequency at the workspace centre, Hz.
    zeta : float
        Flexible plant: damping ratio of that mode.
    substeps : int
        RK4 steps per sampling period. The default 1 is chosen by measurement: over the Table 4
        run it is within 4e-11 rad of a 256-substep integration (``pkmctl bench`` reports it).
    tau_max : float
        Torque limit per joint, N·m.
    delay_samples : int
        Actuation delay, sampling periods.
    payload : float
        Mass added to the plate in the plant only (the controller keeps the nominal model), kg.
    """

    model: str = field(default="rigid", metadata={"choices": ("rigid", "flexible")})
    f_n: float = field(default=30.0, metadata={"gt": 0.0, "max": 1000.0})
    zeta: float = field(default=0.03, metadata={"min": 0.0, "max": 1.0})
    substeps: int = field(default=1, metadata={"min": 1, "max": 10_000})
    tau_max: float = field(default=500.0, metadata={"gt": 0.0})
    delay_samples: int = field(default=0, metadata={"min": 0, "max": 10_000})
    payload: float = field(default=0.0, metadata={"min": 0.0})


@dataclass(frozen=True)
class SensorConfig:
    """Joint encoders (on the motors).

    Parameters
    ----------
    counts_per_rev : int
        Counts per motor revolution (Heidenhain EQN1325: 8192).
    quantize : bool
        False gives ideal, unquantized position measurements.
    """

    counts_per_rev: int = field(default=8192, metadata={"min": 1})
    quantize: bool = True


@dataclass(frozen=True)
class SimulationConfig:
    """Sampling.

    Parameters
    ----------
    Ts : float
        Sampling period, s (0.5 ms in the paper).
    """

    Ts: float = field(default=0.0005, metadata={"gt": 0.0, "max": 0.1})


_TRAJECTORY_LIMITS = {
    "peak_g": {"gt": 0.0, "max": 200.0}, "motion_time": {"gt": 0.0}, "stroke": {"gt": 0.0},
    "dwell_time": {"min": 0.0}, "stop_window": {"min": 0.0}, "cycles": {"min": 1, "max": 10_000},
    "max_condition": {"gt": 1.0}, "profile": {"choices": ("quintic", "septic", "cycloidal")},
    "mode": {"choices": ("fixed_time", "fixed_stroke")},
    "shaper": {"choices": ("none", "zv", "zvd", "ei")}, "shaper_hz": {"gt": 0.0},
    "shaper_zeta": {"min": 0.0, "max": 0.9},
}


@dataclass(frozen=True)
class Scenario:
    """Everything one simulation needs.

    Parameters
    ----------
    robot, trajectory, plant, sensor, controller, observer, simulation
        The sections; see the module docstring.
    name : str
        A label for reports and file names.
    """

    robot: RobotConfig = field(default_factory=RobotConfig)
    trajectory: PickAndPlace = field(default_factory=PickAndPlace)
    plant: PlantConfig = field(default_factory=PlantConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    controller: object = field(default_factory=lambda: CONTROLLERS["dual_mode"]())
    observer: object = field(default_factory=lambda: OBSERVERS["high_gain"]())
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    name: str = "scenario"

    def replace(self, **changes) -> Scenario:
        """A copy with sections replaced."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Nested plain-data form (the inverse of :func:`scenario_from_dict`)."""
        out: dict = {"name": self.name}
        for sec in _SECTIONS:
            obj = getattr(self, sec)
            d = {_key(f): _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
            d = {k: v for k, v in d.items() if v is not None}
            if sec in ("controller", "observer"):
                d = {"kind": obj.kind, **d}
            out[sec] = d
        return out

    def to_toml(self) -> str:
        """The scenario as a TOML document that :func:`load_scenario` reads back."""
        d = self.to_dict()
        lines = [f"name = {_toml_value(d.pop('name'))}"]
        for sec, body in d.items():
            lines.append(f"\n[{sec}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in body.items()]
        return "\n".join(lines) + "\n"


_SECTIONS = ("robot", "trajectory", "plant", "sensor", "controller", "observer", "simulation")
_DEFAULT_KIND = {"controller": "dual_mode", "observer": "high_gain"}
_FIXED = {"robot": RobotConfig, "trajectory": PickAndPlace, "plant": PlantConfig,
          "sensor": SensorConfig, "simulation": SimulationConfig}


def _key(f: dataclasses.Field) -> str:
    return f.metadata.get("key", f.name)


def _plain(v):
    return list(v) if isinstance(v, tuple) else v


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def _check_value(name: str, hint, value, meta: dict):
    """Convert ``value`` to the field type ``hint`` or raise ScenarioError naming ``name``."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        hint = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{name} must be true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{name} must be an integer, got {value!r}")
    elif hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioError(f"{name} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ScenarioError(f"{name} must be finite, got {value!r}")
    elif hint is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{name} must be a string, got {value!r}")
    elif origin is tuple:
        if not isinstance(value, list | tuple) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in value):
            raise ScenarioError(f"{name} must be a list of numbers, got {value!r}")
        if args and args[-1] is not Ellipsis and len(value) != len(args):
            raise ScenarioError(f"{name} must have {len(args)} numbers, got {len(value)}")
        return tuple(float(v) for v in value)
    if "choices" in meta and value not in meta["choices"]:
        raise ScenarioError(f"{name} must be one of {', '.join(map(repr, meta['choices']))}, "
                            f"got {value!r}")
    if "gt" in meta and not value > meta["gt"]:
        raise ScenarioError(f"{name} must be > {meta['gt']}, got {value!r}")
    if "min" in meta and value < meta["min"]:
        raise ScenarioError(f"{name} must be ≥ {meta['min']}, got {value!r}")
    if "max" in meta and value > meta["max"]:
        raise ScenarioError(f"{name} must be ≤ {meta['max']}, got {value!r}")
    return value


@functools.cache
def _schema(cls) -> tuple[dict, dict]:
    """Type hints and fields by scenario key of a section class (computed once per class)."""
    return typing.get_type_hints(cls), {_key(f): f for f in dataclasses.fields(cls)}


def section_from_mapping(cls, mapping: dict, section: str, extra_meta: dict | None = None):
    """Build the frozen section ``cls`` from ``mapping``, validating every key.

    Parameters
    ----------
    cls : dataclass type
        The section's class.
    mapping : dict
        Keys as in the scenario file.
    section : str
        Section name, used in messages (``"controller"`` → ``controller.K_p``).
    extra_meta : dict, optional
        Per-field metadata that ``cls`` does not carry itself.

    Raises
    ------
    ScenarioError
        Naming the offending key.
    """
    if not isinstance(mapping, dict):
        raise ScenarioError(f"[{section}] must be a table of keys, got {mapping!r}")
    hints, fields = _schema(cls)
    kwargs = {}
    for key, value in mapping.items():
        if key not in fields:
            known = ", ".join(fields)
            raise ScenarioError(f"unknown key {section}.{key} (known keys: {known})")
        f = fields[key]
        meta = {**f.metadata, **(extra_meta or {}).get(f.name, {})}
        kwargs[f.name] = _check_value(f"{section}.{key}", hints[f.name], value, meta)
    try:
        return cls(**kwargs)
    except ScenarioError:
        raise
    except (ValueError, TypeError) as err:
        raise ScenarioError(f"[{section}] {err}") from None


def _kinded(registry: dict, mapping: dict, section: str, default: str):
    if not isinstance(mapping, dict):
        raise ScenarioError(f"[{section}] must be a table of keys, got {mapping!r}")
    body = dict(mapping)
    kind = body.pop("kind", default)
    if kind not in registry:
        raise ScenarioError(f"{section}.kind must be one of {', '.join(map(repr, registry))}, "
                            f"got {kind!r}")
    return section_from_mapping(registry[kind], body, section)


def scenario_from_dict(data: dict) -> Scenario:
    """Build and validate a :class:`Scenario` from nested plain data (a parsed TOML file)."""
    data = dict(data)
    name = data.pop("name", "scenario")
    if not isinstance(name, str):
        raise ScenarioError(f"name must be a string, got {name!r}")
    for key in data:
        if key not in _SECTIONS:
            raise ScenarioError(f"unknown section [{key}] (known: {', '.join(_SECTIONS)})")
    kwargs = {"name": name}
    for sec, cls in _FIXED.items():
        extra = _TRAJECTORY_LIMITS if sec == "trajectory" else None
        kwargs[sec] = section_from_mapping(cls, data.get(sec, {}), sec, extra)
    for sec, registry in (("controller", CONTROLLERS), ("observer", OBSERVERS)):
        kwargs[sec] = _kinded(registry, data.get(sec, {}), sec, _DEFAULT_KIND[sec])
    return Scenario(**kwargs)


def parse_override(text: str) -> tuple[str, str, object]:
    """Parse ``section.key=value`` (value in TOML syntax, or a bare word taken as a string)."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ScenarioError(f"--set expects section.key=value, got {text!r}")
    lhs, rhs = text.split("=", 1)
    section, key = lhs.strip().split(".", 1)
    try:
        value = tomllib.loads(f"v = {rhs.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = rhs.strip()
    return section, key, value


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """Return a copy of scenario data with ``section.key=value`` overrides applied."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    for text in overrides:
        section, key, value = parse_override(text)
        if section not in _SECTIONS:
            raise ScenarioError(f"--set {text!r}: unknown section [{section}] "
                                f"(known: {', '.join(_SECTIONS)})")
        out.setdefault(section, {})
        if key == "kind" and out[section].get("kind", _DEFAULT_KIND.get(section)) != value:
            out[section] = {}  # another kind: its own defaults, not the previous kind's keys
        out[section][key] = value
    return out


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Read a scenario file, apply ``--set`` style overrides and validate it.

    Raises
    ------
    ScenarioError
        If the file is missing, is not TOML, or any key is invalid.
    """
    return scenario_from_dict(load_scenario_data(path, overrides))


def load_scenario_data(path: str | Path, overrides: list[str] | None = None) -> dict:
    """The plain data of a scenario file with overrides applied (validated, returned unbuilt)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(f"scenario file {path} does not exist") from None
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"scenario file {path} is not valid TOML: {err}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ScenarioError(f"cannot read scenario file {path}: {err}") from None
    data.setdefault("name", path.stem)
    data = apply_overrides(data, overrides or [])
    scenario_from_dict(data)
    return data
