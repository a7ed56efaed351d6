"""Health checks."""

from __future__ import annotations

import logging

from sqlalchemy.exc import SQLAlchemyError

import app
from app.core.db import Database, sqlite_file
from app.core.storage import StorageUnavailable, classify
from app.records.state import ServiceState

logger = logging.getLogger("valve_life")


def problem(db: Database, min_free_bytes: int = 0) -> str | None:
    """Why the database cannot serve now, or None when it can.

    On SQLite: the file is still the one opened (device and inode), readable and
    writable, with at least ``min_free_bytes`` free on its disk, and answers
    ``SELECT 1`` in autocommit mode through the probe's own pool
    (:meth:`Database.ping`): no transaction, so never the write lock, and no
    wait for a connection that requests hold (a held write lock and the writers
    waiting for it do not stall the probe). On PostgreSQL: ``SELECT 1``, also
    through the probe's own pool.
    """
    file = sqlite_file(db.engine)
    if file is not None:
        found = file.state(min_free_bytes).problem
        if found is not None:
            return found
    try:
        db.ping()
    except (SQLAlchemyError, StorageUnavailable) as exc:
        return classify(exc) or type(exc).__name__
    return db.schema.problem()


def check(db: Database) -> bool:
    """True when the database answers (see :func:`problem`)."""
    found = problem(db)
    if found is not None:
        logger.warning("health check failed: %s", found)
    return found is None


def report(state: ServiceState) -> dict[str, str]:
    """The body of a healthy ``GET /health``."""
    return {
        "status": "ok",
        "version": app.__version__,
        "database": state.db.backend,
        "auth": "bearer" if state.settings.api_keys else "open",
    }
