"""Ids in a URL path, read like ids in a body.

A path segment naming a valve or an aircraft is normalised to NFKC before it is
compared (:func:`app.core.identifiers.normalise_identifier`), so a look-alike
spelling finds the stored record. A segment that breaks the identifier rules is
refused unless a row stored before the rules has exactly that id (such rows stay
readable; ``valve-life db check`` lists them).
"""

from __future__ import annotations

from sqlalchemy import select

from app.core.db import Database
from app.core.errors import UnprocessableInput, field_error
from app.core.identifiers import normalise_identifier
from app.models import Aircraft, Valve

PATH_IDS = {"valve_id": Valve.valve_id, "registration": Aircraft.registration}
"""Path parameters holding a client-chosen id, and the column each names."""


def _stored(db: Database, name: str, raw: str) -> bool:
    if "\x00" in raw:  # no database stores a NUL in text (PostgreSQL refuses it)
        return False
    column = PATH_IDS[name]
    with db.read() as session:
        return session.execute(select(column).where(column == raw)).first() is not None


def normalise_path_ids(db: Database, params: dict[str, object]) -> None:
    """Replace each id of ``params`` (a request's path parameters) by its one
    spelling; a 422 naming the parameter for one that has none."""
    for name in PATH_IDS:
        raw = params.get(name)
        if not isinstance(raw, str):
            continue
        try:
            params[name] = normalise_identifier(raw)
        except ValueError as exc:
            if _stored(db, name, raw):
                continue
            raise UnprocessableInput(
                f"Path parameter {name} {raw!r}: {exc}.",
                [field_error(["path", name], str(exc))],
            ) from None
