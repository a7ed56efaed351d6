"""The wear geometry of an installed valve: nozzle depths, clearance per nozzle,
the erosion depth per flight cycle and the installable check against the
threshold.
"""

from __future__ import annotations

import math

from app.core.errors import (
    UnprocessableInput,
    field_error,
)
from app.prognosis import thresholds
from app.records.state import ServiceState
from engine import duty, erosion
from engine.parameters import ValveType
from engine.units import MICROMETRE


def nozzle_depths(
    state: ServiceState, type_id: str, vt: ValveType, initial_clearance_um: float
) -> tuple[float, float] | None:
    """Per-nozzle depth per cycle at level 6 at install, or None if symmetric. [m]"""
    if vt.wear.erosion != "per_nozzle":
        return None
    table = thresholds.duty_table(state, type_id, vt)
    assert table is not None
    return table(_checked_install(table.clearances, initial_clearance_um))


def clearance_by_nozzle_um(
    state: ServiceState,
    type_id: str,
    vt: ValveType,
    initial_clearance_um: float,
    clearance_um: float,
) -> list[float] | None:
    """Both gaps at a mean clearance on the valve's wear path (per-nozzle types
    only, else None). [µm]"""
    depths = nozzle_depths(state, type_id, vt, initial_clearance_um)
    if depths is None:
        return None
    g1, g2 = duty.nozzle_gaps(clearance_um, initial_clearance_um, depths)
    return [float(g1), float(g2)]


def _checked_install(
    clearances: tuple[float, ...], initial_clearance_um: float
) -> float:
    x0 = initial_clearance_um * MICROMETRE
    lo, hi = clearances[0], clearances[-1]
    if not lo * (1 - 1e-12) <= x0 <= hi * (1 + 1e-12):
        msg = (
            f"{initial_clearance_um:g} µm is outside the range the wear model is "
            f"tabulated for with this type: {lo / MICROMETRE:g} to "
            f"{hi / MICROMETRE:g} µm"
        )
        raise UnprocessableInput(
            f"initial_clearance_um: {msg}",
            [field_error(["initial_clearance_um"], msg)],
        )
    return x0


def dynamic_rate6(state: ServiceState, type_id: str, vt: ValveType) -> float:
    """Level-6 dynamic erosion rate at the type's initial clearance. [kg m⁻² s⁻¹]"""
    data = state.types.derived(type_id, vt, "rate6", thresholds._compute_rate6)
    return float(data["rate_kg_m2_s"])


def depth_per_cycle(
    state: ServiceState, type_id: str, vt: ValveType, initial_clearance_um: float
) -> float:
    """Depth eroded per flight cycle at level 6 for a valve installed at the given
    clearance (``T_0 E_d / rho_e``). [m]

    The type's own initial clearance uses the simulated rate; another one reads the
    type's rate table (both computed once per type and persisted).
    """
    wear = vt.wear
    x0 = initial_clearance_um * MICROMETRE
    table_of_duty = thresholds.duty_table(state, type_id, vt)
    if table_of_duty is not None:
        k1, k2 = table_of_duty(
            _checked_install(table_of_duty.clearances, x0 / MICROMETRE)
        )
        return 0.5 * (k1 + k2)
    if math.isclose(x0, vt.pilot.initial_clearance, rel_tol=1e-12):
        rate = dynamic_rate6(state, type_id, vt)
    else:
        data = state.types.derived(
            type_id, vt, "rate_table", thresholds._compute_rate_table
        )
        table = erosion.DynamicRateTable(
            tuple(data["clearances_m"]), tuple(data["rates_kg_m2_s"])
        )
        lo, hi = table.clearances[0], table.clearances[-1]
        if not lo * (1 - 1e-12) <= x0 <= hi * (1 + 1e-12):
            msg = (
                f"{initial_clearance_um:g} µm is outside the range the wear model is "
                f"tabulated for with this type: {lo / MICROMETRE:g} to "
                f"{hi / MICROMETRE:g} µm"
            )
            raise UnprocessableInput(
                f"initial_clearance_um: {msg}",
                [field_error(["initial_clearance_um"], msg)],
            )
        rate = float(table(x0))
    return wear.erosion_time_per_flight * rate / wear.eroded_density


def threshold_m(state: ServiceState, type_id: str, vt: ValveType) -> float:
    """The type's failure threshold. [m]"""
    return (
        float(thresholds.threshold_of(state, type_id, vt)["threshold_clearance_um"])
        * MICROMETRE
    )


def check_installable(
    state: ServiceState, type_id: str, vt: ValveType, initial_clearance_um: float
) -> None:
    """422 unless a valve of this type can be installed at this clearance."""
    depth_per_cycle(state, type_id, vt, initial_clearance_um)


# ----------------------------------------------------------------- valve answers
_INT_CAP = 2_000_000_000


def _cycles(value: float) -> int:
    if not math.isfinite(value):
        return _INT_CAP
    return int(min(max(math.floor(value), 0), _INT_CAP))
