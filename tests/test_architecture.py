"""The house's rules, measured on the code: every module has a layer, no import runs from a lower layer
to a higher one, no modules import each other in a circle, and a few rules between neighbours. Imports
inside functions count: they are real dependencies. Importing pkmctl changes no global state, and a
simulation loads no library only other commands need."""

import ast
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "pkmctl"

LAYERS = [
    ("base: errors, schema, ranges, compilation, the kernels' bundles, the clock, LTI systems, files, "
     "signals, columns, contexts",
     ("errors", "compile_cache", "compiler", "kernels", "bundles", "schema", "ranges", "signals", "output",
      "plotting", "clock", "lti", "columns", "context")),
    ("robots: geometry, kinematics, dynamics, mechanism", ("robots.*",)),
    ("trajectories", ("trajectory.*",)),
    ("plants: the simulated robot", ("plant.*",)),
    ("components: observers and controllers", ("observers.*", "control.*")),
    ("analysis and vibration stages", ("analysis.*", "vibration.*")),
    ("supervisor, the period, plug-ins", ("supervisor", "period", "registry")),
    ("scenario and the paper's metrics, figures, animation",
     ("sections", "scenario", "metrics", "figures", "animate")),
    ("log formats: MCAP, CDR, run files", ("telemetry.*",)),
    ("the run", ("run",)),
    ("the compiled closed loop", ("closed_loop", "loop")),
    ("identification", ("identify.*",)),
    ("hardware: the interface, CiA 402 drives, transports", ("hardware.*",)),
    ("simulated hardware: local, MuJoCo and process robots",
     ("hardware.local", "hardware.mujoco", "hardware.robot_sim", "hardware.sim_robot", "hardware.sim_ports",
      "hardware.packet_faults", "hardware.ethercat_slave.*")),
    ("services: the runtime, simulation, sweeps, tuning, benchmarks",
     ("runtime.*", "simulation", "sweep.*", "objectives", "tune", "bench.*", "calibrate.*")),
    ("experiments: the paper's reproduction", ("experiments.*",)),
    ("commands, the command line, the package's face", ("commands.*", "cli", "")),
    ("the entry point", ("entry", "__main__")),
]
"""Layers, lowest first: a module imports its own layer and those below. A pattern ``pkg.*`` covers a
package; an exact name wins over a package's pattern; ``""`` is ``pkmctl/__init__.py``."""

HARDWARE_CORE = ("errors", "clock", "signals", "hardware.*")
"""What a hardware backend (not the simulated hardware) may import: it must run where no simulation does."""


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _target(name: str) -> str | None:
    parts = name.split(".")
    for i in range(len(parts), -1, -1):
        if ".".join(parts[:i]) in MODULES:
            return ".".join(parts[:i])
    return None


def _edges() -> list[tuple[str, str, str]]:
    """(importer, imported, ``file:line``), every import of a pkmctl module at any depth, with the
    packages whose ``__init__`` Python runs on the way."""
    edges = []
    for name, path in MODULES.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".") if package else []
                    up = up[:len(up) - node.level + 1]
                    base = ".".join(["pkmctl", *up, *([node.module] if node.module else [])])
                targets = [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            for full in targets:
                if not full.startswith("pkmctl"):
                    continue
                target = _target(full.removeprefix("pkmctl").lstrip("."))
                where = f"{path.relative_to(PACKAGE.parent)}:{node.lineno}"
                parts = (target or "").split(".")
                for i in range(1, len(parts) + 1):  # packages run on the way, then the module
                    hop = ".".join(parts[:i])
                    if hop in MODULES and hop != name and not name.startswith(hop + ".") and hop:
                        edges.append((name, hop, where))
    return edges


EDGES = _edges()


def _matches(module: str, pattern: str) -> bool:
    if pattern.endswith(".*"):
        return module == pattern[:-2] or module.startswith(pattern[:-1])
    return module == pattern


def layer(module: str) -> int | None:
    """The layer of ``module`` (its most specific pattern), None if it has none."""
    best = None
    for number, (_, patterns) in enumerate(LAYERS):
        for p in patterns:
            if _matches(module, p):
                rank = (not p.endswith(".*"), len(p))
                if best is None or rank > best[0]:
                    best = (rank, number)
    return None if best is None else best[1]


def test_every_module_has_a_layer():
    missing = [m or "pkmctl" for m in MODULES if layer(m) is None]
    assert not missing, f"modules with no layer (place them in LAYERS): {', '.join(missing)}"


def test_no_import_runs_up_a_layer():
    up = sorted({f"{where}: {a} (layer {layer(a)}) imports {b} (layer {layer(b)}: {LAYERS[layer(b)][0]})"
                 for a, b, where in EDGES if layer(a) is not None and layer(b) is not None
                 and layer(b) > layer(a)})
    assert not up, f"{len(up)} imports up a layer:\n" + "\n".join(up)


def _cycles(edges) -> list[list[str]]:
    graph = defaultdict(set)
    for a, b, _ in edges:
        graph[a].add(b)
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while (w := stack.pop()) != v:
                on.discard(w)
                comp.append(w)
            on.discard(v)
            out.append(sorted([v, *comp]))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(MODULES):
        if v not in index:
            visit(v)
    return [c for c in out if len(c) > 1]


def test_no_modules_import_each_other_in_a_circle():
    cycles = _cycles(EDGES)
    where = {(a, b): w for a, b, w in EDGES}
    lines = [" → ".join(c) + "\n    " + "; ".join(f"{a} → {b} at {w}" for (a, b), w in where.items()
                                                  if a in c and b in c) for c in cycles]
    assert not cycles, "import circles:\n" + "\n".join(lines)


def test_a_circle_is_found_where_there_is_one():
    edges = [("a", "b", "a:1"), ("b", "c", "b:1"), ("c", "a", "c:1"), ("c", "d", "c:2")]
    global MODULES
    saved, MODULES = MODULES, {"a": None, "b": None, "c": None, "d": None}
    try:
        assert _cycles(edges) == [["a", "b", "c"]]
    finally:
        MODULES = saved


@pytest.mark.parametrize(("importer", "imported"), [
    ("observers.*", "control.*"),  # observers are below controllers: a controller reads an estimate
    ("metrics", "run"),  # the run calls the metrics
    ("animate", "run"),  # the run calls its animation
])
def test_neighbours_keep_their_direction(importer, imported):
    bad = [f"{w}: {a} imports {b}" for a, b, w in EDGES if _matches(a, importer) and _matches(b, imported)]
    assert not bad, "\n".join(bad)


def test_a_hardware_backend_imports_only_base_modules_the_clock_and_hardware():
    simulated = LAYERS[layer("hardware.local")][1]
    bad = [f"{w}: {a} imports {b}" for a, b, w in EDGES
           if _matches(a, "hardware.*") and not any(_matches(a, p) for p in simulated)
           and not any(_matches(b, p) for p in HARDWARE_CORE)]
    assert not bad, "\n".join(bad)


def test_the_core_never_imports_the_experiments():
    bad = [f"{w}: {a} imports {b}" for a, b, w in EDGES
           if _matches(b, "experiments.*") and not any(_matches(a, p) for p in ("experiments.*", "commands.*",
                                                                                 "cli", ""))]
    assert not bad, "\n".join(bad)


def test_importing_pkmctl_changes_neither_the_matplotlib_backend_nor_numbas_threads():
    code = ("import matplotlib, numba; b, t = matplotlib.get_backend(), numba.get_num_threads(); "
            "import pkmctl, pkmctl.loop, pkmctl.sweep, pkmctl.tune, pkmctl.run, pkmctl.runtime, pkmctl.cli; "
            "print(b == matplotlib.get_backend(), t == numba.get_num_threads())")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={"PATH": "/usr/bin:/bin", "MPLBACKEND": ""})
    assert res.stdout.split() == ["True", "True"], res.stderr


HEAVY = ("matplotlib", "scipy.signal", "pandas", "distributed", "mujoco")
"""Libraries only some commands need: each costs a few tenths of a second to import."""


def test_a_simulation_imports_no_library_only_other_commands_need():
    """Every ``pkmctl`` process (a run, a sweep's worker, the simulated robot) starts by building a
    scenario and its loop: that must not import plotting, signal design, tables or clusters, nor
    start Numba's thread pool (only a batch of runs uses it)."""
    code = ("import sys; from pkmctl.scenario import load_scenario; from pkmctl.loop import simulate; "
            "import pkmctl.cli, pkmctl.hardware.robot_sim, pkmctl.runtime; "
            "simulate(load_scenario('table4_dm')); from numba.np.ufunc import parallel; "
            f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules)); print(parallel._is_initialized)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    imported, pool = res.stdout.splitlines()
    assert imported == "", f"imported {imported}"
    assert pool == "False", "Numba's thread pool was started"


def _defined_names(tree: ast.Module) -> set[str]:
    """The names a module defines at its top level (functions, classes, constants)."""
    names = set()
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            for target in node.targets:
                names |= {e.id for e in (target.elts if isinstance(target, ast.Tuple) else [target])
                          if isinstance(e, ast.Name)}
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return names


def _declared_all(tree: ast.Module) -> list[str] | None:
    """The module's ``__all__`` (``[]`` when computed, not written out; None when absent)."""
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__"
                                                for t in node.targets):
            try:
                return list(ast.literal_eval(node.value))
            except ValueError:
                return []
    return None


def test_every_module_with_a_public_api_declares_it_in_all():
    """``__all__`` in each module that defines public names, and each of its names bound there."""
    missing, unbound = [], []
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        declared, defined = _declared_all(tree), _defined_names(tree)
        if declared is None:
            if any(not n.startswith("_") for n in defined - {"__all__"}):
                missing.append(name)
            continue
        imported = {(a.asname or a.name).split(".")[0] for node in tree.body
                    if isinstance(node, ast.Import | ast.ImportFrom) for a in node.names}
        unbound += [f"{name}.{n}" for n in declared if n not in defined | imported]
    assert not missing, f"modules without __all__: {missing}"
    assert not unbound, f"__all__ names nothing of that name: {unbound}"


MAX_MODULE_LINES = 800
"""A module longer than this mixes concepts: split it (the generated robot dispatch excepted)."""


def test_no_module_is_longer_than_the_limit_except_a_generated_one():
    marker = "Generated by :mod:`pkmctl.robots.codegen`"
    long = {}
    for name, path in MODULES.items():
        text = path.read_text(encoding="utf-8")
        if (n := len(text.splitlines())) > MAX_MODULE_LINES and marker not in text[:2000]:
            long[name] = n
    assert not long, f"modules over {MAX_MODULE_LINES} lines: {long}"
