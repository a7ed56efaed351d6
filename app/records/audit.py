"""The audit trail: one append-only row per write (who, when, request id, what).

Rows are written in the write's own transaction, so a write and its audit row
commit together or not at all. The database refuses UPDATE and DELETE on the
table (triggers of the fleet-records migration).
"""

from __future__ import annotations

from datetime import datetime
from typing import Any, Protocol

from sqlalchemy import insert, select
from sqlalchemy.orm import Session

from app.models import AuditEvent
from app.models.base import utcnow


class Who(Protocol):
    """What the audit needs of an actor (app.api.deps.Actor)."""

    name: str
    request_id: str


def _jsonable(value: Any) -> Any:
    if isinstance(value, datetime):
        return value.isoformat()
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def record(
    session: Session,
    who: Who | None,
    action: str,
    resource_type: str,
    resource_id: str,
    *,
    valve_id: str | None = None,
    changes: dict[str, Any] | None = None,
) -> None:
    """Append one audit row in the session's transaction."""
    session.execute(
        insert(AuditEvent.__table__),
        [
            {
                "at": utcnow(),
                "key_name": who.name if who is not None else "internal",
                "request_id": who.request_id if who is not None else None,
                "action": action,
                "resource_type": resource_type,
                "resource_id": resource_id,
                "valve_id": valve_id,
                "changes": None if changes is None else _jsonable(changes),
            }
        ],
    )


def public(row: Any) -> dict[str, Any]:
    """The API view of an audit row."""
    return {
        "id": row.id,
        "at": row.at,
        "key_name": row.key_name,
        "request_id": row.request_id,
        "action": row.action,
        "resource_type": row.resource_type,
        "resource_id": row.resource_id,
        "valve_id": row.valve_id,
        "changes": row.changes,
    }


def list_events(
    session: Session,
    *,
    resource_type: str | None,
    resource_id: str | None,
    valve_id: str | None,
    since: datetime | None,
    until: datetime | None,
    limit: int,
    offset: int,
) -> dict[str, Any]:
    """Audit rows, oldest first, filtered by resource and time."""
    query = select(AuditEvent)
    if resource_type is not None:
        query = query.where(AuditEvent.resource_type == resource_type)
    if resource_id is not None:
        query = query.where(AuditEvent.resource_id == resource_id)
    if valve_id is not None:
        query = query.where(AuditEvent.valve_id == valve_id)
    if since is not None:
        query = query.where(AuditEvent.at >= since)
    if until is not None:
        query = query.where(AuditEvent.at <= until)
    rows = session.scalars(query.order_by(AuditEvent.id).limit(limit).offset(offset))
    data = [public(r) for r in rows]
    return {"data": data, "count": len(data), "limit": limit, "offset": offset}
