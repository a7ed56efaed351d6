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
