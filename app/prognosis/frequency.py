"""Frequency response of a valve: read from its type's frequency table.

The table (:func:`engine.frequency.frequency_table`, gain and phase of current ->
brake pressure by simulation over a clearance grid) is a type table: computed
once per parameter set, persisted with the type (``derived["frequency_table"]``)
and parsed once per process, so a request interpolates and never simulates.
"""

from __future__ import annotations

import math
from typing import Any

from sqlalchemy.orm import Session

from app.core.errors import UnprocessableInput, field_error
from app.prognosis import answers
from app.prognosis.engine_errors import api_fields
from app.records.state import LRU, ServiceState
from app.records.type_registry import MODEL_VERSION, parameter_key
from engine import frequency
from engine.exceptions import InputRangeError, IntegrationError
from engine.parameters import ValveType
from engine.units import MICROMETRE, MILLIAMPERE

_PARSED = LRU(64)
"""Parsed tables per parameter key (process-wide; the key covers the model)."""


AMPLITUDES_MA = tuple(a / MILLIAMPERE for a in frequency.TABULATED_AMPLITUDES)
"""Sine amplitudes about the bias a type's frequency response is tabulated for."""


def check_amplitude_ma(amplitude_ma: float) -> float:
    """The amplitude in A if it is tabulated, else a 422 naming the allowed ones."""
    try:
        return frequency.check_amplitude(amplitude_ma * MILLIAMPERE)
    except InputRangeError:
        allowed = ", ".join(f"{a:g}" for a in AMPLITUDES_MA)
        msg = (
            f"{amplitude_ma:g} mA is not a tabulated sine amplitude; the frequency "
            f"response is tabulated at {allowed} mA about the 30 mA bias"
        )
        raise UnprocessableInput(
            f"amplitude_ma: {msg}", [field_error(["amplitude_ma"], msg)]
        ) from None


def _table_name(amplitude: float) -> str:
    """Name of the type table at one amplitude (the 6 mA one keeps its name)."""
    if amplitude == frequency.DEFAULT_AMPLITUDE:
        return "frequency_table"
    return f"frequency_table_{amplitude / MILLIAMPERE:g}ma"


def _compute_table(vt: ValveType, amplitude: float) -> dict[str, Any]:
    with api_fields({}):
        try:
            return frequency.frequency_table(vt, amplitude).to_dict()
        except (InputRangeError, IntegrationError) as exc:
            raise UnprocessableInput(
                f"The frequency response of valve type {vt.name!r} cannot be "
                f"computed: {exc}.",
                [field_error(["valve_type"], "frequency response not computable")],
            ) from None


def table_of(
    state: ServiceState,
    type_id: str,
    vt: ValveType,
    amplitude: float = frequency.DEFAULT_AMPLITUDE,
) -> frequency.FrequencyTable:
    """The type's frequency table at a tabulated amplitude [A] (computed once,
    persisted, parsed once)."""
    # through the registry first (memory, else the type's row, else computed and
    # persisted there), then parsed once per parameter set
    name = _table_name(amplitude)
    data = state.types.derived(
        type_id, vt, name, lambda v: _compute_table(v, amplitude)
    )
    key = (name, parameter_key(vt))
    hit: frequency.FrequencyTable | None = _PARSED.get(key)
    if hit is not None:
        return hit
    table = frequency.FrequencyTable.from_dict(data)
    _PARSED.put(key, table)
    return table


def _none_if_nan(value: float) -> float | None:
    return None if math.isnan(value) else float(value)


def _trace(
    table: frequency.FrequencyTable, clearance_um: float, what: str
) -> dict[str, Any]:
    lo = table.clearances[0] / MICROMETRE
    hi = table.clearances[-1] / MICROMETRE
    if not lo - 1e-9 <= clearance_um <= hi + 1e-9:
        msg = (
            f"the {what} clearance {clearance_um:.4g} µm is outside the range the "
            f"frequency response is tabulated for with this type ({lo:g} to "
            f"{hi:g} µm): the valve is worn far past its failure threshold"
            if clearance_um > hi
            else f"the {what} clearance {clearance_um:.4g} µm is below the range "
            f"the frequency response is tabulated for with this type ({lo:g} to "
            f"{hi:g} µm)"
        )
        raise UnprocessableInput(
            f"frequency response: {msg}", [field_error(["valve_id"], msg)]
        )
    at = table.at(clearance_um * MICROMETRE)
    return {
        "clearance_um": clearance_um,
        "clearance_by_nozzle_um": [g / MICROMETRE for g in at["clearance_by_nozzle"]],
        "gain_db": [float(v) for v in at["gain_db"]],
        "phase_deg": [float(v) for v in at["phase_deg"]],
        "bandwidth_hz": _none_if_nan(at["bandwidth"]),
        "phase_90_hz": _none_if_nan(at["phase_90"]),
    }


def valve_frequency_response(
    state: ServiceState,
    session: Session | None,
    valve_id: str,
    amplitude_ma: float = frequency.DEFAULT_AMPLITUDE / MILLIAMPERE,
) -> dict[str, Any]:
    """``GET /valves/{valve_id}/frequency-response``: now beside new, at one
    tabulated amplitude, with the -3 dB and -90° frequencies at every one."""
    amplitude = check_amplitude_ma(amplitude_ma)
    valve = answers.valve_row(state, session, valve_id)
    # both gaps on the wear path from install, or from the last overhaul (at
    # its aircraft's duty when it has its own)
    vt, now_um, gaps = answers.current_gaps(state, session, valve_id)
    initial_um = float(valve.initial_clearance_um)
    by_amplitude = []
    for a in frequency.TABULATED_AMPLITUDES:
        t = table_of(state, valve.valve_type, vt, a)
        n, w = _trace(t, initial_um, "installed"), _trace(t, now_um, "estimated")
        by_amplitude.append(
            {
                "amplitude_ma": a / MILLIAMPERE,
                "bandwidth_hz": w["bandwidth_hz"],
                "bandwidth_new_hz": n["bandwidth_hz"],
                "phase_90_hz": w["phase_90_hz"],
                "phase_90_new_hz": n["phase_90_hz"],
            }
        )
    table = table_of(state, valve.valve_type, vt, amplitude)
    new = _trace(table, initial_um, "installed")
    now = _trace(table, now_um, "estimated")
    if gaps is not None:
        now["clearance_by_nozzle_um"] = gaps
    new["clearance_by_nozzle_um"] = [initial_um, initial_um]
    return {
        "valve_id": valve_id,
        "clearance_um": now_um,
        "clearance_by_nozzle_um": now["clearance_by_nozzle_um"],
        "bandwidth_hz": now["bandwidth_hz"],
        "bandwidth_new_hz": new["bandwidth_hz"],
        "phase_90_hz": now["phase_90_hz"],
        "phase_90_new_hz": new["phase_90_hz"],
        "bias_ma": table.bias / MILLIAMPERE,
        "amplitude_ma": table.amplitude / MILLIAMPERE,
        "frequencies_hz": list(table.frequencies),
        "by_amplitude": by_amplitude,
        "now": now,
        "new": new,
        "model": {"valve_type": valve.valve_type, "version": MODEL_VERSION},
    }


def new_only(
    state: ServiceState, session: Session | None, valve_id: str
) -> dict[str, Any]:
    """The answer's shape with the installed clearance as both ``now`` and ``new``
    (for a picture of a valve worn beyond the tabulated range)."""
    valve = answers.valve_row(state, session, valve_id)
    vt = state.types.resolve(session, valve.valve_type)
    table = table_of(state, valve.valve_type, vt)
    new = _trace(table, float(valve.initial_clearance_um), "installed")
    return {
        "frequencies_hz": list(table.frequencies),
        "bias_ma": table.bias / MILLIAMPERE,
        "amplitude_ma": table.amplitude / MILLIAMPERE,
        "now": new,
        "new": new,
    }
