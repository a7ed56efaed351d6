"""Health checks."""

from __future__ import annotations

import logging

from sqlalchemy import text
from sqlalchemy.exc import SQLAlchemyError

import app
from app.core.db import Database
from app.services.state import ServiceState

logger = logging.getLogger("valve_life")


def check(db: Database) -> bool:
    """True when the database answers ``SELECT 1``."""
    try:
        with db.engine.connect() as connection:
            connection.execute(text("SELECT 1"))
    except SQLAlchemyError as exc:
        logger.warning("health check failed: %s", type(exc).__name__)
        return False
    return True


def report(state: ServiceState) -> dict[str, str]:
    """The body of a healthy ``GET /health``."""
    return {
        "status": "ok",
        "version": app.__version__,
        "database": state.db.backend,
        "auth": "bearer" if state.settings.api_keys else "open",
    }
