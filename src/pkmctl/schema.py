"""The scenario schema: one mechanism that validates every section, however it is built.

Every section of a scenario is a frozen dataclass whose fields are declared with :func:`param`,
carrying their unit and constraints (``min``, ``gt``, ``max``, ``lt``, ``choices``) and, when the
scenario key differs from the attribute name, the ``key`` (``lambda`` for ``lambda_``). Each section
calls :func:`validate` from its ``__post_init__``, so a section built from a TOML file, from
``--set``, a sweep point, ``dataclasses.replace`` or a constructor call is checked the same way and
a bad value raises :class:`~pkmctl.errors.ScenarioError` naming ``section.key``.

The meaning of each key is its entry in the section's numpydoc ``Parameters``; :func:`reference`
builds the key reference (``docs/scenario-reference.md``) from the fields and those entries, so the
documentation is generated from the schema itself.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import re
import types
import typing

from pkmctl.errors import ScenarioError

__all__ = [
    "Bound", "check_value", "derived", "descriptions", "field_type", "fields_by_key", "from_mapping",
    "key_of", "param", "reference_rows", "validate", "value_image"
]

_CONSTRAINTS = ("min", "gt", "max", "lt", "choices")


class Bound(float):
    """A bound of a key's range with the reason it is there: a float, which the key reference shows
    after the key's meaning (``pkmctl.ranges`` holds the shared ones).

    Parameters
    ----------
    value : float
        The bound, in the key's unit.
    reason : str
        Why a real robot stays on this side of it (one clause).
    """

    reason: str

    def __new__(cls, value: float, reason: str):
        bound = super().__new__(cls, value)
        bound.reason = reason
        return bound

    def __neg__(self) -> Bound:
        """The opposite bound, for the same reason (``min=-LENGTH, max=LENGTH``)."""
        return Bound(-float(self), self.reason)


def param(default=dataclasses.MISSING, *, unit: str = "", key: str | None = None, default_factory=None,
          **constraints) -> dataclasses.Field:
    """A section field with its unit and constraints.

    Parameters
    ----------
    default
        Default value.
    unit : str
        Unit of the value (``""`` for dimensionless or text).
    key : str, optional
        Scenario key when it is not the attribute name.
    default_factory : callable, optional
        Instead of ``default``, for mutable defaults.
    **constraints
        Any of ``min`` (≥), ``gt`` (>), ``max`` (≤), ``lt`` (<), ``choices`` (a tuple).
    """
    unknown = set(constraints) - set(_CONSTRAINTS)
    if unknown:
        raise TypeError(f"unknown constraint(s) {sorted(unknown)}")
    meta = {"unit": unit, **constraints}
    if key:
        meta["key"] = key
    if default_factory is not None:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def key_of(f: dataclasses.Field) -> str:
    """The scenario key of a field.

    Parameters
    ----------
    f : dataclasses.Field
        A field of a scenario section (its ``key`` metadata, else its name).
    """
    return f.metadata.get("key", f.name)


@functools.cache
def fields_by_key(cls) -> dict[str, dataclasses.Field]:
    """The fields of a section class by scenario key."""
    return {key_of(f): f for f in dataclasses.fields(cls)}


@functools.cache
def _hints(cls) -> dict:
    return typing.get_type_hints(cls)


def field_type(cls, f: dataclasses.Field):
    """The Python type of a section field (``float | None`` → ``float``; a list stays a tuple type).

    Parameters
    ----------
    cls : type
        The section class.
    f : dataclasses.Field
        One of its fields.
    """
    hint, _ = _unwrap_optional(_hints(cls)[f.name])
    return typing.get_origin(hint) or hint


def _unwrap_optional(hint):
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in args:
        return next(a for a in args if a is not type(None)), True
    return hint, False


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _number(name: str, value, integer: bool):
    if integer:
        if not isinstance(value, numbers.Integral) or isinstance(value, bool):
            raise ScenarioError(f"{name} must be an integer, got {value!r}")
        return int(value)
    if not _is_real(value):
        raise ScenarioError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ScenarioError(f"{name} must be finite, got {value!r}")
    return value


def _sequence(name: str, value, args) -> tuple:
    """A list of numbers (``tuple[float, ...]``) or of such lists (``tuple[tuple[float, ...], ...]``)."""
    nested = bool(args) and typing.get_origin(args[0]) is tuple
    what = "lists of numbers" if nested else "numbers"
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):  # an array built in Python
        value = value.tolist()
    if not isinstance(value, list | tuple):
        raise ScenarioError(f"{name} must be a list of {what}, got {value!r}")
    if args and args[-1] is not Ellipsis and len(value) != len(args):
        raise ScenarioError(f"{name} must have {len(args)} numbers, got {len(value)}")
    if nested:
        return tuple(_sequence(f"{name}[{i}]", v, typing.get_args(args[0])) for i, v in enumerate(value))
    return tuple(_number(f"{name}[{i}]", v, False) for i, v in enumerate(value))


def _each_number(name: str, value):
    """``(name[i]…, v)`` for every number of a (nested) list."""
    for i, v in enumerate(value):
        yield from (_each_number(f"{name}[{i}]", v) if isinstance(v, tuple) else ((f"{name}[{i}]", v),))


def _fmt(bound) -> str:
    return str(bound) if isinstance(bound, int) else f"{bound:g}"


def _bounds(name: str, value, meta: dict) -> None:
    if "choices" in meta and value not in meta["choices"]:
        raise ScenarioError(f"{name} must be one of {', '.join(map(repr, meta['choices']))}, got {value!r}")
    checks = (("gt", lambda v, b: v > b, ">"), ("min", lambda v, b: v >= b, "≥"),
              ("lt", lambda v, b: v < b, "<"), ("max", lambda v, b: v <= b, "≤"))
    for word, ok, symbol in checks:
        if word in meta and not ok(value, meta[word]):
            raise ScenarioError(f"{name} must be {symbol} {_fmt(meta[word])}, got {value!r}")


def check_value(name: str, hint, value, meta: dict):
    """``value`` converted to the field type ``hint`` and checked against ``meta``.

    Parameters
    ----------
    name : str
        The value's scenario name, ``section.key``, for the message.
    hint : type
        The field's type annotation (``bool``, ``str``, ``int``, ``float``, a tuple, optionally ``None``).
    value : object
        The value read from the scenario.
    meta : dict
        The field's metadata: any of ``min``, ``gt``, ``max``, ``lt``, ``choices``.

    Raises
    ------
    ScenarioError
        Naming ``name`` (``section.key``) and what is wrong.
    """
    hint, optional = _unwrap_optional(hint)
    if value is None:
        if optional:
            return None
        raise ScenarioError(f"{name} must be given")
    if hint is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{name} must be true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{name} must be a string, got {value!r}")
    elif hint in (int, float):
        value = _number(name, value, hint is int)
    elif typing.get_origin(hint) is tuple:
        value = _sequence(name, value, typing.get_args(hint))
        for label, v in _each_number(name, value):
            _bounds(label, v, {k: meta[k] for k in ("min", "gt", "max", "lt") if k in meta})
        return value
    _bounds(name, value, meta)
    return value


def validate(obj, section: str | None = None) -> None:
    """Check and normalise every field of the frozen section ``obj`` in place.

    Parameters
    ----------
    obj : dataclass instance
        A section; its class attribute ``section`` names it in messages unless ``section`` is given.
    section : str, optional
        Section name for the messages (``"controller"`` → ``controller.K_p``).

    Raises
    ------
    ScenarioError
        Naming the first offending key.
    """
    cls = type(obj)
    section = section or getattr(cls, "section", cls.__name__)
    for f, hint, kept in _field_plan(cls):
        raw = getattr(obj, f.name)
        object.__setattr__(obj, f.name, _checked(cls, f, hint, raw, section) if kept
                           else check_value(f"{section}.{key_of(f)}", hint, raw, f.metadata))


_CHECKED: dict = {}
"""``(class, field, value image) → checked value`` of the values :func:`validate` accepted: a value
is checked once per field (a sweep's points repeat every key but the ones they change; checking
them all again cost two thirds of building a point's scenario). :func:`check_value` is a function
of the field's hint, metadata and value alone; refusals are not kept."""
_CHECKED_MAX = 1 << 16


def _checked(cls, f, hint, raw, section: str):
    """:func:`check_value` of ``raw`` for field ``f``, remembered in :data:`_CHECKED`."""
    try:
        key = (cls, f.name, value_image(raw))
        hash(key)
    except TypeError:  # not hashable: checked every time
        return check_value(f"{section}.{key_of(f)}", hint, raw, f.metadata)
    if key not in _CHECKED:
        value = check_value(f"{section}.{key_of(f)}", hint, raw, f.metadata)
        if len(_CHECKED) >= _CHECKED_MAX:
            _CHECKED.clear()
        _CHECKED[key] = value
    return _CHECKED[key]


def value_image(value):
    """A hashable image of plain data that tells apart values Python calls equal (``1``, ``1.0``,
    ``True``; ``0.0`` and ``-0.0``, by a float's exact ``repr``): the key of every cache of checked
    or built values.

    Parameters
    ----------
    value : object
        Plain data: dicts, lists, tuples and scalars, nested.
    """
    if isinstance(value, dict):
        return ("dict", tuple((k, value_image(v)) for k, v in value.items()))
    if isinstance(value, list | tuple):
        return (type(value).__name__, tuple(value_image(v) for v in value))
    return (type(value).__name__, repr(value) if isinstance(value, float) else value)


@functools.cache
def _field_plan(cls) -> tuple:
    """``(field, hint, kept)`` of each field of ``cls``: ``kept`` when :func:`check_value` returns a
    new immutable value for its type (a bool, str, int, float or tuple, optional or not), the only
    values :data:`_CHECKED` keeps (never a caller's mutable object: a plugin's field of another type is
    checked every time)."""
    hints = _hints(cls)
    return tuple((f, hints[f.name], _converted(hints[f.name])) for f in dataclasses.fields(cls))


def _converted(hint) -> bool:
    hint, _ = _unwrap_optional(hint)
    return hint in (bool, str, int, float) or typing.get_origin(hint) is tuple


def derived(section, name: str, build):
    """``build()``, kept on the frozen ``section`` under ``name`` and returned from there afterwards: a
    value derived from a section's keys alone (which never change) is built once per section object,
    and a sweep's points share their unchanged sections. What ``build`` returns is shared: it must be
    immutable, or copied by the caller before any change.

    Parameters
    ----------
    section : object
        A frozen section (a dataclass instance) that holds the value.
    name : str
        The attribute it is kept under.
    build : callable
        Builds the value, with no argument.
    """
    value = section.__dict__.get(name)
    if value is None:
        value = build()
        object.__setattr__(section, name, value)
    return value


def from_mapping(cls, mapping: dict, section: str):
    """Build the section ``cls`` from a mapping of scenario keys, refusing unknown keys.

    Parameters
    ----------
    cls : type
        The section's dataclass.
    mapping : dict
        The section's keys and values, as read from the scenario.
    section : str
        The section's name, for messages.

    Raises
    ------
    ScenarioError
        For a mapping that is not a table, an unknown key (listing the known ones), or a bad value.
    """
    if not isinstance(mapping, dict):
        raise ScenarioError(f"[{section}] must be a table of keys, got {mapping!r}")
    fields = fields_by_key(cls)
    kwargs = {}
    for key, value in mapping.items():
        if key not in fields:
            kind = f" of kind {cls.kind!r}" if hasattr(cls, "kind") else ""
            known = ", ".join(fields) or "none"
            raise ScenarioError(f"unknown key {section}.{key}{kind} (known keys: {known})")
        kwargs[fields[key].name] = value
    try:
        return cls(**kwargs)
    except ScenarioError:
        raise
    except (ValueError, TypeError) as err:
        raise ScenarioError(f"[{section}] {err}") from None


# -- the generated key reference -----------------------------------------------------------------

_ENTRY = re.compile(r"^    (\S[^:]*?)\s*:\s*(.*)$")


@functools.cache
def descriptions(cls) -> dict[str, str]:
    """Each field's meaning, from the numpydoc ``Parameters`` section of ``cls``'s docstring."""
    doc = (cls.__doc__ or "").splitlines()
    out, names, body, inside = {}, [], [], False
    for line in doc + ["    Xend : end"]:
        if line.strip() == "Parameters":
            inside = True
            continue
        if not inside or set(line.strip()) == {"-"}:
            continue
        if line.strip() and not line.startswith("    "):
            break
        m = _ENTRY.match(line)
        if m:
            for name in names:
                out[name] = " ".join(body).strip()
            names, body = [n.strip() for n in m[1].split(",")], []
        elif line.strip() and names:
            body.append(line.strip())
        elif not line.strip() and names and body:
            for name in names:
                out[name] = " ".join(body).strip()
            names, body = [], []
    return out


def _range_text(meta: dict) -> str:
    parts = [f"{symbol} {_fmt(meta[word])}" for word, symbol in (("gt", ">"), ("min", "≥"), ("lt", "<"),
                                                                  ("max", "≤")) if word in meta]
    if "choices" in meta:
        parts.append(" \\| ".join(f"`{c}`" for c in meta["choices"]))
    return ", ".join(parts)


def _default_text(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return ""
    if value is None:
        return "derived"
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, tuple):
        return "`" + _list_text(value) + "`"
    return f"`{value:g}`" if isinstance(value, float) else f"`{value}`"


def _list_text(value: tuple) -> str:
    return "[" + ", ".join(_list_text(v) if isinstance(v, tuple) else f"{v:g}" for v in value) + "]"


def _reasons(meta: dict) -> str:
    """The reasons of the bounds of a key that carry one (``" Range: …"``), or ``""``."""
    reasons = [f"{symbol} {_fmt(meta[word])}: {meta[word].reason}"
               for word, symbol in (("gt", ">"), ("min", "≥"), ("lt", "<"), ("max", "≤"))
               if isinstance(meta.get(word), Bound)]
    return f" Range: {'; '.join(reasons)}." if reasons else ""


def reference_rows(cls) -> list[list[str]]:
    """One row per key of ``cls``: key, unit, default, range or choices, meaning (with the reasons of
    its bounds)."""
    doc = descriptions(cls)
    return [[f"`{key_of(f)}`", f.metadata.get("unit", ""), _default_text(f), _range_text(f.metadata),
             doc.get(f.name, doc.get(key_of(f), "")) + _reasons(f.metadata)]
            for f in dataclasses.fields(cls)]
