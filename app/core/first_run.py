"""The first-run marker of an SQLite database: ``--create`` makes a database only
where none was ever made.

``valve-life serve --create`` (the Dockerfile's and ``scripts/serve``'s start)
creates the database when its file is missing, which is right on the first
start and wrong after the file was deleted: an empty database would come up in
its place, silently. So creating it also writes a marker beside it
(``<file>.created``, the time and the path); a missing file with a marker is a
deleted database, and the start is refused until it is restored or the marker
is removed on purpose.
"""

from __future__ import annotations

import os
from datetime import UTC, datetime

MARKER_SUFFIX = ".created"


def marker_path(database: str) -> str:
    """The marker of the database file ``database``."""
    return os.path.abspath(database) + MARKER_SUFFIX


def write_marker(database: str) -> None:
    """Mark ``database`` as created (kept if already there)."""
    marker = marker_path(database)
    if os.path.exists(marker):
        return
    stamp = datetime.now(UTC).isoformat(timespec="seconds")
    with open(marker, "w", encoding="utf-8") as f:
        f.write(
            f"valve-life database {os.path.abspath(database)} created {stamp}.\n"
            "While this file exists, `valve-life serve --create` refuses to start "
            "an empty database in place of a missing one.\n"
        )
