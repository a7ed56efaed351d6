"""The integrator tolerances of ``tests/accuracy.py`` measured again.

Each measures the global error ``e`` of a result at the code's solver tolerance
against the same result with every simulation at a hundredth of its rtol and atol
(rtol bounds only the local error of a step), and checks that the tolerance the
tests allow covers two runs, ``2 e <= tolerance``. A change of integrator or of
its settings that loses accuracy fails here, naming the figure to take again
(``bench/accuracy.py`` measures them all).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

import engine.dynamics
from engine import duty, erosion, parameters
from engine.metrics import pulse_metrics
from engine.units import MICROMETRE
from tests import accuracy

STEEL = parameters.get_preset("nfpsv-steel")
PAPER = parameters.get_preset("nfpsv-paper")
TIGHTER = 100.0


def _clear_caches() -> None:
    erosion._flapper_motion.cache_clear()
    erosion._dynamic_rate6.cache_clear()
    duty._face_rates.cache_clear()


@pytest.fixture
def tightened(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Every ``engine.dynamics.simulate`` at rtol/100 and atol/100, with the
    per-simulation caches emptied before and after (no tight result leaks)."""
    original = engine.dynamics.simulate

    def tight(*args: Any, rtol: float = 1e-4, atol: float = 1e-4, **kw: Any) -> Any:
        return original(*args, rtol=rtol / TIGHTER, atol=atol / TIGHTER, **kw)

    _clear_caches()
    monkeypatch.setattr(engine.dynamics, "simulate", tight)
    yield
    _clear_caches()


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


def test_depth_per_cycle_tolerance_covers_two_runs(
    tightened: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    x0 = STEEL.pilot.initial_clearance
    nodes = (x0, x0 + 10 * MICROMETRE, x0 + 20 * MICROMETRE)
    tight = [duty.nozzle_depth_per_cycle(STEEL, x) for x in nodes]
    monkeypatch.undo()
    _clear_caches()
    shipped = [duty.nozzle_depth_per_cycle(STEEL, x) for x in nodes]
    e = max(
        _rel(a, b)
        for s, t in zip(shipped, tight, strict=True)
        for a, b in zip(s, t, strict=True)
    )
    assert e > 0.0  # the tight run did run tighter
    assert 2 * e <= accuracy.DEPTH_REL, e


def test_erosion_rate_tolerances_cover_two_runs(
    tightened: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    x0 = STEEL.pilot.initial_clearance
    nodes = (x0 - 5 * MICROMETRE, x0, x0 + 15 * MICROMETRE, x0 + 30 * MICROMETRE)
    tight = [erosion.dynamic_erosion_rate(STEEL, x) for x in nodes]
    tight6 = erosion.dynamic_erosion_rate(STEEL)
    monkeypatch.undo()
    _clear_caches()
    shipped = [erosion.dynamic_erosion_rate(STEEL, x) for x in nodes]
    e = max(_rel(a, b) for a, b in zip(shipped, tight, strict=True))
    assert e > 0.0
    assert 2 * e <= accuracy.RATE_TABLE_REL, e
    e6 = _rel(erosion.dynamic_erosion_rate(STEEL), tight6)
    assert 2 * e6 <= accuracy.DYNAMIC_RATE_REL, e6


@pytest.mark.parametrize("valve", [PAPER, STEEL], ids=["paper", "steel"])
def test_pulse_tolerances_cover_two_runs(valve: parameters.ValveType) -> None:
    """The eq 24 pulse (0.2 s at the rated current) of a new and a worn valve."""
    x0 = valve.pilot.initial_clearance
    for x in (x0, x0 + 8 * MICROMETRE):
        kw = {"width": 0.2, "duration": 0.2}
        at = pulse_metrics(valve, x, rtol=1e-4, atol=1e-4, **kw)
        ref = pulse_metrics(valve, x, rtol=1e-6, atol=1e-6, **kw)
        e_reg = _rel(at.regulation_time, ref.regulation_time)
        e_p = _rel(at.final_pressure, ref.final_pressure)
        assert 2 * e_reg <= accuracy.REGULATION_TIME_REL, (x, e_reg)
        assert 2 * e_p <= accuracy.PULSE_PRESSURE_REL, (x, e_p)
