"""Per-application service state: settings, database and caches."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Hashable
from typing import Any

from sqlalchemy import bindparam, select

from app.core.config import Settings
from app.core.db import Database, ScalarRead
from app.models import Valve
from app.services.valve_types import TypeRegistry


class LRU:
    """A small thread-safe LRU map."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._data: OrderedDict[Hashable, Any] = OrderedDict()
        self._lock = threading.Lock()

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
        with self._lock:
            self._data[key] = value
            self._data.move_to_end(key)
            while len(self._data) > self.size:
                self._data.popitem(last=False)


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
        self.answers = LRU(settings.result_cache_size)
        # Every change to a valve or its samples raises its revision, so a stored
        # answer keyed by (valve_id, revision) is current when the revision is.
        self.valve_revision = ScalarRead(
            db.engine,
            select(Valve.__table__.c.revision).where(
                Valve.__table__.c.valve_id == bindparam("valve_id")
            ),
        )
        self.simulations = LRU(32)
