"""The sweep grammar: grid axes, Monte Carlo laws, and the points they make.

* ``--grid section.key=v1,v2,...`` or ``--grid section.key=start:stop:count`` (Cartesian product
  of every grid);
* ``--sample section.key=uniform(a,b)`` or ``normal(m,s)`` with ``--n`` and ``--seed`` (the same
  ``n`` draws, from ``numpy.random.default_rng(seed)``, at every grid point).

Points are numbered; a point's number and the sweep's seed fix its run, so every run is
reproducible from its row. Every key is checked against the scenario schema before anything runs
(:func:`check_keys`): an unknown key, or one that the section's kind at some point does not have, is
refused up front.
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass, field

import numpy as np

from pkmctl.errors import ScenarioError

__all__ = ["MAX_AXIS", "SweepSpec", "check_keys", "parse_grid", "parse_sample", "split_top_level"]

MAX_AXIS = 1_000_000
"""Most values one grid axis may have."""

_RANGE = re.compile(r"[^:,]+:[^:,]+:[^:,]+")
_SAMPLE = re.compile(r"^\s*(uniform|normal)\(\s*([^,]+),\s*([^)]+)\)\s*$")


def parse_grid(text: str) -> tuple[str, list]:
    """``section.key=v1,v2,...`` or ``section.key=start:stop:count`` → ``(key, values)``.

    Parameters
    ----------
    text : str
        One ``--grid`` argument: a list of values (each parsed as a scenario value; brackets group a
        list) or ``count`` values evenly spaced from ``start`` to ``stop``, both included, in the key's
        unit.

    Raises
    ------
    ScenarioError
        If the text has no ``=``, no values, a malformed key or range.
    """
    from pkmctl.scenario import parse_value, split_key

    if "=" not in text:
        raise ScenarioError(f"--grid expects section.key=v1,v2,... or section.key=start:stop:count, "
                            f"got {text!r}")
    key, rhs = (s.strip() for s in text.split("=", 1))
    split_key(key)
    if _RANGE.fullmatch(rhs):
        a, b, n = rhs.split(":")
        try:
            start, stop, count = float(a), float(b), int(n)
        except ValueError:
            raise ScenarioError(f"--grid {text!r}: start, stop must be numbers, count an integer") from None
        if not (math.isfinite(start) and math.isfinite(stop)) or not 1 <= count <= MAX_AXIS:
            raise ScenarioError(f"--grid {text!r}: needs finite start and stop and 1 ≤ count ≤ {MAX_AXIS}")
        return key, np.linspace(start, stop, count).tolist()
    values = [parse_value(v) for v in split_top_level(rhs) if v.strip()]
    if not values:
        raise ScenarioError(f"--grid {text!r} has no values")
    return key, values


def split_top_level(text: str) -> list[str]:
    """``text`` split at the commas outside brackets: ``"[3,4],[5,6]"`` → ``["[3,4]", "[5,6]"]``.

    Parameters
    ----------
    text : str
        Comma-separated values, some of them bracketed lists.

    Raises
    ------
    ScenarioError
        If its brackets do not balance.
    """
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += (ch == "[") - (ch == "]")
        if depth < 0:
            break
        if ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    if depth != 0:
        raise ScenarioError(f"unbalanced brackets in {text!r}")
    return [*parts, text[start:]]


def parse_sample(text: str) -> tuple[str, str, float, float]:
    """``section.key=uniform(a,b)`` or ``normal(m,s)`` → ``(key, law, a, b)``.

    Parameters
    ----------
    text : str
        One ``--sample`` argument: a uniform law on ``[a, b)`` (``a < b``) or a normal law of mean
        ``m`` and standard deviation ``s > 0``, in the key's unit.

    Raises
    ------
    ScenarioError
        If the text is not of that form, or its arguments are not finite or out of range.
    """
    from pkmctl.scenario import split_key

    usage = f"--sample expects section.key=uniform(a,b) or normal(m,s), got {text!r}"
    if "=" not in text:
        raise ScenarioError(usage)
    key, rhs = (s.strip() for s in text.split("=", 1))
    m = _SAMPLE.match(rhs)
    if not m:
        raise ScenarioError(usage)
    split_key(key)
    try:
        a, b = float(m[2]), float(m[3])
    except ValueError:
        raise ScenarioError(f"--sample {text!r}: the law's arguments must be numbers") from None
    if not (math.isfinite(a) and math.isfinite(b)) or (m[1] == "uniform" and not a < b) or (
            m[1] == "normal" and not b > 0):
        raise ScenarioError(f"--sample {text!r}: needs finite arguments, a < b for uniform, s > 0 for normal")
    return key, m[1], a, b


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep.

    Parameters
    ----------
    grids : list of (key, values)
        Cartesian-product axes.
    samples : list of (key, law, a, b)
        Monte Carlo laws.
    n : int
        Monte Carlo draws (per grid point).
    seed : int
        Seed of the draws.

    Raises
    ------
    ScenarioError
        If a key is given twice or ``n < 1``.
    """

    grids: list = field(default_factory=list)
    samples: list = field(default_factory=list)
    n: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        keys = self.keys()
        twice = sorted({k for k in keys if keys.count(k) > 1})
        if twice:
            raise ScenarioError(f"{twice[0]} is swept more than once")
        if not isinstance(self.n, int) or self.n < 1:
            raise ScenarioError(f"--n must be an integer ≥ 1, got {self.n!r}")

    def keys(self) -> list[str]:
        """The swept keys, in column order."""
        return [k for k, _ in self.grids] + [s[0] for s in self.samples]

    @property
    def size(self) -> int:
        """Number of points, computed without making them."""
        grid = math.prod(len(v) for _, v in self.grids)
        return grid * (self.n if self.samples else 1)

    def points(self) -> list[dict]:
        """Every point, in id order."""
        grid = [dict(zip([k for k, _ in self.grids], combo, strict=True))
                for combo in itertools.product(*[v for _, v in self.grids])]
        if not self.samples:
            return grid
        rng = np.random.default_rng(self.seed)
        draws = [[float(rng.uniform(a, b) if law == "uniform" else rng.normal(a, b))
                  for _, law, a, b in self.samples] for _ in range(self.n)]
        keys = [s[0] for s in self.samples]
        return [{**g, **dict(zip(keys, d, strict=True))} for g in grid for d in draws]

    def to_json(self) -> dict:
        """Plain data, stored in the sweep's manifest."""
        return {"grids": [[k, list(v)] for k, v in self.grids],
                "samples": [list(s) for s in self.samples], "n": self.n, "seed": self.seed}


def check_keys(base: dict, spec: SweepSpec) -> list[str]:
    """Refuse swept keys the scenario does not have; return the notes of the kind changes.

    Every kind a kinded section takes in the sweep (its grid values, or the base's kind) is
    checked: a swept key must exist for each of them, and a sampled key must be numeric.

    Parameters
    ----------
    base : dict
        Base scenario data (gives each kinded section's kind where the sweep does not set it).
    spec : SweepSpec
        The sweep whose keys and grid values are checked.

    Returns
    -------
    list of str
        The notes of the kind changes the grid makes (each once, in order).

    Raises
    ------
    ScenarioError
        Naming the key and the kind that lacks it.
    """
    from pkmctl.scenario import numeric_kind, section_class, set_keys, split_key
    from pkmctl.schema import fields_by_key

    grid_values = dict(spec.grids)
    notes: list[str] = []
    for key in spec.keys():
        section, name = split_key(key)
        if name == "kind":
            continue
        kinds = grid_values.get(f"{section}.kind", [base.get(section, {}).get("kind")])
        for kind in kinds:
            body = {"kind": kind} if kind is not None else {}
            cls = section_class(section, body)
            if name not in fields_by_key(cls):
                of = f" of kind {cls.kind!r}" if hasattr(cls, "kind") else ""
                raise ScenarioError(f"swept key {key} is not a key of [{section}]{of} "
                                    f"(known keys: {', '.join(fields_by_key(cls)) or 'none'})")
            if key in [s[0] for s in spec.samples]:
                try:
                    kind_of_key = numeric_kind(key, {section: body})
                except ScenarioError:
                    raise ScenarioError(f"--sample {key}: only numeric keys can be sampled") from None
                if kind_of_key is int:
                    raise ScenarioError(f"--sample {key} is an integer key: a law draws real numbers; sweep "
                                        f"its values with --grid {key}=...")
    for key, values in spec.grids:
        if key.endswith(".kind"):
            for value in values:
                notes += set_keys(base, [(key, value)])[1]
        else:
            _check_numbers(key, values, base, grid_values)
    return list(dict.fromkeys(notes))


def _check_numbers(key: str, values: list, base: dict, grid_values: dict) -> None:
    """Refuse a grid value that is not a number for a numeric key, before any run (a point's range is
    checked with the point: an invalid one is a row with its error)."""
    from pkmctl.scenario import numeric_kind, split_key

    section = split_key(key)[0]
    for kind in grid_values.get(f"{section}.kind", [base.get(section, {}).get("kind")]):
        try:
            numeric_kind(key, {section: {"kind": kind} if kind is not None else {}})
        except ScenarioError:
            return  # not a numeric key: its values are the schema's to check, point by point
        bad = [v for v in values if isinstance(v, bool) or not isinstance(v, int | float)]
        if bad:
            raise ScenarioError(f"--grid {key}: {bad[0]!r} is not a number ({key} is numeric)")
