"""Valve type rows: the presets ensured at start, a custom type created (stored
as ``computing``, its tables computed in the background by the registry of
:mod:`app.records.type_registry`), and a type as the API shows it.
"""

from __future__ import annotations

from collections.abc import Callable
from datetime import timedelta
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.db import Database
from app.core.errors import (
    UnprocessableInput,
    ValveTypeConflict,
    ValveTypeNotFound,
    field_error,
)
from app.models import ValveType as ValveTypeRow
from app.models.base import utcnow
from app.records import audit, type_progress, type_registry
from app.records.audit import Who
from app.records.retry import retry_on_integrity_error
from app.schemas.valve_type import ValveTypeCreate
from engine import parameters
from engine.exceptions import InputRangeError
from engine.threshold import check_healthy_when_new
from engine.units import MICROMETRE

NOT_OVERRIDABLE = frozenset(
    {
        "wear.erosion_curve_distances",
        "wear.erosion_curve_rates",
        "wear.erosion",
        "wear.duty_names",
        "wear.duty_currents",
        "wear.duty_times",
    }
)


def ensure_presets(db: Database) -> None:
    """Insert any engine preset missing from the database (idempotent)."""
    with db.write() as session, session.begin():
        have = set(session.scalars(select(ValveTypeRow.type_id)))
        for name, vt in parameters.PRESETS.items():
            if name not in have:
                session.add(
                    ValveTypeRow(
                        type_id=name,
                        base_type=None,
                        description=vt.description,
                        is_preset=True,
                        parameter_overrides_si={},
                        created_at=utcnow(),
                    )
                )


def create_type(
    db: Database,
    registry: type_registry.TypeRegistry,
    body: ValveTypeCreate,
    evaluate: Callable[[parameters.ValveType], dict[str, Any]] | None = None,
    who: Who | None = None,
) -> tuple[ValveTypeRow, bool]:
    """Create a custom type; an identical re-send returns the stored one.

    The overrides are checked now, and ``evaluate`` computes the quick per-type
    results (threshold, erosion rate: about a second) before anything is stored:
    a type the model cannot evaluate, or that cannot be healthy when new, is a
    422 and nothing is stored. The type is then stored as ``computing`` with this
    process's lease, and its slow tables (``registry.evaluate``: the threshold
    distribution) are computed in a background thread, which marks it ``ready``
    or ``failed`` (with the reason); a type with a fixed threshold has them at
    once and is stored ``ready``. The audit row (``valve_type.create``, by
    ``who``) is written in the same transaction as the type's row: both commit
    or neither. Returns the row and whether it was created.
    """
    overrides = dict(body.parameter_overrides_si)
    for key in overrides:
        if key in NOT_OVERRIDABLE:
            msg = (
                "a curve, not a number: it cannot be overridden through the API"
                if key.startswith("wear.erosion_curve")
                else "a setting of the preset (erosion mode or duty profile), not a "
                "number: it cannot be overridden through the API; base the type on "
                "the preset that has it"
            )
            raise UnprocessableInput(
                f"parameter_overrides_si[{key!r}]: {msg}",
                [field_error(["parameter_overrides_si", key], msg)],
            )
    description = (
        body.description
        if body.description is not None
        else f"{body.base_type} with {len(overrides)} override(s)"
    )

    def same_as(existing: ValveTypeRow) -> ValveTypeRow:
        same = (
            not existing.is_preset
            and existing.base_type == body.base_type
            and dict(existing.parameter_overrides_si) == overrides
            and (body.description is None or existing.description == description)
        )
        if not same:
            raise ValveTypeConflict(
                f"Valve type {body.type_id!r} already exists with other "
                "parameters; types are immutable, choose a new type_id.",
                [field_error(["type_id"], "already exists")],
            )
        return existing

    with db.read() as session:
        existing = session.get(ValveTypeRow, body.type_id)
        if existing is not None:
            return same_as(existing), False
        base = registry.resolve(session, body.base_type)
    try:
        candidate = parameters.with_overrides(
            base, overrides, name=body.type_id, description=description
        )
    except InputRangeError as exc:
        key = exc.name if exc.name in overrides else str(exc.value)
        msg = f"{exc.value!r} is not allowed: expected {exc.allowed} (SI units)"
        raise UnprocessableInput(
            f"parameter_overrides_si[{key!r}]: {msg}; GET /valve-types/"
            f"{body.base_type} lists the parameter names.",
            [field_error(["parameter_overrides_si", key], msg)],
        ) from None

    derived = dict(evaluate(candidate)) if evaluate is not None else {}
    if evaluate is not None:
        refuse_if_failed_when_new(candidate)
    complete = candidate.wear.failure_threshold is not None  # nothing slow left
    shipped = type_registry.shipped_tables().get(
        type_registry.parameter_key(candidate), {}
    )
    if (
        type_registry.DISTRIBUTION in shipped
    ):  # a preset's parameter set under another name
        derived.update(shipped)
        complete = True
    elif complete and registry.evaluate is not None:
        derived.update(registry.evaluate(candidate))  # every draw the fixed value

    def attempt() -> tuple[ValveTypeRow, bool]:
        with db.write() as session, session.begin():
            existing = session.get(ValveTypeRow, body.type_id)
            if existing is not None:
                return same_as(existing), False
            now = utcnow()
            ready = complete and (
                registry.evaluate is not None or type_registry.DISTRIBUTION in derived
            )
            row = ValveTypeRow(
                type_id=body.type_id,
                base_type=body.base_type,
                description=description,
                is_preset=False,
                parameter_overrides_si=overrides,
                derived=derived or None,
                derived_key=type_registry.parameter_key(candidate) if derived else None,
                status="ready" if ready else "computing",
                status_reason=None,
                lease_until=None
                if ready
                else now + timedelta(seconds=registry.lease_s),
                created_at=now,
            )
            session.add(row)
            session.flush()
            audit.record(
                session,
                who,
                "valve_type.create",
                "valve_type",
                body.type_id,
                changes=body.model_dump(),
            )
        return row, True

    row, created = retry_on_integrity_error(attempt)
    if created and row.status == "computing":
        registry.start(row.type_id)
    return row, created


def refuse_if_failed_when_new(vt: parameters.ValveType) -> None:
    """422 if a new valve of the type would already be past its threshold (eq 24)."""
    try:
        check_healthy_when_new(vt)
    except InputRangeError as exc:
        msg = (
            f"threshold {float(exc.value) / MICROMETRE:.2f} um is not above the "
            f"initial clearance {vt.pilot.initial_clearance / MICROMETRE:.2f} um: "
            f"{exc.detail}"
        )
        raise UnprocessableInput(
            f"parameter_overrides_si: {msg}; valve type {vt.name!r} was not created.",
            [field_error(["parameter_overrides_si"], msg)],
        ) from None


def public(
    registry: type_registry.TypeRegistry, session: Session, row: ValveTypeRow
) -> dict[str, Any]:
    """The API view of a type row."""
    vt = registry.resolve(session, row.type_id)
    threshold = registry.cached_derived(vt, "threshold")
    key = type_registry.parameter_key(vt)
    if threshold is None and row.derived_key == key and row.derived:
        threshold = row.derived.get("threshold")
    if threshold is None:
        threshold = type_registry.shipped_tables().get(key, {}).get("threshold")
    if row.status == "computing" and (
        row.lease_until is None or row.lease_until < utcnow()
    ):
        registry.resume(row.type_id)  # a computation left by a dead process
    return {
        "type_id": row.type_id,
        "base_type": row.base_type,
        "description": row.description,
        "is_preset": row.is_preset,
        "parameter_overrides_si": dict(row.parameter_overrides_si),
        "parameters_si": type_registry.flat_parameters(vt),
        "initial_clearance_um": vt.pilot.initial_clearance / MICROMETRE,
        "threshold_clearance_um": None
        if threshold is None
        else threshold["threshold_clearance_um"],
        "status": row.status,
        "status_reason": row.status_reason,
        "progress": type_progress.public(row),
        "created_at": row.created_at,
    }


def list_types(
    registry: type_registry.TypeRegistry, session: Session
) -> list[dict[str, Any]]:
    """Every type, presets first."""
    rows = session.scalars(
        select(ValveTypeRow).order_by(
            ValveTypeRow.is_preset.desc(), ValveTypeRow.type_id
        )
    ).all()
    return [public(registry, session, r) for r in rows]


def get_type(
    registry: type_registry.TypeRegistry, session: Session, type_id: str
) -> dict[str, Any]:
    """One type (404 if unknown)."""
    row = session.get(ValveTypeRow, type_id)
    if row is None:
        raise ValveTypeNotFound(
            f"Valve type {type_id!r} does not exist; GET /valve-types lists them."
        )
    return public(registry, session, row)
