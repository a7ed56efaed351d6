"""Measurements of valves: parsing, validation and storage, single and batch.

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

A write refreshes the fleet's learning of the valves' types
(:mod:`app.prognosis.fleet`). The stored rows are read by
:mod:`app.records.measurement_rows`; a valve's answer given its measurements is
:func:`app.prognosis.measurement_posterior.posterior`
(:func:`engine.assimilation.assimilate`, with the type's measurement table of
:mod:`app.prognosis.measurement_table` and its threshold distribution's draws):
the table is parsed once per type and kept; nothing is simulated on the request
path.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import IO, Any

from pydantic import TypeAdapter, ValidationError
from sqlalchemy import func, insert, select
from sqlalchemy.exc import IntegrityError

from app.core.errors import (
    Forbidden,
    RecordConflict,
    UnprocessableInput,
    ValveNotFound,
    field_error,
    validation_detail,
    validation_fields,
)
from app.models import Measurement, OilSample, Valve
from app.models.base import utcnow
from app.prognosis import fleet, measurement_table
from app.records import audit, batch_stream, measurement_rows, records
from app.records.audit import Who
from app.records.state import ServiceState
from app.schemas.measurement import (
    MeasurementBase,
    MeasurementBatchItem,
)
from engine.exceptions import InputRangeError
from engine.measurements import DEFAULT_SIGMA, KINDS, MeasurementTable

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

    def stored(self) -> measurement_rows.Stored:
        """The reading as the posterior and the evidence use it."""
        return measurement_rows.Stored(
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
    items = batch_stream.json_items(
        _stream(body), "measurements", max_items, "measurements"
    )
    return batch_stream.validated_items(
        items,
        "measurements",
        _BATCH_ITEM.validate_json,
        lambda m, index: prepare(m, m.valve_id, index),
    )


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
        _check_against_table(p, measurement_table.table_of(state, found, vt))
    # fleet learning: each valve's evidence with these readings, computed
    # before the write transaction (no write lock held while the posteriors
    # run); the write stores it with the readings, or recomputes a valve that
    # changed in between (app.prognosis.fleet)
    by_valve: dict[str, list[measurement_rows.Stored]] = {}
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
