"""Measurements of valves: storage, validation and the posterior.

A measurement is a bench, BITE or teardown reading of a valve at a count of its
own counter (docs/service.md, "Measurements"). Writes follow the oil samples'
rules: one write transaction per request, all or nothing, an identical re-send
is a no-op, a reused id with other content is a 409. Each reading is checked
against its type's measurement models (:mod:`engine.measurements`, a type table
stored with the type's other tables): a kind or condition without a table is a
422 naming the field and what is allowed; a value outside what the model can
give is stored and flagged (``in_model_range``), never refused, and does not
weigh the posterior. A shop visit's as-found clearance counts as a teardown
``clearance_um`` reading of source ``inspection``.

:func:`posterior` gives a valve's answer given its measurements
(:func:`engine.assimilation.assimilate`, with the type's measurement table and
its threshold distribution's draws): the table is parsed once per type and
kept; nothing is simulated on the request path.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import IO, Any

import numpy as np
from pydantic import TypeAdapter, ValidationError
from sqlalchemy import Connection, bindparam, func, insert, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.core.errors import (
    Forbidden,
    RecordConflict,
    UnprocessableInput,
    ValveNotFound,
    field_error,
    validation_detail,
    validation_fields,
)
from app.models import Measurement, OilSample, ShopVisit, Valve
from app.models.base import utcnow
from app.prognosis.engine_errors import api_fields
from app.records import audit, batch_stream, records, voids
from app.records.audit import Who
from app.records.state import ServiceState
from app.records.valve_history import History, ValveRecords
from app.records.valve_types import parameter_key
from app.schemas.measurement import (
    MeasurementBase,
    MeasurementBatchItem,
)
from engine import measurements as engine_measurements
from engine.assimilation import Measurement as EngineMeasurement
from engine.assimilation import Posterior, Prior, assimilate
from engine.exceptions import InputRangeError, IntegrationError
from engine.forecast import HOLD, Forecast
from engine.measurements import DEFAULT_SIGMA, KINDS, MeasurementTable
from engine.parameters import ValveType
from engine.threshold_distribution import ThresholdDistribution
from engine.units import MICROMETRE

TABLE = "measurement_table"
"""Name of the stored measurement table among a type's derived results."""
TABLE_UNITS = 20
"""Perturbed units of a type's measurement table (the engine's default)."""

CONDITIONS: dict[str, tuple[str, ...]] = {
    "clearance_um": (),
    "dead_zone_ma": (),
    "brake_pressure_mpa": ("current_ma",),
    "quiescent_flow_lpm": ("supply_pressure_mpa",),
    "rise_time_ms": ("current_ma",),
    "fall_time_ms": ("current_ma",),
}
"""The conditions each kind takes (any other given condition is a 422)."""
assert set(CONDITIONS) == set(KINDS)

AS_FOUND = " (as found)"
"""Suffix of the id of a shop visit's as-found clearance reading."""
CSV_COLUMNS = (
    "measurement_id",
    "valve_id",
    "kind",
    "value",
    "sigma",
    "flight_cycles",
    "measured_at",
    "source",
    "current_ma",
    "supply_pressure_mpa",
)
_FLOATS = ("value", "sigma", "current_ma", "supply_pressure_mpa")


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


# ------------------------------------------------------------------ validation
@dataclass(slots=True)
class Prepared:
    """A validated measurement, ready to compare and store."""

    index: int | None
    valve_id: str
    measurement_id: str
    kind: str
    value: float
    sigma: float
    flight_cycles: int
    measured_at: datetime
    source: str
    current_ma: float | None
    supply_pressure_mpa: float | None
    in_model_range: bool = True

    def content(self) -> tuple[Any, ...]:
        """What must match for a re-send to be a no-op."""
        return (
            self.valve_id,
            self.kind,
            float(self.value),
            float(self.sigma),
            self.flight_cycles,
            self.measured_at,
            self.source,
            self.current_ma,
            self.supply_pressure_mpa,
        )

    def stored(self) -> Stored:
        """The reading as the posterior and the evidence use it."""
        return Stored(
            self.measurement_id,
            self.kind,
            float(self.value),
            float(self.sigma),
            int(self.flight_cycles),
            self.current_ma,
            self.supply_pressure_mpa,
            bool(self.in_model_range),
        )

    def row(self, now: datetime, author: str | None) -> dict[str, Any]:
        """Column values for the insert."""
        return {
            "measurement_id": self.measurement_id,
            "valve_id": self.valve_id,
            "kind": self.kind,
            "value": self.value,
            "sigma": self.sigma,
            "flight_cycles": self.flight_cycles,
            "measured_at": self.measured_at,
            "source": self.source,
            "current_ma": self.current_ma,
            "supply_pressure_mpa": self.supply_pressure_mpa,
            "in_model_range": self.in_model_range,
            "created_by": author,
            "created_at": now,
        }


def _stored_content(m: Any) -> tuple[Any, ...]:
    return (
        m.valve_id,
        m.kind,
        float(m.value),
        float(m.sigma),
        m.flight_cycles,
        m.measured_at,
        m.source,
        m.current_ma,
        m.supply_pressure_mpa,
    )


def _loc(index: int | None, *field: str) -> list[str | int]:
    return [*field] if index is None else [index, *field]


def _bad(index: int | None, field: Sequence[str], msg: str) -> UnprocessableInput:
    name = ".".join(field)
    where = name if index is None else f"item {index} {name}"
    return UnprocessableInput(
        f"{where}: {msg}", [field_error(_loc(index, *field), msg)]
    )


def prepare(item: MeasurementBase, valve_id: str, index: int | None) -> Prepared:
    """A request item as a :class:`Prepared` (the kind's default sigma applied)."""
    cond = item.conditions
    return Prepared(
        index=index,
        valve_id=valve_id,
        measurement_id=item.measurement_id,
        kind=item.kind,
        value=float(item.value),
        sigma=float(DEFAULT_SIGMA[item.kind] if item.sigma is None else item.sigma),
        flight_cycles=item.flight_cycles,
        measured_at=item.measured_at,
        source=item.source,
        current_ma=None if cond is None else cond.current_ma,
        supply_pressure_mpa=None if cond is None else cond.supply_pressure_mpa,
    )


def _stream(body: bytes | IO[bytes]) -> IO[bytes]:
    return io.BytesIO(body) if isinstance(body, bytes | bytearray) else body


def parse_json_batch(body: bytes | IO[bytes], max_items: int) -> list[Prepared]:
    """Validate a JSON batch body ``{"measurements": [...]}``, read as a stream
    (:func:`batch_stream.json_items`: the opening first, a 413 at item
    ``max_items + 1``)."""
    errors: list[dict[str, Any]] = []
    out: list[Prepared] = []
    items = batch_stream.json_items(
        _stream(body), "measurements", max_items, "measurements"
    )
    for index, text in items:
        try:
            m = _BATCH_ITEM.validate_json(text)
        except ValidationError as exc:
            errors.extend(
                {**e, "loc": ("body", "measurements", index, *e["loc"])}
                for e in exc.errors()
            )
            continue
        if not errors:
            out.append(prepare(m, m.valve_id, index))
    if errors:
        fields = validation_fields(errors)
        raise UnprocessableInput(validation_detail(fields), fields) from None
    if not out:
        fields = [
            field_error(["body", "measurements"], "List should have at least 1 item")
        ]
        raise UnprocessableInput(validation_detail(fields), fields)
    return out


_BATCH_ITEM: TypeAdapter[MeasurementBatchItem] = TypeAdapter(MeasurementBatchItem)


def _number(text: str) -> Any:
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        return text  # strict validation names the field
    return value if math.isfinite(value) else text


def _check_csv_header(fieldnames: list[str]) -> list[str]:
    """The header's column names (``conditions.`` dropped), or a 422 naming the
    unknown and missing columns."""
    header = [h.strip() for h in fieldnames]
    names = [h.removeprefix("conditions.") for h in header]
    unknown = [h for h, n in zip(header, names, strict=True) if n not in CSV_COLUMNS]
    required = [c for c in CSV_COLUMNS[:8] if c != "sigma" and c not in names]
    if unknown or required:
        parts = []
        if unknown:
            parts.append(f"unknown column(s) {', '.join(map(repr, unknown))}")
        if required:
            parts.append(f"missing column(s) {', '.join(map(repr, required))}")
        msg = "; ".join(parts) + f"; the columns are {', '.join(CSV_COLUMNS)}"
        raise UnprocessableInput(
            f"CSV header: {msg}.", [field_error(["body", "header"], msg)]
        )
    return names


def parse_csv_batch(body: bytes | IO[bytes], max_items: int) -> list[Prepared]:
    """Validate a CSV batch: a header of :data:`CSV_COLUMNS` (``sigma``,
    ``current_ma``, ``supply_pressure_mpa`` optional; ``conditions.current_ma``
    also accepted), one reading a row; errors name the row (``loc[0]``, from 0)
    and its CSV line.

    Read as a stream (:class:`batch_stream.CsvRows`): the header is checked
    before any row is read, and row ``max_items + 1`` is a 413 at once."""
    rows = batch_stream.CsvRows(_stream(body), max_items, "measurements", lf_only=True)
    names = _check_csv_header(rows.header)
    out: list[Prepared] = []
    for i, (line, cells) in enumerate(rows):
        item: dict[str, Any] = {}
        cond: dict[str, Any] = {}
        for name, cell in zip(names, cells, strict=False):
            value = cell.strip()
            if value == "":
                continue
            parsed = _number(value) if name in (*_FLOATS, "flight_cycles") else value
            if name in ("current_ma", "supply_pressure_mpa"):
                cond[name] = parsed
            else:
                item[name] = parsed
        if cond:
            item["conditions"] = cond
        try:
            m = MeasurementBatchItem.model_validate(item)
        except ValidationError as exc:
            fields = validation_fields(
                [{**e, "loc": (i, *e["loc"])} for e in exc.errors()]
            )
            for f in fields:
                f["msg"] = f"line {line}: {f['msg']}"
            raise UnprocessableInput(
                f"CSV line {line}: {validation_detail(fields)}", fields
            ) from None
        out.append(prepare(m, m.valve_id, i))
    if not out:
        raise UnprocessableInput(
            "The CSV body has a header but no measurements.",
            [field_error(["body"], "no rows")],
        )
    return out


def _check_roles(items: Sequence[Prepared], who: Any) -> None:
    """A 'shop' key writes every source; a 'records' key BITE readings only."""
    if who is None or who.allows("shop"):
        return
    for p in items:
        if p.source != "bite":
            where = "" if p.index is None else f" (item {p.index})"
            raise Forbidden(
                f"Key {who.name!r} may post BITE measurements only; measurement "
                f"{p.measurement_id!r}{where} of source {p.source!r} needs the "
                "'shop' role (or 'admin')."
            )


def _check_against_table(p: Prepared, table: MeasurementTable) -> None:
    """422 for a condition the kind does not take or has no table for; set the
    range flag."""
    given = {"current_ma": p.current_ma, "supply_pressure_mpa": p.supply_pressure_mpa}
    takes = CONDITIONS[p.kind]
    for name, value in given.items():
        if value is not None and name not in takes:
            allowed = (
                f"only {', '.join('conditions.' + t for t in takes)}"
                if takes
                else "no conditions"
            )
            raise _bad(
                p.index,
                ("conditions", name),
                f"a {p.kind} reading takes {allowed}; leave {name} out",
            )
    try:
        table.observable(
            p.kind, current_ma=p.current_ma, supply_pressure_mpa=p.supply_pressure_mpa
        )
    except InputRangeError as exc:
        field = tuple(exc.name.split("."))
        raise _bad(
            p.index,
            field,
            f"{exc.value!r} has no measurement table for this valve's type: "
            f"expected {exc.allowed}",
        ) from None
    p.in_model_range = table.in_range(
        p.kind,
        p.value,
        current_ma=p.current_ma,
        supply_pressure_mpa=p.supply_pressure_mpa,
    )


def _dedupe(items: Sequence[Prepared]) -> tuple[list[Prepared], int]:
    seen: dict[str, Prepared] = {}
    duplicates = 0
    for p in items:
        first = seen.get(p.measurement_id)
        if first is None:
            seen[p.measurement_id] = p
        elif first.content() == p.content():
            duplicates += 1
        else:
            raise RecordConflict(
                f"The batch sends measurement {p.measurement_id!r} twice with "
                f"different content (items {first.index} and {p.index}). Nothing "
                "was stored.",
                [
                    field_error(_loc(first.index, "measurement_id"), "sent twice"),
                    field_error(_loc(p.index, "measurement_id"), "sent twice"),
                ],
            )
    return list(seen.values()), duplicates


# ------------------------------------------------------------------- ingestion
def ingest(
    state: ServiceState, items: Sequence[Prepared], who: Who | None = None
) -> tuple[int, int, list[str]]:
    """Store the measurements all or nothing.

    Returns ``(created, unchanged, out_of_model_range)``: the ids of the stored
    readings outside their model's range (flagged, kept).
    """
    _check_roles(items, who)
    unique, duplicates = _dedupe(items)
    valve_ids = sorted({p.valve_id for p in unique})
    types: dict[str, str] = {}
    with state.db.read() as session:
        for chunk in records.chunks(valve_ids):
            for vid, type_id in session.execute(
                select(Valve.valve_id, Valve.valve_type).where(
                    Valve.valve_id.in_(chunk)
                )
            ):
                types[vid] = type_id
    for p in unique:
        found = types.get(p.valve_id)
        if found is None:
            raise _unknown_valve(p)
        vt = state.types.resolve(None, found)
        _check_against_table(p, table_of(state, found, vt))
    # fleet learning: each valve's evidence with these readings, computed
    # before the write transaction (no write lock held while the posteriors
    # run); the write stores it with the readings, or recomputes a valve that
    # changed in between (app.prognosis.fleet imports this module)
    from app.prognosis import fleet

    by_valve: dict[str, list[Stored]] = {}
    for p in unique:
        by_valve.setdefault(p.valve_id, []).append(p.stored())
    ready = fleet.precompute(state, by_valve)
    for attempt in range(3):
        try:
            created = _store(state, unique, who, ready)
            break
        except IntegrityError:
            # a concurrent writer stored one of these ids first (PostgreSQL);
            # the retry sees it and treats it as a re-send or a conflict
            if attempt == 2:
                raise
    flagged = [p.measurement_id for p in unique if not p.in_model_range]
    return created, len(unique) - created + duplicates, flagged


def _unknown_valve(p: Prepared) -> ValveNotFound:
    return ValveNotFound(
        f"Valve {p.valve_id!r} does not exist (measurement {p.measurement_id!r}); "
        "register it with POST /valves first. Nothing was stored.",
        [field_error(_loc(p.index, "valve_id"), "unknown valve")],
    )


def _store(
    state: ServiceState,
    items: list[Prepared],
    who: Who | None,
    precomputed: dict[str, Any],
) -> int:
    from app.prognosis import fleet

    with state.db.write() as session, session.begin():
        valves: dict[str, Valve] = {}
        ids = sorted({p.valve_id for p in items})
        for chunk in records.chunks(ids):
            query = (
                select(Valve)
                .where(Valve.valve_id.in_(chunk))
                .order_by(Valve.valve_id)
                .with_for_update()
            )
            valves.update((v.valve_id, v) for v in session.scalars(query))
        batch: dict[str, set[str]] = {}
        for p in items:
            batch.setdefault(p.valve_id, set()).add(p.measurement_id)
        batch_ids = {vid: frozenset(ms) for vid, ms in batch.items()}
        # the revisions under the lock, before this write raises them
        ready = fleet.still_valid(
            precomputed,
            {vid: int(v.revision) for vid, v in valves.items()},
            batch_ids,
        )
        last: dict[str, int] = {}
        for chunk in records.chunks(ids):
            for vid, count in session.execute(
                select(OilSample.valve_id, func.max(OilSample.flight_cycles))
                .where(OilSample.valve_id.in_(chunk), OilSample.voided_at.is_(None))
                .group_by(OilSample.valve_id)
            ):
                last[vid] = int(count)
        for p in items:
            valve = valves.get(p.valve_id)
            if valve is None:
                raise _unknown_valve(p)
            records.check_not_future(
                p.measured_at, "measured_at", _loc(p.index, "measured_at")
            )
            latest = max(valve.flight_cycles, last.get(p.valve_id) or 0)
            if p.source == "acceptance" and p.flight_cycles != int(
                valve.flight_cycles_at_install
            ):
                raise _bad(
                    p.index,
                    ("flight_cycles",),
                    f"{p.flight_cycles} is not the valve's install count "
                    f"{valve.flight_cycles_at_install}: an acceptance reading is the "
                    "factory's test of the new unit, made at its install count; "
                    f"measurement {p.measurement_id!r}, nothing was stored",
                )
            if not valve.flight_cycles_at_install <= p.flight_cycles <= latest:
                raise _bad(
                    p.index,
                    ("flight_cycles",),
                    f"{p.flight_cycles} is outside the valve's counter so far: from "
                    f"its installation at {valve.flight_cycles_at_install} to its "
                    f"latest count {latest} (its counter or last sample; move the "
                    "counter first with PATCH /valves/{valve_id} or a counter "
                    f"reading); measurement {p.measurement_id!r}, nothing was stored",
                )
        stored: dict[str, Any] = {}
        table = Measurement.__table__
        for chunk in records.chunks([p.measurement_id for p in items]):
            for row in session.execute(
                select(table).where(table.c.measurement_id.in_(chunk))
            ):
                stored[row.measurement_id] = row
        new: list[Prepared] = []
        for p in items:
            old = stored.get(p.measurement_id)
            if old is None:
                new.append(p)
            elif _stored_content(old) != p.content():
                raise RecordConflict(
                    f"Measurement {p.measurement_id!r} is already stored with other "
                    f"content ({old.kind} {old.value:g} at {old.flight_cycles} "
                    f"flight cycles, valve {old.valve_id!r}); a measurement id "
                    "cannot be reused. Nothing was stored.",
                    [
                        field_error(
                            _loc(p.index, "measurement_id"),
                            "stored with other content",
                        )
                    ],
                )
        if not new:
            return 0
        now = utcnow()
        author = None if who is None else who.name
        session.execute(insert(table), [p.row(now, author) for p in new])
        if len(new) == 1:
            p = new[0]
            audit.record(
                session,
                who,
                "measurement.create",
                "measurement",
                p.measurement_id,
                valve_id=p.valve_id,
                changes={
                    "kind": p.kind,
                    "value": p.value,
                    "sigma": p.sigma,
                    "flight_cycles": p.flight_cycles,
                    "measured_at": p.measured_at,
                    "source": p.source,
                    "current_ma": p.current_ma,
                    "supply_pressure_mpa": p.supply_pressure_mpa,
                    "in_model_range": p.in_model_range,
                },
            )
        else:
            audit.record(
                session,
                who,
                "measurement.batch",
                "measurement",
                "batch",
                changes={
                    "created": len(new),
                    "measurement_ids": [p.measurement_id for p in new],
                },
            )
        touched = sorted({p.valve_id for p in new})
        records.touch_valves(session, touched, now)
        # fleet learning: the valves' evidence (computed before, or here for a
        # valve that changed since) and their types' refit, committed with the
        # readings: no crash can leave a reading without its evidence
        fleet.refresh(state, session, touched, ready)
        return len(new)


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


def _in_stretch(
    readings: Sequence[Stored], valve_records: ValveRecords, as_of: int
) -> list[Stored]:
    """The readings of the wear stretch an answer at ``as_of`` integrates: after
    the last restart at or before it (an overhaul's as-found clearance belongs to
    the wear before it), up to the as-of count."""
    start = int(valve_records.valve.flight_cycles_at_install)
    restarted = False
    for r in valve_records.restarts:
        if r.flight_cycles <= as_of:
            start, restarted = r.flight_cycles, True
    return [
        m
        for m in readings
        if (m.flight_cycles > start if restarted else m.flight_cycles >= start)
        and m.flight_cycles <= as_of
    ]


STEP_WIDTH = 0.5
"""Cycles over which a level step is ramped in the posterior's path. [flight cycles]"""


def _with_steps(h: History) -> tuple[list[float], list[float], list[str]]:
    """The samples with each level step (a fluid event, a move) as the history
    integrates it: the level before holds to the step, the next sample's level
    from it. The assimilation interpolates between samples, so the step becomes
    two path points (the level before at ``step - 0.5``, the level after at the
    step), unless a sample (an event's class after) is at the step already."""
    cycles = [float(c) for c in h.cycles]
    levels = list(h.levels)
    ids = list(h.ids)
    for step in sorted(h.level_steps):
        s = float(step)
        j = int(np.searchsorted(cycles, s))  # first sample at or after the step
        if j == 0 or j >= len(cycles):
            continue  # before the first sample or after the last: held anyway
        before, after = levels[j - 1], levels[j]
        if s - STEP_WIDTH <= cycles[j - 1]:
            continue
        add = [(s - STEP_WIDTH, before, f"{ids[j - 1]} (held to {step})")]
        if cycles[j] != s:
            add.append((s, after, f"{ids[j]} (held back to {step})"))
        for k, (c, lv, name) in enumerate(add):
            cycles.insert(j + k, c)
            levels.insert(j + k, lv)
            ids.insert(j + k, name)
    return cycles, levels, ids


def _path_to(h: History, as_of: int) -> tuple[list[float], list[float], list[str]]:
    """The samples up to ``as_of`` (level steps as :func:`_with_steps`); a later
    sample (hindsight) is replaced by the path's level at ``as_of`` (linear
    between samples, as the history's)."""
    cycles, levels, ids = _with_steps(h)
    if not cycles or cycles[-1] <= as_of:
        return cycles, levels, ids
    keep = [i for i, c in enumerate(cycles) if c <= as_of]
    if not keep:
        return [float(as_of)], [levels[0]], [ids[0]]
    j = keep[-1]
    out_c = cycles[: j + 1]
    out_l = levels[: j + 1]
    out_i = ids[: j + 1]
    if out_c[-1] < as_of:
        level = float(np.interp(as_of, cycles, levels))
        out_c.append(float(as_of))
        out_l.append(level)
        out_i.append(f"{ids[j + 1]} (level at {as_of})")
    return out_c, out_l, out_i


def prior_for(state: ServiceState, type_id: str) -> Prior:
    """The prior of a valve of the type: the type's fleet population when its
    switch is on (``source`` ``"fleet"``, :mod:`app.records.population`), else
    the model's default (one read of the type's population row)."""
    from app.records import population

    with state.db.engine.connect() as conn:
        row = population.population_row(conn, type_id)
    return population.apply_prior(Prior(), row)


@dataclass(frozen=True, slots=True)
class ValvePosterior:
    """A valve's posterior and what its answers say about it."""

    posterior: Posterior
    inconsistent: list[str]
    out_of_range: list[str]

    def basis(self) -> dict[str, Any]:
        """The ``basis`` fields an answer adds."""
        p = self.posterior
        return {
            "measurements": p.measurements_used,
            "erosion_factor": {
                "p05": p.erosion_factor_p05,
                "p50": p.erosion_factor_p50,
                "p95": p.erosion_factor_p95,
            },
            "prior": p.prior.source,
            "effective_sample_size": p.ess,
            "probability_failed": p.probability_failed_unconditioned,
            "measurements_out_of_model_range": self.out_of_range,
            "posterior_out_of_model_range": p.out_of_model_range,
        }

    def flags(self) -> dict[str, Any]:
        """The top-level consistency fields."""
        return {
            "inconsistent_with_history": self.posterior.inconsistent_with_history,
            "inconsistent_measurements": self.inconsistent,
        }


def posterior(
    state: ServiceState,
    vt: ValveType,
    h: History,
    valve_records: ValveRecords,
    readings: Sequence[Stored],
    as_of: int,
    threshold: float | np.ndarray | ThresholdDistribution,
    depth_per_cycle: float,
    prior: Prior | None = None,
    forecast: Forecast = HOLD,
    survived_to: int | None = None,
) -> ValvePosterior | None:
    """The valve's posterior at ``as_of`` given its readings, or None when no
    reading of its stretch is within its model's range (the oil-only answer
    then stands unchanged).

    ``threshold``: the type's threshold, or its distribution (its draws
    with their units' deviations: the oil-only answer's prior) [m];
    ``depth_per_cycle``: the valve's k at level 6 [m]; ``prior``: the factor's
    prior (default: the model's, :func:`prior_for`); ``forecast``: the
    scenario (``hold`` or ``schedule``); ``survived_to``: the count the valve
    is known to have survived to (None: not conditioned).
    """
    chosen = _in_stretch(readings, valve_records, as_of)
    if not any(m.in_model_range for m in chosen):
        return None
    type_id = h.valve.valve_type
    table = table_of(state, type_id, vt)
    cycles, levels, ids = _path_to(h, as_of)
    ms = [
        EngineMeasurement(
            kind=m.kind,
            value=m.value,
            flight_cycles=float(m.flight_cycles),
            sigma=m.sigma,
            current_ma=m.current_ma,
            supply_pressure_mpa=m.supply_pressure_mpa,
            measurement_id=m.measurement_id,
        )
        for m in chosen
    ]
    with api_fields({"as_of_cycles": "at_flight_cycles"}, ("query",)):
        post = assimilate(
            vt,
            np.asarray(cycles, dtype=np.float64),
            np.asarray(levels, dtype=np.float64),
            ms,
            install_cycles=float(h.install_cycles),
            initial_clearance=h.initial_clearance_um * MICROMETRE,
            as_of_cycles=float(as_of),
            threshold=threshold,
            depth_per_cycle=depth_per_cycle,
            table=table,
            prior=prior_for(state, type_id) if prior is None else prior,
            sample_ids=ids,
            forecast=forecast,
            survived_to_cycles=None if survived_to is None else float(survived_to),
        )
    inconsistent = [
        c.measurement_id or "" for c in post.checks if c.inconsistent and c.used
    ]
    out_of_range = [c.measurement_id or "" for c in post.checks if not c.in_range]
    return ValvePosterior(post, inconsistent, out_of_range)
