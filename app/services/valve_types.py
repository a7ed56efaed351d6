"""Valve types: presets, custom types, and what depends only on the parameter set.

A type's engine parameter set (:class:`engine.parameters.ValveType`) is built once
per process from its row (a preset by name, a custom type as its base plus
overrides) and kept: types are immutable once created. What depends only on the
parameter set (the eq 24 threshold, the dynamic erosion rate) is computed at most
once per parameter set and process, and persisted on the type's row under a key
of the parameter set and model version, so other replicas (and restarts) read it
instead of recomputing.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import threading
from collections.abc import Callable
from typing import Any

from sqlalchemy import select
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session

import app
from app.core.db import Database
from app.core.errors import (
    InternalServerError,
    UnprocessableInput,
    ValveTypeConflict,
    ValveTypeNotFound,
    field_error,
)
from app.models import ValveType as ValveTypeRow
from app.models.base import utcnow
from app.schemas.valve_type import ValveTypeCreate
from app.services.retry import retry_on_integrity_error
from engine import parameters
from engine.exceptions import InputRangeError
from engine.threshold import check_healthy_when_new
from engine.units import MICROMETRE

logger = logging.getLogger("valve_life")

NOT_OVERRIDABLE = frozenset(
    {"wear.erosion_curve_distances", "wear.erosion_curve_rates"}
)

MODEL_VERSION = f"valve-life {app.__version__}"
"""Reported in answers, and part of the key of persisted per-type results."""


def parameter_key(vt: parameters.ValveType) -> str:
    """Key of a parameter set and model version (hex, 64 characters)."""
    text = repr(dataclasses.replace(vt, name="", description="")) + MODEL_VERSION
    return hashlib.sha256(text.encode()).hexdigest()


def flat_parameters(vt: parameters.ValveType) -> dict[str, float | str | None]:
    """Every parameter of ``vt`` as dotted name to SI value."""
    out: dict[str, Any] = {}
    for name in parameters.override_names():
        component, attr = name.split(".", 1)
        value = getattr(getattr(vt, component), attr)
        if isinstance(value, tuple):
            value = ",".join(f"{v:g}" for v in value)
        out[name] = value
    return out


class TypeRegistry:
    """Per-process cache of engine parameter sets and per-type results.

    Parameters
    ----------
    db : Database
        Where type rows live and per-type results are persisted.
    """

    def __init__(self, db: Database) -> None:
        self.db = db
        self._types: dict[str, parameters.ValveType] = {}
        self._derived: dict[tuple[str, str], Any] = {}
        self._locks: dict[tuple[str, str], threading.Lock] = {}
        self._guard = threading.Lock()

    # ----------------------------------------------------------------- types
    def resolve(self, session: Session | None, type_id: str) -> parameters.ValveType:
        """The engine parameter set of ``type_id`` (404 if unknown).

        ``session`` may be None: a miss then opens its own read session.
        """
        cached = self._types.get(type_id)
        if cached is not None:
            return cached
        if session is None:
            with self.db.read() as own:
                return self.resolve(own, type_id)
        row = session.get(ValveTypeRow, type_id)
        if row is None:
            raise ValveTypeNotFound(
                f"Valve type {type_id!r} does not exist; GET /valve-types lists them."
            )
        vt = self._build(session, row, depth=0)
        self._types[type_id] = vt
        return vt

    def _build(
        self, session: Session, row: ValveTypeRow, depth: int
    ) -> parameters.ValveType:
        if depth > 32:
            raise InternalServerError("valve type chain too deep")
        if row.is_preset or row.base_type is None:
            try:
                return parameters.get_preset(row.type_id)
            except InputRangeError:
                raise InternalServerError(
                    f"preset {row.type_id!r} is stored but unknown to the engine"
                ) from None
        base = self.resolve(session, row.base_type)
        return parameters.with_overrides(
            base,
            dict(row.parameter_overrides_si),
            name=row.type_id,
            description=row.description,
        )

    # --------------------------------------------------------- derived values
    def derived(
        self,
        type_id: str,
        vt: parameters.ValveType,
        name: str,
        compute: Callable[[parameters.ValveType], Any],
    ) -> Any:
        """A per-parameter-set result: from memory, else the DB, else computed.

        ``compute`` must return JSON-serialisable data. It runs at most once per
        parameter set and process (concurrent callers wait for the first).
        """
        key = parameter_key(vt)
        hit = self._derived.get((key, name))
        if hit is not None:
            return hit
        with self._guard:
            lock = self._locks.setdefault((key, name), threading.Lock())
        with lock:
            hit = self._derived.get((key, name))
            if hit is not None:
                return hit
            with self.db.read() as session:
                row = session.get(ValveTypeRow, type_id)
                stored = row.derived if row is not None else None
                if (
                    row is not None
                    and row.derived_key == key
                    and stored
                    and name in stored
                ):
                    self._derived[(key, name)] = stored[name]
                    return stored[name]
            value = compute(vt)
            self._persist(type_id, key, name, value)
            self._derived[(key, name)] = value
            return value

    def cached_derived(self, vt: parameters.ValveType, name: str) -> Any:
        """The in-memory result, or None."""
        return self._derived.get((parameter_key(vt), name))

    def _persist(self, type_id: str, key: str, name: str, value: Any) -> None:
        # Best effort: the value is already known in this process; a failed write
        # only means another replica computes it once more.
        try:
            with self.db.write() as session, session.begin():
                row = session.get(ValveTypeRow, type_id)
                if row is None:
                    return
                current = dict(row.derived or {}) if row.derived_key == key else {}
                current[name] = value
                row.derived = current
                row.derived_key = key
        except SQLAlchemyError as exc:
            logger.warning("could not persist %s of %s: %s", name, type_id, exc)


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
    registry: TypeRegistry,
    body: ValveTypeCreate,
    evaluate: Callable[[parameters.ValveType], dict[str, Any]] | None = None,
) -> tuple[ValveTypeRow, bool]:
    """Create a custom type; an identical re-send returns the stored one.

    ``evaluate`` computes the new parameter set's per-type results (threshold,
    erosion rate) before anything is stored: a type the model cannot evaluate is
    a 422 now rather than on every later request, and the results are stored with
    the row, so no replica computes them again. Returns the row and whether it was
    created.
    """
    overrides = dict(body.parameter_overrides_si)
    for key in overrides:
        if key in NOT_OVERRIDABLE:
            msg = "a curve, not a number: it cannot be overridden through the API"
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
    derived = evaluate(candidate) if evaluate is not None else None
    if evaluate is not None:
        refuse_if_failed_when_new(candidate)

    def attempt() -> tuple[ValveTypeRow, bool]:
        with db.write() as session, session.begin():
            existing = session.get(ValveTypeRow, body.type_id)
            if existing is not None:
                return same_as(existing), False
            row = ValveTypeRow(
                type_id=body.type_id,
                base_type=body.base_type,
                description=description,
                is_preset=False,
                parameter_overrides_si=overrides,
                derived=derived,
                derived_key=parameter_key(candidate) if derived is not None else None,
                created_at=utcnow(),
            )
            session.add(row)
        return row, True

    return retry_on_integrity_error(attempt)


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
    registry: TypeRegistry, session: Session, row: ValveTypeRow
) -> dict[str, Any]:
    """The API view of a type row."""
    vt = registry.resolve(session, row.type_id)
    threshold = registry.cached_derived(vt, "threshold")
    if threshold is None and row.derived_key == parameter_key(vt) and row.derived:
        threshold = row.derived.get("threshold")
    return {
        "type_id": row.type_id,
        "base_type": row.base_type,
        "description": row.description,
        "is_preset": row.is_preset,
        "parameter_overrides_si": dict(row.parameter_overrides_si),
        "parameters_si": flat_parameters(vt),
        "initial_clearance_um": vt.pilot.initial_clearance / MICROMETRE,
        "threshold_clearance_um": None
        if threshold is None
        else threshold["threshold_clearance_um"],
        "created_at": row.created_at,
    }


def list_types(registry: TypeRegistry, session: Session) -> list[dict[str, Any]]:
    """Every type, presets first."""
    rows = session.scalars(
        select(ValveTypeRow).order_by(
            ValveTypeRow.is_preset.desc(), ValveTypeRow.type_id
        )
    ).all()
    return [public(registry, session, r) for r in rows]


def get_type(registry: TypeRegistry, session: Session, type_id: str) -> dict[str, Any]:
    """One type (404 if unknown)."""
    row = session.get(ValveTypeRow, type_id)
    if row is None:
        raise ValveTypeNotFound(
            f"Valve type {type_id!r} does not exist; GET /valve-types lists them."
        )
    return public(registry, session, row)
