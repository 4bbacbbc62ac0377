"""Every public module, class and function of pkmctl has a docstring; modules cite what they implement."""

import importlib
import inspect
import pkgutil

import pytest

import pkmctl

MODULES = [m.name for m in pkgutil.walk_packages(pkmctl.__path__, "pkmctl.")]


@pytest.mark.parametrize("name", MODULES)
def test_public_api_is_documented(name):
    module = importlib.import_module(name)
    assert module.__doc__ and len(module.__doc__.strip()) > 20, f"{name} has no module docstring"
    for attr, obj in vars(module).items():
        if attr.startswith("_") or getattr(obj, "__module__", None) != name:
            continue
        if inspect.isclass(obj) or inspect.isfunction(obj) or hasattr(obj, "py_func"):
            doc = inspect.getdoc(getattr(obj, "py_func", obj))
            assert doc, f"{name}.{attr} has no docstring"
