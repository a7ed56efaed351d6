"""Retry a write transaction that lost a race on a unique key."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from sqlalchemy.exc import IntegrityError

T = TypeVar("T")


def retry_on_integrity_error(attempt: Callable[[], T], tries: int = 3) -> T:
    """Run ``attempt`` again when a concurrent writer inserted the same key first.

    On PostgreSQL (READ COMMITTED) two requests creating the same id can both see
    it missing; the second insert then fails on the primary key. Running the
    transaction again sees the committed row and answers as for a re-send (no-op or
    409). On SQLite, BEGIN IMMEDIATE serialises writers, so this never triggers.
    """
    for i in range(tries):
        try:
            return attempt()
        except IntegrityError:
            if i == tries - 1:
                raise
    raise AssertionError("unreachable")  # pragma: no cover


LOCK_CONFLICTS = frozenset({"40P01", "40001"})
"""SQLSTATEs of a transaction that lost a lock race: deadlock detected,
serialization failure (PostgreSQL)."""


def lost_lock_race(exc: BaseException) -> bool:
    """Whether ``exc`` is a deadlock or serialization failure (PostgreSQL)."""
    orig = getattr(exc, "orig", None)
    return getattr(orig, "sqlstate", None) in LOCK_CONFLICTS


def retry_on_lock_conflict(
    attempt: Callable[[], T], tries: int = 4, base_delay_s: float = 0.02
) -> T:
    """Run a write transaction again when PostgreSQL aborted it to break a
    deadlock (or a serialization failure).

    Two writes that lock an aircraft's row and its valves' rows in different
    orders (an aircraft counter reading moves every valve on it; a removal or a
    valve counter reading locks the valve, then its aircraft) can deadlock;
    PostgreSQL then aborts one of them after ``deadlock_timeout``. Nothing of it
    was stored, so it runs again (after a short, jittered pause) and answers as
    if it had come second: both writes succeed, or the second is the 409 its
    records' rules give. At most ``tries`` runs; then the 503 of the fault.

    Parameters
    ----------
    attempt : callable
        Runs the whole transaction (it opens its own session).
    tries : int
        Most runs.
    base_delay_s : float
        Pause before the second run, doubled each time (plus up to as much
        again at random). [s]
    """
    import random
    import time

    from sqlalchemy.exc import DBAPIError

    for i in range(tries):
        try:
            return attempt()
        except DBAPIError as exc:
            if not lost_lock_race(exc) or i == tries - 1:
                raise
        delay = base_delay_s * 2**i
        time.sleep(delay + random.uniform(0.0, delay))
    raise AssertionError("unreachable")  # pragma: no cover
