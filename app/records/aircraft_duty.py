"""Per-aircraft duty: an aircraft's own duty profile.

An aircraft may carry its own duty per flight cycle (segments of pressurised
time at a held current, like a type's ``wear.duty_*``). A valve installed on it
erodes at that duty over the cycles of that installation; a valve that moved
between aircraft integrates each installation's stretch at its aircraft's duty,
and its forecast runs at the duty of the aircraft it is on (docs/model.md, the
per-aircraft duty).

The wear tables of a type under an aircraft's duty (``engine.duty.duty_rate_table``
on the type with the aircraft's ``wear.duty_*``: 37 clearances x the duty's
currents, 1.5-7 s; and for a per-nozzle type the eq 24 threshold on that duty's
wear path) are derived data keyed by the parameter key of that duty type (model
version included). They are computed once in a background thread, stored in
``aircraft_duty_tables`` (every replica reads them) and kept in memory; a valve
whose tables are not there yet is a 503 with ``Retry-After`` like a type still
computing. A duty write starts the computation for the types of the valves on
the aircraft, so its valves are usually ready before anyone asks.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError, SQLAlchemyError
from sqlalchemy.orm import Session

from app.core.errors import TypeNotReady, UnprocessableInput, field_error
from app.models import AircraftDutyTable, Installation, Valve
from app.models.base import utcnow
from app.records.type_registry import parameter_key
from app.schemas.records import AircraftDuty
from engine import duty as engine_duty
from engine import parameters
from engine import threshold as engine_threshold
from engine.exceptions import InputRangeError, IntegrationError
from engine.parameters import ValveType
from engine.threshold_distribution import ThresholdDistribution
from engine.units import MICROMETRE, MILLIAMPERE

logger = logging.getLogger(__name__)


MAX_TOTAL_TIME_S = 86_400.0
"""Most pressurised time per flight cycle an aircraft's duty may state (a day). [s]"""


RETRY_AFTER_S = 5
"""Retry-After of a valve whose aircraft-duty tables are still computing. [s]"""


# ------------------------------------------------------------------ the record
def public(duty: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """The API view of a stored duty (with its total), or None."""
    if duty is None:
        return None
    segments = [dict(s) for s in duty["segments"]]
    return {
        "segments": segments,
        "total_time_s": float(sum(float(s["time_s"]) for s in segments)),
    }


def preset_rated_currents() -> list[float]:
    """Rated currents of the presets (the range a new aircraft's duty is checked
    against before any valve is on it). [A]"""
    return [parameters.get_preset(n).supply.rated_current for n in parameters.PRESETS]


def rated_currents(state: Any, session: Session, registration: str) -> list[float]:
    """Rated currents of the types of the valves installed on the aircraft (now
    or before, not voided); the presets' when it has none. [A]"""
    types = types_on(session, registration)
    if not types:
        return preset_rated_currents()
    return [state.types.resolve(session, t).supply.rated_current for t in types]


def types_on(session: Session, registration: str) -> list[str]:
    """Valve types of the valves installed on the aircraft (now or before)."""
    rows = session.execute(
        select(Valve.valve_type)
        .join(Installation, Installation.valve_id == Valve.valve_id)
        .where(
            Installation.aircraft_registration == registration,
            Installation.voided_at.is_(None),
        )
        .distinct()
    ).all()
    return sorted(r[0] for r in rows)


def stored(
    body: AircraftDuty, rated: Sequence[float], loc: Sequence[str] = ()
) -> dict[str, Any]:
    """Check a duty and give its stored form, or a 422 naming the field.

    ``rated``: the rated currents [A] the currents must stay within (``|i| <=``
    the smallest)."""
    top_ma = min(rated) / MILLIAMPERE
    names: set[str] = set()
    total = 0.0
    for j, seg in enumerate(body.segments):
        where = [*loc, "segments", j]
        if seg.name in names:
            msg = f"segment name {seg.name!r} is used twice; names must be unique"
            raise UnprocessableInput(
                f"{_dotted(where)}.name: {msg}", [field_error([*where, "name"], msg)]
            )
        names.add(seg.name)
        if not (math.isfinite(seg.current_ma) and abs(seg.current_ma) <= top_ma):
            msg = (
                f"{seg.current_ma:g} mA is outside the rated range of the valves "
                f"on this aircraft: -{top_ma:g} to {top_ma:g} mA"
            )
            raise UnprocessableInput(
                f"{_dotted(where)}.current_ma: {msg}",
                [field_error([*where, "current_ma"], msg)],
            )
        total += seg.time_s
    if not any(s.time_s > 0.0 for s in body.segments):
        msg = "at least one segment needs a time > 0 s (the valve is pressurised)"
        raise UnprocessableInput(
            f"{_dotted([*loc, 'segments'])}: {msg}",
            [field_error([*loc, "segments"], msg)],
        )
    if total > MAX_TOTAL_TIME_S:
        msg = (
            f"{total:g} s of pressurised time per flight cycle in all; at most "
            f"{MAX_TOTAL_TIME_S:g} s (a day)"
        )
        raise UnprocessableInput(
            f"{_dotted([*loc, 'segments'])}: {msg}",
            [field_error([*loc, "segments"], msg)],
        )
    return {
        "segments": [
            {
                "name": s.name,
                "current_ma": float(s.current_ma),
                "time_s": float(s.time_s),
            }
            for s in body.segments
        ]
    }


def _dotted(loc: Sequence[str | int]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out or "body"


# -------------------------------------------------------------- the tables
@dataclass(frozen=True, slots=True)
class DutyTables:
    """A type's wear tables under an aircraft's duty.

    Attributes
    ----------
    table : engine.duty.DutyRateTable
        Per-nozzle depth per flight cycle at level 6 against the install
        clearance, over the aircraft's duty.
    threshold_m : float or None
        For a per-nozzle type, the eq 24 threshold (mean gap) on that duty's
        wear path; None for a symmetric type (its threshold does not depend on
        the duty). [m]
    """

    table: engine_duty.DutyRateTable
    threshold_m: float | None


def duty_type(vt: ValveType, duty: Mapping[str, Any]) -> ValveType:
    """``vt`` with the aircraft's duty as its ``wear.duty_*`` (segments of zero
    time left out: they erode nothing)."""
    segs = [s for s in duty["segments"] if float(s["time_s"]) > 0.0]
    wear = dataclasses.replace(
        vt.wear,
        duty_names=tuple(str(s["name"]) for s in segs),
        duty_currents=tuple(float(s["current_ma"]) * MILLIAMPERE for s in segs),
        duty_times=tuple(float(s["time_s"]) for s in segs),
    )
    return dataclasses.replace(vt, wear=wear)


def compute(vt_duty: ValveType) -> dict[str, Any]:
    """The tables' JSON (``engine.duty.duty_rate_table``, and the eq 24 threshold
    on the duty's wear path for a per-nozzle type)."""
    table = engine_duty.duty_rate_table(vt_duty)
    out: dict[str, Any] = {"duty_table": table.to_dict(), "threshold_m": None}
    if vt_duty.wear.erosion == "per_nozzle":
        res = engine_threshold.cached_failure_threshold(vt_duty)
        out["threshold_m"] = float(res.clearance)
        out["threshold_by_nozzle_m"] = (
            None if res.clearance_by_nozzle is None else list(res.clearance_by_nozzle)
        )
    return out


def _jobs(state: Any) -> dict[str, threading.Thread]:
    jobs: dict[str, threading.Thread] = state.duty_jobs
    return jobs


def _cached(state: Any, key: str) -> DutyTables | None:
    hit: DutyTables | None = state.answers.get(("aircraft-duty-tables", key))
    if hit is not None:
        return hit
    with state.db.read() as session:
        row = session.get(AircraftDutyTable, key)
        data = None if row is None else row.data
    if data is None or "failed" in data:
        return None
    tables = DutyTables(
        engine_duty.DutyRateTable.from_dict(data["duty_table"]), data["threshold_m"]
    )
    state.answers.put(("aircraft-duty-tables", key), tables)
    return tables


def start(
    state: Any, type_id: str, vt: ValveType, duty: Mapping[str, Any]
) -> threading.Thread | None:
    """Start computing the tables of ``vt`` under ``duty`` unless they are stored
    or being computed here; the thread, or None."""
    vt_duty = duty_type(vt, duty)
    key = parameter_key(vt_duty)
    if _cached(state, key) is not None:
        return None
    with state.duty_lock:
        running = _jobs(state).get(key)
        if running is not None and running.is_alive():
            return running
        thread = threading.Thread(
            target=_run,
            args=(state, type_id, key, vt_duty),
            name=f"aircraft-duty-{key[:8]}",
            daemon=True,
        )
        _jobs(state)[key] = thread
        thread.start()
        return thread


def _run(state: Any, type_id: str, key: str, vt_duty: ValveType) -> None:
    try:
        data = compute(vt_duty)
    except (InputRangeError, IntegrationError, ArithmeticError, ValueError) as exc:
        data = {"failed": f"{type(exc).__name__}: {exc}"}
    try:
        with state.db.write() as session, session.begin():
            if session.get(AircraftDutyTable, key) is None:
                session.add(
                    AircraftDutyTable(
                        key=key, type_id=type_id, data=data, created_at=utcnow()
                    )
                )
    except IntegrityError:
        pass  # another replica stored the same tables first
    except SQLAlchemyError as exc:
        logger.warning("could not store aircraft-duty tables %s: %s", key, exc)
        state.answers.put(("aircraft-duty-failed", key), data)


def wait(state: Any, timeout: float | None = None) -> None:
    """Wait for this process's duty-table computations (tests, CLI)."""
    for thread in list(_jobs(state).values()):
        thread.join(timeout)


def tables(
    state: Any, type_id: str, vt: ValveType, duty: Mapping[str, Any], registration: str
) -> DutyTables:
    """The tables of ``vt`` under an aircraft's duty: stored, or a 503 while
    they are computed (started here if nobody is), or a 422 if the model cannot
    evaluate that duty on that type."""
    vt_duty = duty_type(vt, duty)
    key = parameter_key(vt_duty)
    hit = _cached(state, key)
    failed = state.answers.get(("aircraft-duty-failed", key))
    if hit is None and failed is None:
        with state.db.read() as session:
            row = session.get(AircraftDutyTable, key)
            failed = None if row is None else row.data
    if failed is not None and "failed" in failed:
        msg = (
            f"the duty of aircraft {registration!r} cannot be evaluated on valve "
            f"type {type_id!r}: {failed['failed']}"
        )
        raise UnprocessableInput(
            f"{msg}. Change the aircraft's duty (PUT /aircraft/{registration}/duty).",
            [field_error(["aircraft", registration, "duty"], msg)],
        )
    if hit is not None:
        return hit
    start(state, type_id, vt, duty)
    raise TypeNotReady(
        f"The wear tables of valve type {type_id!r} under the duty of aircraft "
        f"{registration!r} are being computed (a few seconds after the duty is "
        f"set); retry in {RETRY_AFTER_S} s.",
        [field_error(["aircraft", registration, "duty"], "computing")],
        retry_after_s=RETRY_AFTER_S,
    )


# ------------------------------------------------------- a valve's wear
@dataclass(frozen=True, slots=True)
class ValveWear:
    """A valve's wear inputs when an installation of its stretch is on an
    aircraft with its own duty.

    Attributes
    ----------
    depth_per_cycle : float
        Growth of the mean gap per flight cycle at level 6 at the duty of the
        aircraft the valve is on at the as-of count (the forecast's). [m]
    excess_m : float
        ``sum_i u_i k_i - k_c sum_i u_i``: the past erosion beyond the current
        duty's over the same exposure (0 when every stretch has the current
        duty). Per unit erosion factor. [m]
    past_exposure : float
        ``sum_i u_i``: level-6-equivalent flight cycles up to the as-of count.
    past_gaps : tuple of float
        Growth of each gap up to the as-of count, per unit erosion factor
        (``sum_i u_i k_{j,i}``); None for a symmetric type. [m]
    depths : tuple of float
        The current duty's ``(k_1, k_2)``. [m per flight cycle]
    threshold_m : float
        The eq 24 threshold for the answer: the type's, or for a per-nozzle type
        the current duty's on its wear path. [m]
    threshold_shift_m : float
        ``threshold_m`` minus the type's threshold (shifts the type's threshold
        distribution). [m]
    row_scale : ndarray or None
        Per ledger row, the erosion at its stretches' duties over the erosion at
        the current duty (None when 1 everywhere).
    """

    depth_per_cycle: float
    excess_m: float
    past_exposure: float
    past_gaps: tuple[float, float] | None
    depths: tuple[float, float]
    threshold_m: float
    threshold_shift_m: float
    row_scale: Any = None

    def gaps_um(self, x0_um: float, clearance_um: float, factor: float) -> list[float]:
        """Both gaps at a mean clearance reached from the as-of count at the
        current duty (``factor``: the erosion factor of the answer). [µm]"""
        k1, k2 = self.depths
        past = self.past_gaps if self.past_gaps is not None else (0.0, 0.0)
        mean_past = x0_um + factor * 0.5 * (past[0] + past[1]) / MICROMETRE
        ahead = clearance_um - mean_past
        w = 2.0 / (k1 + k2)
        return [
            x0_um + factor * past[0] / MICROMETRE + ahead * k1 * w,
            x0_um + factor * past[1] / MICROMETRE + ahead * k2 * w,
        ]


def stretch_index(starts: Sequence[int], count: float) -> int:
    """The stretch holding a count (the last starting at or before it)."""
    i = 0
    for j, s in enumerate(starts):
        if s <= count:
            i = j
    return i


def shifted(
    dist: ThresholdDistribution | None, shift_m: float
) -> ThresholdDistribution | None:
    """The type's threshold distribution moved by ``shift_m`` (the difference of
    the point thresholds on the aircraft's and the type's wear paths). [m]"""
    if dist is None or shift_m == 0.0:
        return dist
    return dataclasses.replace(
        dist, nominal=dist.nominal + shift_m, draws=np.asarray(dist.draws) + shift_m
    )


def overlaps(lo: float, hi: float, starts: Sequence[int]) -> list[tuple[int, float]]:
    """``(stretch, fraction)`` of ``[lo, hi]`` in each stretch (by length; the
    whole interval in its stretch when it is a point)."""
    if hi <= lo:
        return [(stretch_index(starts, lo), 1.0)]
    out = []
    for j, s in enumerate(starts):
        a = lo if j == 0 else max(lo, float(s))
        b = hi if j + 1 == len(starts) else min(hi, float(starts[j + 1]))
        if b > a:
            out.append((j, (b - a) / (hi - lo)))
    return out
