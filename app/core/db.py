"""Database engine and sessions.

SQLite (the embedded default) is configured for concurrent use, per the SQLAlchemy
pysqlite documentation ("Serializable isolation / Savepoints / Transactional DDL"):
the driver's own transaction handling is switched off and SQLAlchemy emits ``BEGIN``
itself, so that every *write* transaction starts with ``BEGIN IMMEDIATE`` (it takes
the write lock up front; two writers never deadlock on a lock upgrade, and the
busy timeout applies), while reads use a plain deferred ``BEGIN`` and run beside
writers under WAL. Each connection gets ``journal_mode=WAL``, ``busy_timeout``,
``synchronous=FULL`` (an acknowledged write survives power loss) and
``foreign_keys=ON``.

PostgreSQL is reached through psycopg 3 (``postgresql+psycopg://``); its default
READ COMMITTED isolation plus row locks (``SELECT ... FOR UPDATE`` on the valves a
write touches) serialise writers per valve.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from typing import Any
from urllib.parse import quote

from sqlalchemy import Engine, Select, create_engine, event
from sqlalchemy.orm import Session, sessionmaker

from app.core.storage import RECYCLE, SqliteFile, StorageUnavailable, sqlite_code

logger = logging.getLogger("valve_life")

WRITE_OPTION = "valve_life_write"
SINGLE_READ_OPTION = "valve_life_single_read"
FILE_ATTRIBUTE = "valve_life_sqlite_file"
FAULT_WINDOW_S = 5.0
"""Connections opened up to this long after a storage fault are not pooled."""


def normalise_url(url: str) -> str:
    """Use psycopg 3 for a bare ``postgresql://`` URL."""
    if url.startswith("postgresql://"):
        return "postgresql+psycopg://" + url[len("postgresql://") :]
    if url.startswith("postgres://"):
        return "postgresql+psycopg://" + url[len("postgres://") :]
    return url


def make_engine(
    url: str,
    *,
    busy_timeout_ms: int = 5_000,
    pool_size: int = 8,
    lock_timeout_ms: int = 5_000,
    statement_timeout_ms: int = 30_000,
) -> Engine:
    """Create the SQLAlchemy engine for ``url`` with the settings described above.

    An SQLite file is opened read-write but never created (``mode=rw``): a
    missing file is a fault to report, not an empty database to start. On
    PostgreSQL every connection gets ``lock_timeout`` and ``statement_timeout``
    (0: none), so no request waits longer than its client would.
    """
    url = normalise_url(url)
    if url.startswith("sqlite"):
        engine = create_engine(
            url,
            connect_args={
                "timeout": busy_timeout_ms / 1000.0,
                "check_same_thread": False,
            },
            pool_size=pool_size,
            max_overflow=pool_size,
            pool_pre_ping=False,
        )
        _configure_sqlite(engine, busy_timeout_ms)
        return engine
    options = (
        f"-c lock_timeout={int(lock_timeout_ms)} "
        f"-c statement_timeout={int(statement_timeout_ms)}"
    )
    engine = create_engine(
        url,
        pool_size=pool_size,
        max_overflow=pool_size,
        pool_pre_ping=True,
        connect_args={"options": options, "connect_timeout": 5},
    )
    _recycle_on_fault(engine)
    return engine


def sqlite_file(engine: Engine) -> SqliteFile | None:
    """The :class:`SqliteFile` of an SQLite engine on a file, else None."""
    found: SqliteFile | None = getattr(engine, FILE_ATTRIBUTE, None)
    return found


def _recycle_on_fault(engine: Engine) -> None:
    @event.listens_for(engine, "handle_error")
    def _on_error(context: Any) -> None:
        exc = context.original_exception
        if sqlite_code(exc) in RECYCLE:
            # Treated as a disconnect: this connection is dropped and every pooled
            # one is recycled (a connection opened during a read-only or full-disk
            # fault would otherwise stay broken after it clears).
            context.is_disconnect = True
            file = sqlite_file(engine)
            if file is not None:
                file.fault_until = time.monotonic() + FAULT_WINDOW_S


def _configure_sqlite(engine: Engine, busy_timeout_ms: int) -> None:
    database = engine.url.database or ""
    file: SqliteFile | None = None
    if database and database != ":memory:" and not database.startswith("file:"):
        file = SqliteFile(database)
        setattr(engine, FILE_ATTRIBUTE, file)
        target = "file:" + quote(file.path) + "?mode=rw"

        @event.listens_for(engine, "do_connect")
        def _open_rw(_dialect: Any, _record: Any, cargs: Any, cparams: Any) -> None:
            cargs[:] = [target]
            cparams["uri"] = True

    _recycle_on_fault(engine)

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: Any) -> None:
        # Stop pysqlite from emitting its own BEGIN (and COMMIT before DDL).
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        try:
            cursor.execute(f"PRAGMA busy_timeout = {int(busy_timeout_ms)}")
            cursor.execute("PRAGMA journal_mode = WAL")
            cursor.execute("PRAGMA synchronous = FULL")
            cursor.execute("PRAGMA foreign_keys = ON")
        finally:
            cursor.close()
        if file is not None:
            file.remember()
            if file.problem() is not None:
                dbapi_connection.close()
                file.check()
            # SQLite silently opens a file it may not write read-only; a
            # connection opened during (or just after) a storage fault must not
            # outlive it in the pool. (Never probe the file with an open() of our
            # own: closing any descriptor of it drops this process's SQLite locks.)
            _record.info["opened_in_fault"] = time.monotonic() < file.fault_until

        @event.listens_for(engine, "checkin")
        def _on_checkin(_dbapi: Any, record: Any) -> None:
            if record.info.pop("opened_in_fault", False) and record.dbapi_connection:
                record.invalidate()

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Any) -> None:
        options = connection.get_execution_options()
        if options.get(WRITE_OPTION):
            connection.exec_driver_sql("BEGIN IMMEDIATE")
        elif not options.get(SINGLE_READ_OPTION):
            connection.exec_driver_sql("BEGIN")
        # A single-statement read runs in SQLite's autocommit mode: one SELECT
        # is atomic by itself, and BEGIN/ROLLBACK would only add two statements.

    if file is not None:

        @event.listens_for(engine, "commit")
        def _before_commit(connection: Any) -> None:
            # Each write, before COMMIT: is the file still the one opened? A write
            # into a deleted file would be acknowledged and then lost.
            if connection.get_execution_options().get(WRITE_OPTION):
                problem = file.problem()
                if problem is not None:
                    if file.companion_problem() is not None:
                        _rescue_log(connection.connection.dbapi_connection)
                    if not file.reported:
                        file.reported = True
                        logger.error(
                            "DATABASE FILE GONE: %s; refusing writes (the process "
                            "still holds the old file: copy it back from /proc/%d/fd)",
                            problem,
                            os.getpid(),
                        )
                    file.check()


def _rescue_log(dbapi_connection: Any) -> None:
    """Fold a deleted (or replaced) ``-wal`` into the main file, before the
    write that found it is refused.

    The writer's connection still holds the log it wrote (the deleted inode):
    its transaction is rolled back (the write is refused anyway), a ``TRUNCATE``
    checkpoint copies every committed frame into the main file, which survives
    a kill -9, and an empty transaction is begun again for SQLAlchemy to roll
    back. Writers are serialised (``BEGIN IMMEDIATE``), so every write
    acknowledged before this one is in that log."""
    try:
        dbapi_connection.execute("ROLLBACK")
        row = dbapi_connection.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchone()
        dbapi_connection.execute("BEGIN")
    except Exception as exc:
        logger.error("could not fold the log into the database file: %s", exc)
        return
    logger.error(
        "the database's log was deleted or replaced: its committed writes were "
        "copied into the database file (checkpoint %s); writes are refused",
        tuple(row) if row is not None else None,
    )


class Database:
    """The engine plus a read and a write session factory.

    Parameters
    ----------
    engine : Engine
        The engine from :func:`make_engine`.
    """

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self.backend = "sqlite" if engine.dialect.name == "sqlite" else "postgresql"
        self.read_sessions = sessionmaker(bind=engine, expire_on_commit=False)
        write_engine = engine.execution_options(**{WRITE_OPTION: True})
        self.write_sessions = sessionmaker(bind=write_engine, expire_on_commit=False)
        self.single_read_engine = engine.execution_options(**{SINGLE_READ_OPTION: True})
        # The health probe's own pool, made like the engine's (the same creator
        # and connection events: pragmas, file identity): requests holding every
        # pooled connection never make the probe wait for one.
        self._ping_pool = engine.pool.recreate()
        self.schema = SchemaWatch(self._ping_pool.connect)
        event.listen(engine, "commit", self._before_commit)

    def _before_commit(self, connection: Any) -> None:
        if connection.get_execution_options().get(WRITE_OPTION):
            self.schema.check()

    def read(self) -> Session:
        """A session for reads (deferred BEGIN on SQLite)."""
        return self.read_sessions()

    def write(self) -> Session:
        """A session whose transactions start with BEGIN IMMEDIATE on SQLite."""
        return self.write_sessions()

    def single_read(self) -> Any:
        """A connection for ONE read statement (no BEGIN on SQLite)."""
        return self.single_read_engine.connect()

    def ping(self) -> None:
        """``SELECT 1`` on a connection of the probe's own pool (the driver's
        error raised as SQLAlchemy's).

        The health probe never waits for a pooled connection that busy requests
        hold, reuses its connection, and takes no lock (autocommit on SQLite, so
        no transaction; ``SELECT 1`` reads no page).
        """
        try:
            connection = self._ping_pool.connect()
        except Exception as exc:
            raise _wrapped(exc) from exc
        try:
            cursor = connection.cursor()
            try:
                cursor.execute("SELECT 1")
                cursor.fetchone()
            finally:
                cursor.close()
            self.schema.observe(connection)
        except Exception as exc:
            connection.invalidate()
            raise _wrapped(exc) from exc
        finally:
            connection.close()

    def dispose(self) -> None:
        """Close every pooled connection."""
        self._ping_pool.dispose()
        self.engine.dispose()


SCHEMA_CHECK_S = 1.0
"""How often (at most) a write re-reads the schema revision."""


class SchemaWatch:
    """The schema revision the service started on, re-read before writes.

    A newer (or older) code's ``db upgrade`` (or ``downgrade``) run beside a
    serving process changes the tables under it; its writes would then follow
    the wrong schema. The revision is read when the service first writes; then,
    before a write's COMMIT, at most every :data:`SCHEMA_CHECK_S`, and in
    ``/health``; once it moved, every write is refused (503) until a restart.

    Parameters
    ----------
    connect : callable
        A DB-API connection of a pool of its own (the health probe's): the
        revision is never read inside the write's own transaction.
    """

    def __init__(self, connect: Callable[[], Any]) -> None:
        self._connect = connect
        self.started: str | None = None
        self.known = False
        self.moved_to: str | None = None
        self._checked = 0.0

    def _read(self, dbapi_connection: Any) -> str | None:
        cursor = dbapi_connection.cursor()
        try:
            cursor.execute("SELECT version_num FROM alembic_version")
            row = cursor.fetchone()
        except Exception:
            return None  # no Alembic table (a schema built without migrations)
        finally:
            cursor.close()
        return None if row is None else str(row[0])

    def observe(self, dbapi_connection: Any) -> None:
        """Read the revision now; remember it the first time, else compare."""
        revision = self._read(dbapi_connection)
        self._checked = time.monotonic()
        if not self.known:
            self.started, self.known = revision, True
        elif revision != self.started and self.moved_to is None:
            self.moved_to = revision or "none"
            logger.error(
                "DATABASE SCHEMA MOVED from revision %s to %s while serving; "
                "refusing writes until a restart",
                self.started,
                self.moved_to,
            )

    def problem(self) -> str | None:
        """Why writes are refused (the schema moved), or None."""
        if self.moved_to is None:
            return None
        return (
            f"the database schema moved from revision {self.started} to "
            f"{self.moved_to} while the service ran; restart it with the code "
            "of that revision"
        )

    def check(self) -> None:
        """Before a write's COMMIT: raise when the schema moved."""
        if not self.known or time.monotonic() - self._checked >= SCHEMA_CHECK_S:
            connection = self._connect()
            try:
                self.observe(connection)
            finally:
                connection.close()
        problem = self.problem()
        if problem is not None:
            raise StorageUnavailable(f"{problem}; writes are refused.")


class ScalarRead:
    """One integer column of one row, read through the raw DB-API cursor.

    The hot read paths (``GET /valves/{valve_id}``, the memoised remaining life)
    need only a valve's revision to know whether a stored answer still stands.
    Through SQLAlchemy's Connection and Result layers that read cost several times
    the query itself under load (one worker, 32 connections: GET valve 1330 req/s;
    through the DB-API cursor of a pooled connection, 1579 req/s), because every
    layer's Python runs while the event loop wants the GIL. The statement is
    compiled once for the engine's dialect (``?`` for SQLite, ``%(name)s`` for
    psycopg). On SQLite each thread keeps one connection of its own, detached from
    the pool (made by the pool, so with the same pragmas; in autocommit mode, so it
    holds no snapshot between reads); on PostgreSQL the connection comes from and
    returns to the pool. Only for columns whose driver value needs no type
    processing (integers).

    Parameters
    ----------
    engine : Engine
        The engine whose pool and dialect to use.
    statement : Select
        A ``SELECT`` of one integer column with named bind parameters.
    """

    def __init__(self, engine: Engine, statement: Select[Any]) -> None:
        compiled = statement.compile(dialect=engine.dialect)
        self._engine = engine
        self._sql = str(compiled)
        self._order = tuple(compiled.positiontup or ()) if compiled.positional else None
        self._per_thread = engine.dialect.name == "sqlite"
        self._local = threading.local()

    def _raw(self) -> Any:
        try:
            return self._engine.raw_connection()
        except Exception as exc:
            raise _wrapped(exc) from exc

    def __call__(self, **params: Any) -> Any:
        """The column's value in the first row, or None when there is no row."""
        args: Any = params
        if self._order is not None:
            args = tuple(params[name] for name in self._order)
        if self._per_thread:
            connection = getattr(self._local, "connection", None)
            if connection is None:
                fairy = self._raw()
                fairy.detach()
                connection = self._local.connection = fairy
            try:
                cursor = connection.cursor()
                try:
                    cursor.execute(self._sql, args)
                    row = cursor.fetchone()
                finally:
                    cursor.close()
            except Exception as exc:
                # A broken connection is dropped; the next read opens a new one.
                self._local.connection = None
                connection.close()
                raise _wrapped(exc) from exc
            return None if row is None else row[0]
        connection = self._raw()
        try:
            cursor = connection.cursor()
            try:
                cursor.execute(self._sql, args)
                row = cursor.fetchone()
            finally:
                cursor.close()
        except Exception as exc:
            connection.invalidate()
            raise _wrapped(exc) from exc
        finally:
            connection.close()
        return None if row is None else row[0]


def _wrapped(exc: Exception) -> Exception:
    """A DB-API error as SQLAlchemy's (so the 503 handler sees it); others as is."""
    from sqlalchemy.exc import DBAPIError

    if isinstance(exc, DBAPIError) or not type(exc).__module__.startswith(
        ("sqlite3", "psycopg")
    ):
        return exc
    base = next((c for c in type(exc).__mro__ if c.__name__ == "Error"), Exception)
    return DBAPIError.instance(None, None, exc, base)
