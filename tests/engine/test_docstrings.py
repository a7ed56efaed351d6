"""Docstrings of the model modules name every parameter (python-control style)."""

import inspect

import pytest
from numpydoc.docscrape import FunctionDoc

from engine import calibration, dynamics, metrics, orifice, threshold

MODULES = (orifice, dynamics, metrics, threshold, calibration)


def _public_functions():
    for module in MODULES:
        for name in module.__all__:
            obj = getattr(module, name)
            if inspect.isfunction(obj):
                yield f"{module.__name__}.{name}", obj
            elif inspect.isclass(obj):
                for attr, member in vars(obj).items():
                    if attr.startswith("_"):
                        continue
                    func = getattr(member, "__func__", member)
                    if inspect.isfunction(func):
                        yield f"{module.__name__}.{name}.{attr}", func


@pytest.mark.parametrize(("name", "func"), list(_public_functions()))
def test_every_parameter_is_documented(name, func):
    assert func.__doc__, f"{name} has no docstring"
    doc = FunctionDoc(func)
    documented = set()
    for p in doc["Parameters"]:
        for part in p.name.split(","):
            documented.add(part.strip().lstrip("*"))
    for param in inspect.signature(func).parameters:
        if param in ("self", "cls"):
            continue
        assert param in documented, f"{name}: parameter {param!r} not documented"
    assert doc["Returns"] or doc["Yields"], f"{name}: no Returns section"
