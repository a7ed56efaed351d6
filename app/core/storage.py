"""Storage faults: what they are, and whether the SQLite file is still the one opened.

A fault of the storage (a held lock, a read-only or full disk, an I/O error, an
unreachable server, a database file deleted or replaced under the service) is not
the client's error and not a bug: the answer is a 503 with ``Retry-After`` and one
log line naming the fault, never a 500 with a traceback. :func:`classify` names
the fault of a database exception; :class:`SqliteFile` notices a deleted or
replaced file by its device and inode.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
from dataclasses import dataclass
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DBAPIError

from app.core.errors import AppError, envelope, logger, unexpected_response

RETRY_AFTER_S = 2


class StorageUnavailable(AppError):
    """The database cannot serve the request now (503); retry later."""

    status_code = 503


class DatabaseReplaced(StorageUnavailable):
    """The SQLite file was deleted or replaced while the service had it open."""


# SQLite primary result codes (https://sqlite.org/rescode.html) that are faults
# of the storage, not of the request.
_SQLITE_FAULTS = {
    "SQLITE_BUSY": "the database is locked by another writer",
    "SQLITE_LOCKED": "the database is locked by another writer",
    "SQLITE_READONLY": "the database is read-only",
    "SQLITE_FULL": "the disk is full",
    "SQLITE_IOERR": "an I/O error on the database file",
    "SQLITE_CANTOPEN": "the database file cannot be opened",
    "SQLITE_NOTADB": "the database file is not a database",
    "SQLITE_CORRUPT": "the database file is damaged",
    "SQLITE_PROTOCOL": "the database lock protocol failed",
}

# PostgreSQL SQLSTATE classes and codes that are faults of the storage.
_PG_FAULTS = {
    "55P03": "a lock wait passed lock_timeout",
    "57014": "a statement passed statement_timeout",
    "40001": "a serialisation failure",
    "40P01": "a deadlock",
    "25006": "the database is read-only",
    "53100": "the database server's disk is full",
    "53": "the database server is out of resources",
    "57P": "the database server is shutting down",
    "08": "the database server cannot be reached",
    "58": "the database server reports a system error",
}

# Faults after which a pooled connection may be unusable (or stuck read-only):
# the pool is recycled, so the service recovers by itself when the fault clears.
RECYCLE = frozenset(
    {
        "SQLITE_READONLY",
        "SQLITE_IOERR",
        "SQLITE_CANTOPEN",
        "SQLITE_FULL",
        "SQLITE_NOTADB",
        "SQLITE_CORRUPT",
    }
)


def sqlite_code(exc: BaseException) -> str | None:
    """The primary SQLite result-code name of ``exc`` (``SQLITE_IOERR`` for an
    extended ``SQLITE_IOERR_WRITE``), or None."""
    orig = getattr(exc, "orig", exc)
    if not isinstance(orig, sqlite3.Error):
        return None
    name = getattr(orig, "sqlite_errorname", None)
    if not name:
        text = str(orig).lower()
        if "locked" in text:
            return "SQLITE_BUSY"
        if "readonly" in text or "read-only" in text:
            return "SQLITE_READONLY"
        if "disk" in text and "full" in text:
            return "SQLITE_FULL"
        if "unable to open" in text:
            return "SQLITE_CANTOPEN"
        if "disk i/o" in text:
            return "SQLITE_IOERR"
        return None
    parts = str(name).split("_")
    return "_".join(parts[:2])


def classify(exc: BaseException) -> str | None:
    """What storage fault ``exc`` is (a short phrase), or None if it is not one.

    Parameters
    ----------
    exc : BaseException
        Usually a :class:`sqlalchemy.exc.DBAPIError`.
    """
    from sqlalchemy.exc import DBAPIError, OperationalError

    if isinstance(exc, StorageUnavailable):
        return exc.detail
    code = sqlite_code(exc)
    if code is not None:
        if code in _SQLITE_FAULTS:
            return _SQLITE_FAULTS[code]
        if "no such table" in str(getattr(exc, "orig", exc)):
            return "the database has no schema (run `valve-life db upgrade`)"
        return None
    orig = getattr(exc, "orig", None)
    sqlstate = getattr(orig, "sqlstate", None)
    if sqlstate:
        for prefix in sorted(_PG_FAULTS, key=len, reverse=True):
            if sqlstate.startswith(prefix):
                return _PG_FAULTS[prefix]
        return None
    if isinstance(exc, OperationalError) or (
        isinstance(exc, DBAPIError) and exc.connection_invalidated
    ):
        # psycopg reports a refused or dropped connection without a SQLSTATE.
        return "the database server cannot be reached"
    return None


@dataclass(frozen=True)
class FileState:
    """What :meth:`SqliteFile.state` found."""

    problem: str | None
    free_bytes: int | None


class SqliteFile:
    """The SQLite file the service opened, known by its device and inode.

    Parameters
    ----------
    path : str
        The database file.
    """

    def __init__(self, path: str) -> None:
        self.path = os.path.abspath(path)
        self.reported = False
        self.fault_until = 0.0  # time.monotonic() until which faults are recent
        self.identity: tuple[int, int] | None = self._identity()
        self.companions: dict[str, int] = {}
        """-wal/-shm name -> inode of the file this process has open."""

    def _identity(self) -> tuple[int, int] | None:
        try:
            st = os.stat(self.path)
        except OSError:
            return None
        return st.st_dev, st.st_ino

    def remember(self) -> None:
        """Record the file's identity, if none is recorded yet, and its open
        companions'."""
        if self.identity is None:
            self.identity = self._identity()
        self.companion_problem()

    def problem(self) -> str | None:
        """Why the file is not the one opened (deleted, replaced), or None.

        The main file is compared with the identity recorded when it was first
        opened; the ``-wal`` and ``-shm`` files with the ones this process has
        open (:func:`open_companions`): a log deleted or replaced under the
        service would take every write committed into it with it."""
        now = self._identity()
        if now is None:
            return f"the database file {self.path} was deleted"
        if self.identity is not None and now != self.identity:
            return f"the database file {self.path} was replaced by another file"
        return self.companion_problem()

    def companion_problem(self) -> str | None:
        """Why a ``-wal`` or ``-shm`` this process has open is not the file at
        its name (deleted, renamed away, another inode there), or None.

        Each companion seen open by its name is remembered with its inode for as
        long as the process keeps it open (SQLite itself removes the log when
        its last connection closes: a log no longer open is forgotten)."""
        names = {self.path + suffix for suffix in COMPANION_SUFFIXES}
        files = open_files(os.path.dirname(self.path))
        inodes = {inode for _, inode in files}
        for target, inode in files:
            if target in names:
                self.companions.setdefault(target, inode)
            elif target.endswith(_DELETED) and target[: -len(_DELETED)] in names:
                return (
                    f"the database's {target[: -len(_DELETED)]} was deleted while open"
                )
        for name, inode in list(self.companions.items()):
            if inode not in inodes:
                self.companions.pop(name, None)  # closed: SQLite's own doing
                continue
            try:
                now = os.stat(name).st_ino
            except OSError:
                return f"the database's {name} was deleted while open"
            if now != inode:
                return f"the database's {name} was replaced by another file"
        return None

    def check(self) -> None:
        """Raise :class:`DatabaseReplaced` when the file is not the one opened."""
        problem = self.problem()
        if problem is not None:
            raise DatabaseReplaced(
                f"{problem} while the service had it open; writes are refused. "
                "The open file still holds the data: restore it (for example from "
                f"/proc/{os.getpid()}/fd) and restart the service."
            )

    def state(self, min_free_bytes: int) -> FileState:
        """Identity, access and free space, without touching the database."""
        problem = self.problem()
        free: int | None = None
        if problem is None:
            directory = os.path.dirname(self.path)
            if not os.access(self.path, os.R_OK | os.W_OK) or not os.access(
                directory, os.W_OK
            ):
                problem = f"the database file {self.path} is not writable"
            else:
                free = shutil.disk_usage(directory).free
                if free < min_free_bytes:
                    problem = (
                        f"the disk of {self.path} has {free} bytes free, less than "
                        f"{min_free_bytes}"
                    )
        return FileState(problem, free)


COMPANION_SUFFIXES = ("-wal", "-shm")
"""The files SQLite keeps beside a database in WAL mode."""
_DELETED = " (deleted)"
_FD_DIR = "/proc/self/fd"


def open_files(prefix: str = "/") -> list[tuple[str, int]]:
    """The files under ``prefix`` this process has open: each path (as
    ``/proc/self/fd`` names it,
    `` (deleted)`` appended once unlinked) and inode. Linux; elsewhere none.

    Never opens a file of the database (closing any descriptor of it would drop
    this process's SQLite locks)."""
    found: list[tuple[str, int]] = []
    try:
        fds = os.listdir(_FD_DIR)
    except OSError:
        return found
    for fd in fds:
        try:
            target = os.readlink(f"{_FD_DIR}/{fd}")
            if target.startswith(prefix):  # not the sockets, pipes
                found.append((target, os.fstat(int(fd)).st_ino))
        except (OSError, ValueError):
            continue
    return found


def open_companions(path: str) -> list[tuple[str, int | None]]:
    """The ``-wal`` and ``-shm`` files of ``path`` this process has open by their
    names: each name with the inode of the open file, or None when it was
    deleted."""
    names = {path + suffix for suffix in COMPANION_SUFFIXES}
    found: list[tuple[str, int | None]] = []
    for target, inode in open_files(os.path.dirname(path)):
        if target in names:
            found.append((target, inode))
        elif target.endswith(_DELETED) and target[: -len(_DELETED)] in names:
            found.append((target[: -len(_DELETED)], None))
    return found


def stray_companions(path: str) -> list[str]:
    """The ``-wal`` and ``-shm`` files beside ``path`` (for a missing database:
    the log of a deleted file, which must not be taken over by a new one)."""
    return [path + s for s in COMPANION_SUFFIXES if os.path.exists(path + s)]


def describe(exc: BaseException) -> str:
    """A one-line description of a storage fault for the log."""
    orig: Any = getattr(exc, "orig", None) or exc
    text = " ".join(str(orig).split())
    return f"{type(orig).__name__}: {text[:200]}"


def add_storage_fault_handler(app: FastAPI, retry_after_s: int) -> None:
    """Turn storage faults into a 503 with ``Retry-After`` and one log line.

    A database error that :func:`app.core.storage.classify` names (locked, busy,
    read-only, disk full, I/O error, unreachable, deleted file) is the storage's
    fault: one warning line (no traceback), and the client is told to retry.
    Anything else stays an unexpected error (500, traceback logged once).
    """

    def fault_response(request: Request, exc: Exception) -> JSONResponse:
        what = classify(exc)
        if what is None:
            return unexpected_response(request, exc)
        if not isinstance(exc, StorageUnavailable):
            logger.warning(
                "storage fault on %s %s: %s (%s); answered 503",
                request.method,
                request.url.path,
                what,
                describe(exc),
            )
        detail = (
            exc.detail
            if isinstance(exc, StorageUnavailable)
            else f"The database cannot serve this request now: {what}. Nothing "
            "was changed by it; retry shortly."
        )
        return JSONResponse(
            envelope("StorageUnavailable", detail),
            status_code=503,
            headers={"Retry-After": str(retry_after_s)},
        )

    app.add_exception_handler(DBAPIError, fault_response)
    app.add_exception_handler(StorageUnavailable, fault_response)
