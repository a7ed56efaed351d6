"""A valve type's measurement table: what each measured quantity says about the
wear, computed once per parameter set and shared through the store.
"""

from __future__ import annotations

from typing import Any

from app.core.errors import (
    UnprocessableInput,
    field_error,
)
from app.records.state import ServiceState
from app.records.type_registry import parameter_key
from engine import measurements as engine_measurements
from engine.exceptions import InputRangeError, IntegrationError
from engine.measurements import MeasurementTable
from engine.parameters import ValveType

TABLE = "measurement_table"
"""Name of the stored measurement table among a type's derived results."""


TABLE_UNITS = 20
"""Perturbed units of a type's measurement table (the engine's default)."""


# ------------------------------------------------------------------ the tables
def compute_table(vt: ValveType, n_unit: int = TABLE_UNITS) -> dict[str, Any]:
    """A type's measurement models as stored (``MeasurementTable.to_dict``), or
    a 422 naming why not (the type is then ``failed`` with the reason)."""
    try:
        return engine_measurements.measurement_table(vt, n_unit=n_unit).to_dict()
    except (InputRangeError, IntegrationError, ArithmeticError, ValueError) as exc:
        raise UnprocessableInput(
            f"the measurement tables of valve type {vt.name!r} cannot be "
            f"computed: {exc}",
            [field_error(["type_id"], "measurement tables not computable")],
        ) from None


def table_of(state: ServiceState, type_id: str, vt: ValveType) -> MeasurementTable:
    """The type's measurement table, parsed once and kept.

    From memory, the shipped presets' file, or the type's row; a type without
    one (a type with a fixed threshold, or one created before revision 0005)
    gets it computed once here and persisted with the type.
    """
    key = ("measurement-table", parameter_key(vt))
    hit: MeasurementTable | None = state.answers.get(key)
    if hit is not None:
        return hit
    units = state.settings.type_measurement_units
    data = state.types.derived(type_id, vt, TABLE, lambda v: compute_table(v, units))
    table = MeasurementTable.from_dict(data)
    state.answers.put(key, table)
    return table
