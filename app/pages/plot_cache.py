"""The caches of the pictures and what they are keyed by: the valve and type a
picture draws, its revision and its type population's revision.

What depends only on a valve type and a clearance (the new valve's pulse
response and static curve, the erosion-rate curve) is kept per parameter set;
a rendered valve plot is kept per ``(valve_id, revision)``, which grows with every
change to the valve or its samples, so a cached picture is never stale.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable, Hashable
from typing import Any, TypeVar

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.models import OilSample, Valve
from app.prognosis import inputs
from app.records.state import LRU, ServiceState

_T = TypeVar("_T")


class _Caches:
    def __init__(self, max_bytes: int) -> None:
        self.images = LRU(256, max_bytes)


_CACHES: weakref.WeakKeyDictionary[ServiceState, _Caches] = weakref.WeakKeyDictionary()


_CACHES_LOCK = threading.Lock()


_PER_TYPE = LRU(512)
"""Process-wide: keys start with :func:`parameter_key` of the type (which covers
the model version), so an entry is valid for any application and database."""


def _caches(state: ServiceState) -> _Caches:
    with _CACHES_LOCK:
        c = _CACHES.get(state)
        if c is None:
            c = _CACHES[state] = _Caches(state.settings.result_cache_bytes)
        return c


def _per_type(key: Hashable, compute: Callable[[], Any]) -> Any:
    """A value computed once per key (a parameter set and its inputs)."""
    hit = _PER_TYPE.get(key)
    if hit is not None:
        return hit
    value = compute()
    _PER_TYPE.put(key, value)
    return value


def _cached_image(
    state: ServiceState, key: Hashable, render: Callable[[], bytes]
) -> bytes:
    c = _caches(state)
    hit = c.images.get(key)
    if hit is not None:
        return bytes(hit)

    def render_and_store() -> bytes:
        image = render()
        c.images.put(key, image)
        return image

    # Concurrent requests for the same picture and revision share one render.
    image: bytes = state.flights.run(("image", key), render_and_store)
    return image


# ------------------------------------------------------------------- helpers
def _subject(valve: Valve) -> str:
    return f"valve {valve.valve_id} ({valve.valve_type})"


def _has_samples(session: Session, valve_id: str) -> bool:
    """Whether the valve has an oil sample that is not voided."""
    table = OilSample.__table__
    query = (
        select(table.c.sample_id)
        .where(table.c.valve_id == valve_id, table.c.voided_at.is_(None))
        .limit(1)
    )
    return session.execute(query).first() is not None


def _render_key(kind: str, valve: Valve, fmt: str, *extra: Hashable) -> Hashable:
    return ("valve", kind, valve.valve_id, valve.revision, fmt, *extra)


def _population_revision(session: Session, valve: Valve) -> int:
    """The valve's type's population revision (pictures drawn with the fleet
    prior or the posterior key on it as well as on the valve's revision)."""
    row = inputs.read_valve(session.connection(), valve.valve_id)
    return int(row.population_revision)
