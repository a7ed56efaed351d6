"""Backups of the SQLite database, taken while the service runs, and restores.

:func:`backup_sqlite` copies the database page by page through SQLite's online
backup API (``sqlite3.Connection.backup``): a consistent snapshot even while the
service writes (the copy restarts on its own when a write lands mid-way), with
the committed contents of the ``-wal`` folded in, into one self-contained file;
then it checks the copy (``PRAGMA integrity_check``). :func:`restore_sqlite`
copies a backup into the database path the same way, with the service stopped.

PostgreSQL is backed up with its own tools (:data:`PG_DUMP_GUIDANCE`).
"""

from __future__ import annotations

import os
import sqlite3
from dataclasses import dataclass

PAGES_PER_STEP = 1024
"""Pages copied per step of the online backup (writers run between steps)."""

PG_DUMP_GUIDANCE = """\
PostgreSQL: back up with pg_dump, a consistent snapshot while the service runs:

    pg_dump --format=custom --file=valve-life.dump "$DATABASE_URL"

(DATABASE_URL without SQLAlchemy's '+psycopg': postgresql://user@host:5432/db).
Restore into an empty database, with the service stopped:

    pg_restore --clean --if-exists --no-owner --dbname="$DATABASE_URL" valve-life.dump

then start it; `valve-life db current` shows the restored schema revision."""


class BackupError(Exception):
    """A backup or restore could not be made (the message says why)."""


@dataclass(frozen=True)
class BackupResult:
    """What a backup or restore copied."""

    path: str
    pages: int
    bytes: int


def _check(path: str) -> None:
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
        (result,) = db.execute("PRAGMA integrity_check").fetchone()
    if result != "ok":
        raise BackupError(f"the copy {path} failed its integrity check: {result}")


def _copy(source: str, target: str) -> int:
    pages = 0

    def progress(_status: int, remaining: int, total: int) -> None:
        nonlocal pages
        pages = total

    src = sqlite3.connect(f"file:{source}?mode=ro", uri=True)
    try:
        dst = sqlite3.connect(target)
        try:
            src.backup(dst, pages=PAGES_PER_STEP, progress=progress)
            dst.execute("PRAGMA journal_mode = DELETE")  # one self-contained file
        finally:
            dst.close()
    finally:
        src.close()
    return pages


def backup_sqlite(
    database: str, target: str, *, overwrite: bool = False
) -> BackupResult:
    """Copy the live SQLite ``database`` into the new file ``target``.

    Parameters
    ----------
    database : str
        The service's database file (it may be in use).
    target : str
        The backup file; it must not exist unless ``overwrite``.
    overwrite : bool
        Replace an existing ``target``.
    """
    if not os.path.exists(database):
        raise BackupError(f"no database file at {database}")
    if os.path.exists(target) and not overwrite:
        raise BackupError(f"{target} exists; choose a new file (or --force)")
    partial = target + ".partial"
    for leftover in (partial, partial + "-journal"):
        if os.path.exists(leftover):
            os.unlink(leftover)
    try:
        pages = _copy(database, partial)
        _check(partial)
    except sqlite3.Error as exc:
        raise BackupError(f"the backup failed: {exc}") from None
    os.replace(partial, target)
    return BackupResult(target, pages, os.path.getsize(target))


def restore_sqlite(backup: str, database: str) -> BackupResult:
    """Copy the backup file ``backup`` into ``database`` (the service stopped).

    The database file is written through SQLite (its ``-wal`` and ``-shm``
    included, so nothing of the old log survives); a missing database file is
    created.
    """
    if not os.path.exists(backup):
        raise BackupError(f"no backup file at {backup}")
    try:
        _check(backup)
        pages = _copy(backup, database)
    except sqlite3.Error as exc:
        raise BackupError(f"the restore failed: {exc}") from None
    return BackupResult(database, pages, os.path.getsize(database))
