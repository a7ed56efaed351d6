"""The valve type registry: presets, custom types, and what depends only on the
parameter set.

A type's engine parameter set (:class:`engine.parameters.ValveType`) is built once
per process from its row (a preset by name, a custom type as its base plus
overrides) and kept: types are immutable once created. What depends only on the
parameter set (the eq 24 threshold, the dynamic erosion rate) is computed at most
once per parameter set and process, and persisted on the type's row under a key
of the parameter set and model version, so other replicas (and restarts) read it
instead of recomputing.

A new custom type's tables take tens of seconds (the threshold distribution), so
``POST /valve-types`` stores the type as ``computing`` and a background thread
computes them; the type row holds the status and a lease that the computing
thread renews, so when a process dies another replica (or the restarted process)
takes the computation over. The presets' tables ship with the package
(``app/data/preset_tables.json``, written by ``scripts/generate_preset_tables.py``).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import logging
import threading
from collections.abc import Callable, Mapping
from datetime import timedelta
from importlib import resources
from typing import Any, Protocol

from sqlalchemy import or_, select, update
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session

import app
from app.core.db import Database
from app.core.errors import (
    AppError,
    InternalServerError,
    TypeNotReady,
    UnprocessableInput,
    ValveTypeNotFound,
    field_error,
)
from app.core.storage import describe
from app.models import ValveType as ValveTypeRow
from app.models.base import utcnow
from app.records import type_progress
from engine import parameters
from engine.exceptions import InputRangeError
from engine.threshold_distribution import ThresholdDistribution

logger = logging.getLogger("valve_life")


LEASE_S = 30.0
"""Seconds a computing replica's claim on a type lasts without renewal."""


RETRY_AFTER_S = 5
"""``Retry-After`` of a 503 for a type still computing. [s]"""


DISTRIBUTION = "threshold_distribution"
"""Name of the stored threshold distribution among a type's derived results."""


MODEL_VERSION = f"valve-life {app.__version__}"
"""Reported in answers, and part of the key of persisted per-type results."""


def parameter_key(vt: parameters.ValveType) -> str:
    """Key of a parameter set and model version (hex, 64 characters).

    A frozen parameter set's key never changes, so it is kept per object (the
    registry hands out the same object per type): the hot paths ask for it
    several times per answer."""
    hit = _KEYS.get(id(vt))
    if hit is not None and hit[0] is vt:
        return hit[1]
    text = repr(dataclasses.replace(vt, name="", description="")) + MODEL_VERSION
    key = hashlib.sha256(text.encode()).hexdigest()
    if len(_KEYS) >= _KEYS_HELD:
        _KEYS.clear()
    _KEYS[id(vt)] = (vt, key)  # the object held: its id is not reused
    return key


_KEYS: dict[int, tuple[parameters.ValveType, str]] = {}
"""Parameter keys by the id of their (frozen) parameter set."""


_KEYS_HELD = 256
"""Most parameter sets whose keys are kept."""


def flat_parameters(vt: parameters.ValveType) -> dict[str, float | str | None]:
    """Every parameter of ``vt`` as dotted name to SI value."""
    out: dict[str, Any] = {}
    for name in parameters.override_names():
        component, attr = name.split(".", 1)
        value = getattr(getattr(vt, component), attr)
        if isinstance(value, tuple):
            value = ",".join(v if isinstance(v, str) else f"{v:g}" for v in value)
        out[name] = value
    return out


PRESET_TABLES = "preset_tables.json"
"""The presets' tables shipped in ``app/data`` (by parameter key)."""


@functools.cache
def shipped_tables() -> Mapping[str, Mapping[str, Any]]:
    """The shipped per-type results of the presets, by parameter key."""
    path = resources.files("app") / "data" / PRESET_TABLES
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}
    return {entry["key"]: entry["derived"] for entry in data["presets"].values()}


class Evaluate(Protocol):
    """Computes a type's slow tables, reporting its progress to ``progress``."""

    def __call__(
        self, vt: parameters.ValveType, *, progress: type_progress.Report | None = None
    ) -> dict[str, Any]: ...


class TypeRegistry:
    """Per-process cache of engine parameter sets and per-type results.

    Parameters
    ----------
    db : Database
        Where type rows live and per-type results are persisted.
    evaluate : callable, optional
        Computes a new type's tables (``app.prognosis.thresholds.evaluate_new_type``);
        raising an :class:`AppError` marks the type ``failed`` with its detail.
    lease_s : float, optional
        How long a computing claim lasts without renewal. [s]
    """

    def __init__(
        self, db: Database, evaluate: Evaluate | None = None, lease_s: float = LEASE_S
    ) -> None:
        self.db = db
        self.evaluate = evaluate
        self.lease_s = lease_s
        self._ready: set[str] = set(parameters.PRESETS)
        self._running: dict[str, threading.Thread] = {}
        self._types: dict[str, parameters.ValveType] = {}
        self._derived: dict[tuple[str, str], Any] = {}
        self._locks: dict[tuple[str, str], threading.Lock] = {}
        self._guard = threading.Lock()
        self._roots: dict[str, str] = {}
        self._distributions: dict[str, ThresholdDistribution | None] = {}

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
        try:
            return parameters.with_overrides(
                base,
                dict(row.parameter_overrides_si),
                name=row.type_id,
                description=row.description,
            )
        except InputRangeError as exc:
            # stored before the model checked physical ranges
            msg = (
                f"stored with {exc.name} = {exc.value!r}, outside the model's range: "
                f"expected {exc.allowed}"
            )
            raise UnprocessableInput(
                f"Valve type {row.type_id!r} is {msg}. Types are immutable: create a "
                "corrected type and move its valves to it.",
                [field_error(["type_id"], msg)],
            ) from None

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
        shipped = shipped_tables().get(key)
        if shipped is not None and name in shipped:
            self._derived[(key, name)] = shipped[name]
            return shipped[name]
        self.require_ready(type_id)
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

    def root_preset(self, type_id: str) -> str:
        """The preset a type is built on (itself for a preset)."""
        hit = self._roots.get(type_id)
        if hit is not None:
            return hit
        seen = type_id
        with self.db.read() as session:
            for _ in range(64):
                row = session.get(ValveTypeRow, seen)
                if row is None or row.is_preset or row.base_type is None:
                    break
                seen = row.base_type
        self._roots[type_id] = seen
        return seen

    def distribution(
        self, type_id: str, vt: parameters.ValveType
    ) -> ThresholdDistribution | None:
        """The type's stored threshold distribution (None when it has none: the
        Monte Carlo then uses a normal spread around the threshold)."""
        key = parameter_key(vt)
        if key in self._distributions:
            return self._distributions[key]
        data = self._derived.get((key, DISTRIBUTION))
        if data is None:
            data = shipped_tables().get(key, {}).get(DISTRIBUTION)
        if data is None:
            with self.db.read() as session:
                row = session.get(ValveTypeRow, type_id)
                if row is not None and row.derived_key == key and row.derived:
                    data = row.derived.get(DISTRIBUTION)
        dist = None if data is None else ThresholdDistribution.from_dict(data)
        self._distributions[key] = dist
        return dist

    # ------------------------------------------------ background computation
    def require_ready(self, type_id: str) -> None:
        """Return if the type's tables are ready; 503 while computing (taking
        over an expired computation), 422 if it failed."""
        if type_id in self._ready:
            return
        with self.db.read() as session:
            row = session.get(ValveTypeRow, type_id)
            if row is None:
                raise ValveTypeNotFound(
                    f"Valve type {type_id!r} does not exist; GET /valve-types "
                    "lists them."
                )
            status, reason, lease = row.status, row.status_reason, row.lease_until
        if status == "ready":
            self._ready.add(type_id)
            return
        if status == "failed":
            msg = (
                f"valve type {type_id!r} failed when its tables were computed: {reason}"
            )
            raise UnprocessableInput(
                f"{msg}. Create a corrected type.", [field_error(["valve_type"], msg)]
            )
        if lease is None or lease < utcnow():
            self.resume(type_id)  # left by a process that died
        raise TypeNotReady(
            f"Valve type {type_id!r} is still computing its tables (threshold "
            "distribution, erosion rate), which takes up to a minute after it is "
            f"created; retry in {RETRY_AFTER_S} s. GET /valve-types/{type_id} shows "
            "its status.",
            [field_error(["valve_type"], "computing")],
            retry_after_s=RETRY_AFTER_S,
        )

    def resume(self, type_id: str) -> bool:
        """Claim a computing type whose lease expired (or was never taken) and
        compute it here; True when this process took it."""
        now = utcnow()
        with self._guard:
            running = self._running.get(type_id)
            if running is not None and running.is_alive():
                return False
        try:
            with self.db.write() as session, session.begin():
                claimed = session.execute(
                    update(ValveTypeRow)
                    .where(
                        ValveTypeRow.type_id == type_id,
                        ValveTypeRow.status == "computing",
                        or_(
                            ValveTypeRow.lease_until.is_(None),
                            ValveTypeRow.lease_until < now,
                        ),
                    )
                    .values(
                        lease_until=now + timedelta(seconds=self.lease_s),
                        progress=None,  # a taken-over computation starts again
                    )
                ).rowcount
        except SQLAlchemyError as exc:
            logger.warning("could not claim valve type %s: %s", type_id, exc)
            return False
        if claimed != 1:
            return False
        self.start(type_id)
        return True

    def recover(self) -> list[str]:
        """Take over every computing type whose lease expired (at start-up: a
        process that died while computing leaves its types so)."""
        with self.db.read() as session:
            ids = list(
                session.scalars(
                    select(ValveTypeRow.type_id).where(
                        ValveTypeRow.status == "computing"
                    )
                )
            )
        return [t for t in ids if self.resume(t)]

    def start(self, type_id: str) -> threading.Thread:
        """Compute a claimed type's tables in a background thread."""
        thread = threading.Thread(
            target=self._compute, args=(type_id,), name=f"type-{type_id}", daemon=True
        )
        with self._guard:
            self._running[type_id] = thread
        thread.start()
        return thread

    def _renew(self, type_id: str, stop: threading.Event) -> None:
        while not stop.wait(self.lease_s / 3.0):
            try:
                with self.db.write() as session, session.begin():
                    session.execute(
                        update(ValveTypeRow)
                        .where(
                            ValveTypeRow.type_id == type_id,
                            ValveTypeRow.status == "computing",
                        )
                        .values(lease_until=utcnow() + timedelta(seconds=self.lease_s))
                    )
            except SQLAlchemyError as exc:  # the next renewal tries again
                logger.warning("could not renew the lease of %s: %s", type_id, exc)

    def _compute(self, type_id: str) -> None:
        stop = threading.Event()
        renewer = threading.Thread(
            target=self._renew, args=(type_id, stop), daemon=True
        )
        renewer.start()
        derived: dict[str, Any] | None = None
        key: str | None = None
        status, reason = "failed", "internal error"
        try:
            vt = self.resolve(None, type_id)
            key = parameter_key(vt)
            if self.evaluate is None:
                raise InternalServerError("no evaluator configured")
            report = type_progress.ProgressWriter(self.db, type_id)
            derived = self.evaluate(vt, progress=report)
            status, reason = "ready", None
        except AppError as exc:
            reason = exc.detail
        except Exception as exc:  # a background thread must record, not die
            logger.exception("computing valve type %s failed", type_id)
            reason = f"{type(exc).__name__}: {exc}"
        finally:
            stop.set()
        try:
            with self.db.write() as session, session.begin():
                row = session.get(ValveTypeRow, type_id)
                if row is not None and row.status == "computing":
                    row.status = status
                    row.status_reason = reason
                    row.lease_until = None
                    row.progress = None
                    if derived is not None and key is not None:
                        kept = dict(row.derived or {}) if row.derived_key == key else {}
                        row.derived = {**kept, **derived}
                        row.derived_key = key
            if derived is not None and key is not None:
                for name, value in derived.items():
                    self._derived[(key, name)] = value
        except SQLAlchemyError as exc:
            # the lease runs out and another replica computes it again
            logger.warning("could not store the tables of %s: %s", type_id, exc)

    def wait(self, type_id: str, timeout: float | None = None) -> None:
        """Wait for this process's computation of a type, if any (tests, CLI)."""
        thread = self._running.get(type_id)
        if thread is not None:
            thread.join(timeout)

    def running(self) -> int:
        """How many type computations this process runs now."""
        with self._guard:
            return sum(1 for t in self._running.values() if t.is_alive())

    def wait_all(self, timeout: float | None = None) -> None:
        """Wait for every computation this process started (tests: before the
        database goes, so no background thread outlives it)."""
        with self._guard:
            threads = list(self._running.values())
        for thread in threads:
            thread.join(timeout)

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
            logger.warning(
                "could not persist %s of %s: %s", name, type_id, describe(exc)
            )
