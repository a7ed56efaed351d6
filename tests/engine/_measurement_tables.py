"""A small measurement table of nfpsv-paper shared by the engine tests (computed once
per test process: 12 units, the default 2 um grid)."""

from __future__ import annotations

import functools

from engine.measurements import MeasurementTable, measurement_table
from engine.parameters import PAPER_VALVE


@functools.cache
def small_table() -> MeasurementTable:
    return measurement_table(PAPER_VALVE, n_unit=12)
