"""Numpydoc: every public callable (function, method, compiled kernel) of pkmctl has a
summary and a Parameters section naming each of its parameters, in the manner of python-control's
``docstrings_test.py``. Checked on the source, so compiled kernels count as written."""

import ast
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "pkmctl"



_SECTION = re.compile(r"^(Parameters|Returns|Yields|Raises|Warns|Attributes|Notes|Examples|See Also|"
                      r"Other Parameters|References|Methods)\n-{3,}\n", re.M)
_EXEMPT = {"self", "cls"}


def _parameters_section(doc: str) -> str | None:
    """The text of the docstring's Parameters section, or None."""
    starts = [(m.group(1), m.start(), m.end()) for m in _SECTION.finditer(doc)]
    for i, (name, _, end) in enumerate(starts):
        if name == "Parameters":
            return doc[end:starts[i + 1][1] if i + 1 < len(starts) else len(doc)]
    return None


def _documented_names(section: str) -> set[str]:
    """The names a Parameters section describes (``a, b : float`` names two; ``*args`` and
    ``**kwargs`` are named with or without their stars)."""
    names = set()
    for line in section.splitlines():
        if line and not line[0].isspace():
            head = line.split(" : ")[0] if " : " in line else line
            names |= {n.strip().lstrip("*") for n in head.split(",") if n.strip()}
    return names


def _callables(tree: ast.Module):
    """Public top-level functions and public methods of public classes, with their qualified names."""
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and not node.name.startswith("_"):
            yield node.name, node
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            for item in node.body:
                if isinstance(item, ast.FunctionDef) and not item.name.startswith("_"):
                    yield f"{node.name}.{item.name}", item


def _has_help(annotation) -> bool:
    """An ``Annotated[..., typer.Option(help=...)]`` (or Argument) parameter: a command's option,
    documented once, in the help its ``--help`` shows."""
    return annotation is not None and any(
        isinstance(node, ast.Call) and getattr(node.func, "attr", None) in ("Option", "Argument")
        and any(k.arg == "help" for k in node.keywords) for node in ast.walk(annotation))


def _arguments(fn: ast.FunctionDef) -> list[str]:
    a = fn.args
    names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs if not _has_help(x.annotation)]
    names += [x.arg for x in (a.vararg, a.kwarg) if x is not None]
    decorators = {getattr(d, "id", getattr(d, "attr", None)) for d in fn.decorator_list}
    if "property" in decorators or "setter" in decorators:
        return []
    return [n for n in names if n not in _EXEMPT]


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        if "__pycache__" not in rel.parts:
            yield ".".join(rel.with_suffix("").parts), path


MODULES = dict(_modules())


def problems(tree: ast.Module) -> list[str]:
    """What the rule finds wrong in one module: callables without a summary, without a Parameters
    section, or whose section leaves a parameter out.

    Parameters
    ----------
    tree : ast.Module
        The module's parsed source.
    """
    out = []
    for qual, fn in _callables(tree):
        doc = ast.get_docstring(fn) or ""
        if not doc.strip():
            out.append(f"{qual}: no docstring")
            continue
        args = _arguments(fn)
        if not args:
            continue
        section = _parameters_section(doc)
        if section is None:
            out.append(f"{qual}: no Parameters section")
            continue
        missing = [a for a in args if a not in _documented_names(section)]
        if missing:
            out.append(f"{qual}: Parameters leaves out {', '.join(missing)}")
    return out


@pytest.mark.parametrize("name", sorted(MODULES))
def test_every_public_callable_documents_its_parameters(name):
    found = problems(ast.parse(MODULES[name].read_text(encoding="utf-8")))
    assert not found, f"{name}: " + "; ".join(found)


def _function(params: str) -> ast.Module:
    return ast.parse('def f(a, b):\n    """Sum.\n\n    Parameters\n    ----------\n' + params + '    """\n')


def test_a_command_option_is_documented_by_its_help():
    tree = ast.parse('def run(out: Annotated[str, typer.Option(help="Folder.")]):\n    """Run."""\n')
    assert problems(tree) == []


def test_the_rule_finds_a_parameter_left_out():
    assert problems(_function("    a : float\n        One.\n")) == ["f: Parameters leaves out b"]
    assert problems(_function("    a, b : float\n        Two.\n")) == []
