"""Per-application service state: settings, database and caches."""

from __future__ import annotations

import sys
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterator
from contextlib import contextmanager
from typing import Any

from sqlalchemy import bindparam, select

from app.core.config import Settings
from app.core.db import Database, ScalarRead
from app.core.errors import BatchesBusy
from app.models import Valve
from app.records.population import ANSWER_REVISION
from app.records.type_registry import TypeRegistry

_FLOAT_BYTES = sys.getsizeof(0.0)


_LEAVES = frozenset({int, float, bool, type(None), str, bytes})
"""Types whose size is their own (a dict's or answer's most common entries)."""


def approximate_bytes(value: Any, depth: int = 0) -> int:
    """Memory a cached value holds, roughly (exact for ``bytes``). [bytes]"""
    if type(value) in _LEAVES or isinstance(value, bytes | bytearray | str):
        return sys.getsizeof(value)
    size = sys.getsizeof(value)
    if depth > 6:
        return size
    if isinstance(value, dict):
        for k, v in value.items():
            size += approximate_bytes(k, depth + 1) + approximate_bytes(v, depth + 1)
        return size
    if isinstance(value, list | tuple) and value and type(value[0]) is float:
        # a series of numbers (a simulated response): a float's size each
        return size + len(value) * _FLOAT_BYTES
    if isinstance(value, list | tuple | set | frozenset):
        return size + sum(approximate_bytes(v, depth + 1) for v in value)
    return size


class LRU:
    """A small thread-safe LRU map, bounded in entries and (optionally) bytes.

    Parameters
    ----------
    size : int
        Most entries.
    max_bytes : int, optional
        Most memory the values may hold (:func:`approximate_bytes`); a value
        larger than a quarter of it is not stored. [bytes]
    """

    def __init__(self, size: int, max_bytes: int | None = None) -> None:
        self.size = size
        self.max_bytes = max_bytes
        self.bytes = 0
        self._data: OrderedDict[Hashable, Any] = OrderedDict()
        self._sizes: dict[Hashable, int] = {}
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._data)

    def get(self, key: Hashable) -> Any:
        """The value, or None."""
        with self._lock:
            value = self._data.get(key)
            if value is not None:
                self._data.move_to_end(key)
            return value

    def put(self, key: Hashable, value: Any) -> None:
        """Store a value, evicting the oldest beyond the size."""
        if self.size <= 0:
            return
        n = approximate_bytes(value) if self.max_bytes is not None else 0
        if self.max_bytes is not None and n > self.max_bytes // 4:
            return
        with self._lock:
            self.bytes -= self._sizes.pop(key, 0)
            self._data[key] = value
            self._data.move_to_end(key)
            self._sizes[key] = n
            self.bytes += n
            while len(self._data) > self.size or (
                self.max_bytes is not None and self.bytes > self.max_bytes
            ):
                old, _ = self._data.popitem(last=False)
                self.bytes -= self._sizes.pop(old, 0)


class SingleFlight:
    """One computation per key at a time: concurrent callers share its result.

    Eight requests for the same picture of the same revision run one render; the
    other seven wait for it (the key holds the revision, so a newer revision
    starts its own).
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._running: dict[Hashable, tuple[threading.Event, list[Any]]] = {}

    def run(self, key: Hashable, compute: Callable[[], Any]) -> Any:
        """``compute()``, or the result of the same key's computation in flight."""
        with self._lock:
            running = self._running.get(key)
            leader = running is None
            if running is None:
                running = self._running[key] = (threading.Event(), [])
        done, box = running
        if not leader:
            done.wait()
            if box and box[0] == "ok":
                return box[1]
            return compute()  # the leader failed: compute (and fail) on our own
        try:
            value = compute()
            box[:] = ["ok", value]
            return value
        finally:
            with self._lock:
                self._running.pop(key, None)
            done.set()


class ServiceState:
    """What the services share within one application instance.

    Parameters
    ----------
    settings : Settings
        The settings.
    db : Database
        The database.
    """

    def __init__(self, settings: Settings, db: Database) -> None:
        self.settings = settings
        self.db = db
        self.types = TypeRegistry(db, lease_s=settings.type_lease_s)
        # Bounded in bytes too: distinct query values (at_flight_cycles) must not
        # grow the process without limit.
        self.answers = LRU(settings.result_cache_size, settings.result_cache_bytes)
        # Every change to a valve or its samples raises its revision, so a stored
        # answer keyed by (valve_id, revision) is current when the revision is.
        self.valve_revision = ScalarRead(
            db.engine,
            select(Valve.__table__.c.revision).where(
                Valve.__table__.c.valve_id == bindparam("valve_id")
            ),
        )
        # The answers that depend on the type's fleet prior key on this one: the
        # valve's revision and its type's population revision, in one read.
        self.answer_revision = ScalarRead(db.engine, ANSWER_REVISION)
        self.simulations = LRU(32, settings.result_cache_bytes // 4)
        self.health_limiter: Any = None
        self.render_limiter: Any = None
        self.flights = SingleFlight()
        # aircraft-duty tables computing in this process (app.records.aircraft_duty)
        self.duty_jobs: dict[Hashable, threading.Thread] = {}
        self.duty_lock = threading.Lock()
        # batches read and stored at once (their parsed rows are what a request
        # holds in memory): see batch_slot
        self._batch_slots = threading.BoundedSemaphore(settings.max_concurrent_batches)
        # set once the start-up warm-up loaded the presets' tables (/health is
        # 503 "warming" until then)
        self.warm = threading.Event()

    @contextmanager
    def batch_slot(self) -> Iterator[None]:
        """Hold one of the worker's batch slots while a batch is read and stored.

        Raises
        ------
        BatchesBusy
            If none frees within ``settings.batch_wait_s`` (503, ``Retry-After``).
        """
        s = self.settings
        if not self._batch_slots.acquire(timeout=s.batch_wait_s):
            raise BatchesBusy(
                f"this worker is reading {s.max_concurrent_batches} other batches "
                f"and none finished within {s.batch_wait_s:g} s; the batch was not "
                "read: send it again shortly.",
                s.retry_after_s,
            )
        try:
            yield
        finally:
            self._batch_slots.release()

    def gauges(self) -> dict[tuple[str, str], float]:
        """The scraped metrics of this process (app.core.metrics)."""
        with self.duty_lock:
            duty = sum(1 for t in self.duty_jobs.values() if t.is_alive())
        return {
            ("cache_entries", "answers"): float(len(self.answers)),
            ("cache_bytes", "answers"): float(self.answers.bytes),
            ("cache_entries", "simulations"): float(len(self.simulations)),
            ("cache_bytes", "simulations"): float(self.simulations.bytes),
            ("background_jobs", "type_tables"): float(self.types.running()),
            ("background_jobs", "aircraft_duty_tables"): float(duty),
            ("background_jobs", "warm_up"): 0.0 if self.warm.is_set() else 1.0,
        }
