"""Stored measurements of a valve: the rows of its own and as-found
measurements read one valve or many at a time, and a measurement as the API
shows it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Connection, bindparam, select
from sqlalchemy.orm import Session

from app.core.errors import (
    Forbidden,
    ValveNotFound,
)
from app.models import Measurement, ShopVisit, Valve
from app.records import records, voids
from engine.measurements import DEFAULT_SIGMA

AS_FOUND = " (as found)"
"""Suffix of the id of a shop visit's as-found clearance reading."""


def _void_allow(session: Session, row: Measurement, who: Any) -> None:
    if who is not None and not who.allows("shop") and row.created_by != who.name:
        raise Forbidden(
            f"Key {who.name!r} may void only the measurements it posted; "
            f"voiding measurement {row.measurement_id!r} needs the 'shop' role "
            "(or 'admin')."
        )


VOID = voids.VoidKind(
    "measurement",
    "Measurement",
    lambda session, mid: session.get(Measurement, mid, with_for_update=True),
    allow=_void_allow,
)
"""A valve's measurement ('shop' voids any; a 'records' key the BITE readings
it posted)."""


# ---------------------------------------------------------------------- reading
def public(m: Measurement) -> dict[str, Any]:
    """The API view of a stored measurement."""
    return {
        "measurement_id": m.measurement_id,
        "valve_id": m.valve_id,
        "kind": m.kind,
        "value": m.value,
        "sigma": m.sigma,
        "flight_cycles": m.flight_cycles,
        "measured_at": m.measured_at,
        "source": m.source,
        "conditions": {
            "current_ma": m.current_ma,
            "supply_pressure_mpa": m.supply_pressure_mpa,
        },
        "in_model_range": m.in_model_range,
        "record": "measurement",
        "voided": m.voided_at is not None,
        "void_reason": m.void_reason,
        "created_at": m.created_at,
    }


def _as_found_public(v: ShopVisit) -> dict[str, Any]:
    assert v.clearance_found_um is not None
    return {
        "measurement_id": v.visit_id + AS_FOUND,
        "valve_id": v.valve_id,
        "kind": "clearance_um",
        "value": v.clearance_found_um,
        "sigma": DEFAULT_SIGMA["clearance_um"],
        "flight_cycles": v.flight_cycles,
        "measured_at": v.performed_at,
        "source": "inspection",
        "conditions": {"current_ma": None, "supply_pressure_mpa": None},
        "in_model_range": True,
        "record": "shop_visit",
        "voided": v.voided_at is not None,
        "void_reason": v.void_reason,
        "created_at": v.created_at,
    }


def list_for_valve(session: Session, valve_id: str) -> dict[str, Any]:
    """``GET /valves/{valve_id}/measurements``: its measurements and its shop
    visits' as-found clearances, by flight cycles then date."""
    if session.get(Valve, valve_id) is None:
        raise ValveNotFound(
            f"Valve {valve_id!r} does not exist; register it with POST /valves."
        )
    rows = [
        public(m)
        for m in session.scalars(
            select(Measurement).where(Measurement.valve_id == valve_id)
        )
    ]
    rows += [
        _as_found_public(v)
        for v in session.scalars(
            select(ShopVisit).where(
                ShopVisit.valve_id == valve_id,
                ShopVisit.clearance_found_um.is_not(None),
            )
        )
    ]
    rows.sort(key=lambda r: (r["flight_cycles"], r["measured_at"], r["measurement_id"]))
    return {"valve_id": valve_id, "data": rows, "count": len(rows)}


# -------------------------------------------------------------------- posterior
_M = Measurement.__table__


_V = ShopVisit.__table__


def _own_query(valve: Any) -> Any:
    return (
        select(
            _M.c.measurement_id,
            _M.c.kind,
            _M.c.value,
            _M.c.sigma,
            _M.c.flight_cycles,
            _M.c.current_ma,
            _M.c.supply_pressure_mpa,
            _M.c.in_model_range,
            _M.c.valve_id,
        )
        .where(valve, _M.c.voided_at.is_(None))
        .order_by(_M.c.valve_id, _M.c.flight_cycles, _M.c.measurement_id)
    )


def _as_found_query(valve: Any) -> Any:
    return (
        select(
            _V.c.visit_id,
            _V.c.clearance_found_um,
            _V.c.flight_cycles,
            _V.c.valve_id,
        )
        .where(
            valve,
            _V.c.voided_at.is_(None),
            _V.c.clearance_found_um.is_not(None),
        )
        .order_by(_V.c.valve_id, _V.c.flight_cycles, _V.c.visit_id)
    )


_OWN = _own_query(_M.c.valve_id == bindparam("valve_id"))


_AS_FOUND = _as_found_query(_V.c.valve_id == bindparam("valve_id"))


_MANY = bindparam("valve_ids", expanding=True)


_OWN_MANY = _own_query(_M.c.valve_id.in_(_MANY))


_AS_FOUND_MANY = _as_found_query(_V.c.valve_id.in_(_MANY))


@dataclass(frozen=True, slots=True)
class Stored:
    """A valve's reading as the posterior uses it."""

    measurement_id: str
    kind: str
    value: float
    sigma: float
    flight_cycles: int
    current_ma: float | None
    supply_pressure_mpa: float | None
    in_model_range: bool


def _stored(r: Any) -> Stored:
    """A measurement row as the posterior uses it."""
    return Stored(
        r.measurement_id,
        r.kind,
        float(r.value),
        float(r.sigma),
        int(r.flight_cycles),
        r.current_ma,
        r.supply_pressure_mpa,
        bool(r.in_model_range),
    )


def _as_found(r: Any) -> Stored:
    """A shop visit's as-found clearance as a teardown reading."""
    return Stored(
        r.visit_id + AS_FOUND,
        "clearance_um",
        float(r.clearance_found_um),
        DEFAULT_SIGMA["clearance_um"],
        int(r.flight_cycles),
        None,
        None,
        True,
    )


def load(conn: Connection, valve_id: str, extra: Sequence[Stored] = ()) -> list[Stored]:
    """A valve's readings that weigh its answers: its measurements and its shop
    visits' as-found clearances, none voided (two indexed reads).

    ``extra``: measurements not stored yet (a batch's, before its write), in
    the order they will have once stored (a stored id wins)."""
    out = [_stored(r) for r in conn.execute(_OWN, {"valve_id": valve_id})]
    if extra:
        known = {r.measurement_id for r in out}
        out += [r for r in extra if r.measurement_id not in known]
        out.sort(key=lambda r: (r.flight_cycles, r.measurement_id))
    out += [_as_found(r) for r in conn.execute(_AS_FOUND, {"valve_id": valve_id})]
    return out


def load_many(conn: Connection, valve_ids: Sequence[str]) -> dict[str, list[Stored]]:
    """:func:`load` of many valves: two reads for all of them (in ``IN`` lists
    of :data:`app.records.records.CHUNK` ids), not two per valve.

    Parameters
    ----------
    conn : Connection
        The connection to read through (one snapshot for all the valves).
    valve_ids : sequence of str
        The valves.

    Returns
    -------
    dict of str to list of Stored
        Every valve's readings in :func:`load`'s order (empty for a valve
        without any), by valve id.
    """
    out: dict[str, list[Stored]] = {v: [] for v in valve_ids}
    ids = sorted(out)
    for query, row in ((_OWN_MANY, _stored), (_AS_FOUND_MANY, _as_found)):
        for chunk in records.chunks(ids):
            for r in conn.execute(query, {"valve_ids": list(chunk)}):
                out[r.valve_id].append(row(r))
    return out
