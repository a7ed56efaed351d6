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

import threading
from typing import Any

from sqlalchemy import Engine, Select, create_engine, event
from sqlalchemy.orm import Session, sessionmaker

WRITE_OPTION = "valve_life_write"
SINGLE_READ_OPTION = "valve_life_single_read"


def normalise_url(url: str) -> str:
    """Use psycopg 3 for a bare ``postgresql://`` URL."""
    if url.startswith("postgresql://"):
        return "postgresql+psycopg://" + url[len("postgresql://") :]
    if url.startswith("postgres://"):
        return "postgresql+psycopg://" + url[len("postgres://") :]
    return url


def make_engine(
    url: str, *, busy_timeout_ms: int = 30_000, pool_size: int = 8
) -> Engine:
    """Create the SQLAlchemy engine for ``url`` with the settings described above."""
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
    return create_engine(
        url, pool_size=pool_size, max_overflow=pool_size, pool_pre_ping=True
    )


def _configure_sqlite(engine: Engine, busy_timeout_ms: int) -> None:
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

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Any) -> None:
        options = connection.get_execution_options()
        if options.get(WRITE_OPTION):
            connection.exec_driver_sql("BEGIN IMMEDIATE")
        elif not options.get(SINGLE_READ_OPTION):
            connection.exec_driver_sql("BEGIN")
        # A single-statement read runs in SQLite's autocommit mode: one SELECT
        # is atomic by itself, and BEGIN/ROLLBACK would only add two statements.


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

    def read(self) -> Session:
        """A session for reads (deferred BEGIN on SQLite)."""
        return self.read_sessions()

    def write(self) -> Session:
        """A session whose transactions start with BEGIN IMMEDIATE on SQLite."""
        return self.write_sessions()

    def single_read(self) -> Any:
        """A connection for ONE read statement (no BEGIN on SQLite)."""
        return self.single_read_engine.connect()

    def dispose(self) -> None:
        """Close every pooled connection."""
        self.engine.dispose()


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

    def __call__(self, **params: Any) -> Any:
        """The column's value in the first row, or None when there is no row."""
        args: Any = params
        if self._order is not None:
            args = tuple(params[name] for name in self._order)
        if self._per_thread:
            connection = getattr(self._local, "connection", None)
            if connection is None:
                fairy = self._engine.raw_connection()
                fairy.detach()
                connection = self._local.connection = fairy
            cursor = connection.cursor()
            try:
                cursor.execute(self._sql, args)
                row = cursor.fetchone()
            finally:
                cursor.close()
            return None if row is None else row[0]
        connection = self._engine.raw_connection()
        try:
            cursor = connection.cursor()
            try:
                cursor.execute(self._sql, args)
                row = cursor.fetchone()
            finally:
                cursor.close()
        finally:
            connection.close()
        return None if row is None else row[0]
