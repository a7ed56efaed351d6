"""The engine's public docstrings follow numpydoc (python-control's docstrings_test).

Every name in each engine module's ``__all__`` is checked, one test per object, so a
failure names the object. Modules are discovered with :mod:`pkgutil`, so a new module
is covered without editing this file.

What is enforced
----------------
``numpydoc.validate`` runs on every function, class, public method and property, and
every code it knows is enforced except these:

- ``PR09`` / ``RT05`` (description should finish with "."): our descriptions end with
  the unit in brackets, pvlib style (``Nozzle-flapper clearance. [m]``), so they end
  in "]" by rule (style.md 5.3).
- ``ES01`` (extended summary), ``SA01`` (See Also), ``EX01`` (Examples): optional in
  our template (style.md 5.4); a one-line accessor needs none of them.

So the summary fits one line (SS06), starts with a capital (SS02) and ends with a
period (SS03); a function's summary uses the imperative (SS05); ``Parameters`` names
exactly the signature's parameters in order (PR01-PR03; ``a, b : float`` counts for
both, ``*args`` / ``**kwargs`` are documented with their stars), each with a type
(PR04) and a description (PR07); a function that returns something has ``Returns``
(RT01) with a description (RT03).

Two rules adapt numpydoc to our conventions, and are checked here instead:

- Frozen dataclasses document their fields under ``Attributes`` (style.md 5.3 rule
  5), not ``Parameters``, so numpydoc's PR01-PR03 (which compare ``Parameters`` with
  the generated ``__init__``) are replaced by: every field is under ``Attributes``,
  each with a type and a description, no name there is stale (neither a field nor a
  property), and there is no ``Parameters`` section.
- A property or constant is a quantity, so its summary may end with its unit after
  the period (``Nozzle diameter. Derived. [m]``): SS03 becomes "ends with a period,
  optionally followed by ``[unit]``". Constants have no runtime docstring; their
  attribute docstring (the string literal after the assignment) is read from the
  source and must exist and pass the same summary rules.

Independently of numpydoc's source heuristics, a function whose return annotation is
not ``None`` must have ``Returns`` (or ``Yields``).

Objects in :data:`KNOWN_GAPS` are expected to fail; the test fails as soon as one of
them passes, so the set cannot go stale.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import pkgutil
import re
from collections.abc import Callable, Iterator
from functools import cache
from types import ModuleType
from typing import Any

import pytest
from numpydoc.docscrape import NumpyDocString
from numpydoc.validate import ERROR_MSGS, validate

import engine

IGNORED = {
    "PR09": "descriptions end with the unit in brackets, '... [m]'",
    "RT05": "return descriptions end with the unit in brackets, '... [m]'",
    "ES01": "extended summary is optional",
    "SA01": "See Also is optional",
    "EX01": "Examples is optional",
}
ENFORCED = frozenset(ERROR_MSGS) - frozenset(IGNORED)

# numpydoc compares a class's ``Parameters`` with its ``__init__``; a dataclass's
# fields are documented under ``Attributes`` and checked by _dataclass_problems.
DATACLASS_REPLACED = frozenset({"PR01", "PR02", "PR03"})
# A quantity's summary may end with its unit: checked by _summary_problems.
QUANTITY_REPLACED = frozenset({"SS03"})

# Modules the brief names; discovery must find at least these.
EXPECTED_MODULES = frozenset(
    {
        "calibration",
        "commands",
        "contact",
        "contamination",
        "dynamics",
        "erosion",
        "exceptions",
        "fleet",
        "forecast",
        "history",
        "integrators",
        "jacobian",
        "life",
        "metrics",
        "model",
        "orifice",
        "parameters",
        "quasi_static",
        "threshold",
        "uncertainty",
        "units",
    }
)

# Objects whose docstrings are known not to pass yet, by qualified name. Keep this
# set empty when possible: an entry that starts passing makes the test fail, so it
# must then be removed.
KNOWN_GAPS: frozenset[str] = frozenset()

UNIT_SUFFIX = re.compile(r"\s*\[[^\[\]]+\]$")


def _modules() -> list[ModuleType]:
    return [
        importlib.import_module(f"{engine.__name__}.{info.name}")
        for info in pkgutil.iter_modules(engine.__path__)
    ]


@dataclasses.dataclass(frozen=True)
class Entry:
    """One public object to check."""

    qualname: str
    kind: str  # function, class, dataclass, method, property, constant
    obj: Any
    module: ModuleType


def _is_routine(obj: Any) -> bool:
    return inspect.isroutine(inspect.unwrap(obj))


def _entries() -> Iterator[Entry]:
    for module in _modules():
        for name in getattr(module, "__all__", ()):
            obj = getattr(module, name)
            qualname = f"{module.__name__}.{name}"
            if inspect.isclass(obj):
                is_dc = dataclasses.is_dataclass(obj)
                yield Entry(qualname, "dataclass" if is_dc else "class", obj, module)
                for attr, member in vars(obj).items():
                    if attr.startswith("_"):
                        continue
                    if isinstance(member, property):
                        kind = "property"
                    elif isinstance(member, classmethod | staticmethod) or (
                        inspect.isfunction(member)
                    ):
                        kind = "method"
                    else:
                        continue  # a field default or a class constant
                    yield Entry(f"{qualname}.{attr}", kind, member, module)
            elif _is_routine(obj):
                yield Entry(qualname, "function", obj, module)
            else:
                yield Entry(qualname, "constant", obj, module)


ENTRIES = list(_entries())


@cache
def _attribute_docstrings(module: ModuleType) -> dict[str, str]:
    """Map each module-level name to the string literal that follows its assignment."""
    tree = ast.parse(inspect.getsource(module))
    docs: dict[str, str] = {}
    for node, after in zip(tree.body, tree.body[1:], strict=False):
        if isinstance(node, ast.Assign) and len(node.targets) == 1:
            target = node.targets[0]
        elif isinstance(node, ast.AnnAssign):
            target = node.target
        else:
            continue
        if (
            isinstance(target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs[target.id] = inspect.cleandoc(after.value.value)
    return docs


def _summary_problems(doc: str) -> list[str]:
    """Summary rules for a quantity: one line, capital, period then optional unit."""
    parsed = NumpyDocString(doc)
    summary = parsed["Summary"]
    if not summary or not summary[0].strip():
        return ["SS01 no summary"]
    problems = []
    if len(summary) > 1:
        problems.append(f"SS06 summary spans {len(summary)} lines: {summary!r}")
    text = " ".join(line.strip() for line in summary)
    if not text[0].isupper() and not text[0].isdigit():
        problems.append(f"SS02 summary does not start with a capital: {text!r}")
    if not UNIT_SUFFIX.sub("", text).endswith("."):
        problems.append(
            f"SS03 summary does not end with a period (then an optional [unit]): "
            f"{text!r}"
        )
    return problems


def _described(entries: list[Any]) -> list[str]:
    """Problems of Parameters-like entries: each needs a type and a description."""
    problems = []
    for entry in entries:
        if not entry.type.strip():
            problems.append(f"{entry.name!r} has no type")
        if not "".join(entry.desc).strip():
            problems.append(f"{entry.name!r} has no description")
    return problems


def _names(entries: list[Any]) -> list[str]:
    return [part.strip() for entry in entries for part in entry.name.split(",")]


def _dataclass_problems(cls: type) -> list[str]:
    parsed = NumpyDocString(inspect.getdoc(cls) or "")
    problems = []
    if parsed["Parameters"]:
        problems.append("fields belong under Attributes, not Parameters")
    documented = _names(parsed["Attributes"])
    fields = [field.name for field in dataclasses.fields(cls)]
    properties = [a for a, v in vars(cls).items() if isinstance(v, property)]
    if missing := [name for name in fields if name not in documented]:
        problems.append(f"fields not under Attributes: {missing}")
    if stale := [name for name in documented if name not in fields + properties]:
        problems.append(f"Attributes names that are not fields: {stale}")
    if duplicated := sorted({n for n in documented if documented.count(n) > 1}):
        problems.append(f"Attributes listed twice: {duplicated}")
    problems += [f"Attributes: {p}" for p in _described(parsed["Attributes"])]
    return problems


def _returns_problems(func: Callable[..., Any]) -> list[str]:
    annotation = inspect.signature(func).return_annotation
    if annotation is inspect.Signature.empty:
        return ["no return annotation"]
    if annotation in (None, "None", "NoReturn", "Never"):
        return []
    parsed = NumpyDocString(inspect.getdoc(func) or "")
    if parsed["Returns"] or parsed["Yields"]:
        return []
    return [f"returns {annotation} but has no Returns section"]


def _problems(entry: Entry) -> list[str]:
    if entry.kind == "constant":
        name = entry.qualname.rsplit(".", 1)[1]
        doc = _attribute_docstrings(entry.module).get(name)
        if doc is None:
            return ["GL08 no attribute docstring after the assignment"]
        return _summary_problems(doc)

    ignored: frozenset[str] = frozenset()
    problems: list[str] = []
    if entry.kind == "dataclass":
        ignored = DATACLASS_REPLACED
        problems += _dataclass_problems(entry.obj)
    elif entry.kind == "property":
        ignored = QUANTITY_REPLACED
        problems += _summary_problems(inspect.getdoc(entry.obj) or "")
    elif entry.kind in ("function", "method"):
        func = getattr(entry.obj, "__func__", entry.obj)
        problems += _returns_problems(func)

    result = validate(entry.qualname)
    problems += [
        f"{code} {message}"
        for code, message in result["errors"]
        if code in ENFORCED and code not in ignored
    ]
    return problems


def test_modules_are_discovered() -> None:
    names = {module.__name__.rsplit(".", 1)[1] for module in _modules()}
    assert names >= EXPECTED_MODULES


@pytest.mark.parametrize("module", _modules(), ids=lambda m: m.__name__)
def test_module_declares_all(module: ModuleType) -> None:
    exported = getattr(module, "__all__", None)
    assert exported is not None, f"{module.__name__} has no __all__"
    assert len(set(exported)) == len(exported), "duplicate names in __all__"
    assert not [name for name in exported if not hasattr(module, name)]
    # Every public class and function defined here is exported.
    defined = [
        name
        for name, obj in vars(module).items()
        if not name.startswith("_")
        and (inspect.isclass(obj) or inspect.isfunction(obj))
        and obj.__module__ == module.__name__
    ]
    assert not [name for name in defined if name not in exported]


def test_package_exports_come_from_the_modules() -> None:
    exported = {name for module in _modules() for name in module.__all__}
    assert not [name for name in engine.__all__ if name not in exported]


def test_known_gaps_name_real_objects() -> None:
    assert KNOWN_GAPS <= {entry.qualname for entry in ENTRIES}


@pytest.mark.parametrize("entry", ENTRIES, ids=lambda e: e.qualname)
def test_docstring(entry: Entry) -> None:
    problems = _problems(entry)
    if entry.qualname in KNOWN_GAPS:
        assert problems, f"{entry.qualname} now passes: remove it from KNOWN_GAPS"
    else:
        assert not problems, "\n".join([entry.qualname, *problems])


# The checker itself: numpydoc must accept grouped names and starred parameters,
# and reject a missing or unknown one (guards against a numpydoc upgrade).
def _documented_ok(
    a: float, b: float, *args: float, c: int = 0, **kwargs: int
) -> float:
    """Add numbers.

    Parameters
    ----------
    a, b : float
        Two numbers. [m]
    *args : float
        More numbers. [m]
    c : int, optional
        An offset. [1]
    **kwargs : int
        Ignored.

    Returns
    -------
    float
        The sum. [m]
    """
    return a + b + sum(args) + c


def _documented_wrong(a: float, b: float) -> float:
    """Add numbers.

    Parameters
    ----------
    a : float
        A number. [m]
    d : float
        Stale. [m]
    """
    return a + b


def _codes(func: Callable[..., Any]) -> set[str]:
    return {code for code, _ in validate(f"{__name__}.{func.__name__}")["errors"]}


def test_checker_accepts_grouped_and_starred_parameters() -> None:
    assert not (_codes(_documented_ok) & ENFORCED)
    assert not _returns_problems(_documented_ok)


def test_checker_rejects_missing_and_unknown_parameters() -> None:
    assert {"PR01", "PR02", "RT01"} <= _codes(_documented_wrong) & ENFORCED
    assert _returns_problems(_documented_wrong)
