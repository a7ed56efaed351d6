"""The lock files agree with pyproject.toml's ranges and with each other.

``requirements/lock-test.txt`` (dependencies and the test extra) and
``requirements/lock.txt`` (dependencies alone) are what every install reads; a
dependency added or narrowed in pyproject.toml without re-locking fails here:
run ``bash scripts/lock``.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[1]
RELOCK = "pyproject.toml changed without re-locking: run `bash scripts/lock`"


def _name(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _pins(path: Path) -> dict[str, str]:
    """Package -> pinned version, of the lines whose markers hold here."""
    pins: dict[str, str] = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        text = line.split("#", 1)[0].strip()
        if not text or text.startswith("-"):
            continue
        req = Requirement(text)
        if req.marker is not None and not req.marker.evaluate():
            continue
        (spec,) = req.specifier
        assert spec.operator == "==", f"{path.name}: {text} is not pinned"
        pins[_name(req.name)] = spec.version
    return pins


def _project() -> dict[str, list[str]]:
    data = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    project = data["project"]
    return {
        "dependencies": project["dependencies"],
        "test": project["optional-dependencies"]["test"],
    }


@pytest.mark.parametrize(
    ("lock", "groups"),
    [("lock.txt", ("dependencies",)), ("lock-test.txt", ("dependencies", "test"))],
)
def test_every_requirement_is_pinned_within_its_range(
    lock: str, groups: tuple[str, ...]
) -> None:
    pins = _pins(ROOT / "requirements" / lock)
    project = _project()
    for group in groups:
        for text in project[group]:
            req = Requirement(text)
            if req.marker is not None and not req.marker.evaluate():
                continue
            name = _name(req.name)
            assert name in pins, f"{lock}: {req.name} is not pinned; {RELOCK}"
            assert req.specifier.contains(pins[name], prereleases=True), (
                f"{lock}: {req.name}=={pins[name]} is outside {req.specifier}; {RELOCK}"
            )


def test_the_service_lock_is_the_test_lock_less_the_test_tools() -> None:
    service = _pins(ROOT / "requirements" / "lock.txt")
    test = _pins(ROOT / "requirements" / "lock-test.txt")
    assert service, "requirements/lock.txt pins nothing"
    assert set(service) < set(test)
    assert {n: test[n] for n in service} == service, RELOCK
