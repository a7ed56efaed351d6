"""Apply the Alembic migrations from code (``valve-life db upgrade``, tests).

Where the migrations are: the top-level ``migrations/`` of the repository (the
layout the project follows, as polar's ``server/migrations``). An editable or
source install finds it next to the ``app`` package. A wheel does not carry it
(``pyproject.toml`` packages only ``engine`` and ``app``), so an installed
deployment points ``VALVE_LIFE_MIGRATIONS_DIR`` at its copy, as the Dockerfile
does; ``./migrations`` in the working directory is the last resort. If none is
found the command says where it looked.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from alembic.util.exc import CommandError
from sqlalchemy import create_engine, pool, text

import app
from app.core.db import normalise_url


def candidate_dirs(configured: str | None = None) -> list[Path]:
    """Where the migrations may be, in order."""
    out = []
    if configured:
        out.append(Path(configured))
    out.append(Path(app.__file__).resolve().parent.parent / "migrations")
    out.append(Path.cwd() / "migrations")
    return out


def migrations_dir(configured: str | None = None) -> Path:
    """The migrations directory (holding ``env.py``)."""
    tried = candidate_dirs(configured)
    for path in tried:
        if (path / "env.py").is_file() and (path / "versions").is_dir():
            return path
    raise FileNotFoundError(
        "No Alembic migrations found (looked in "
        + ", ".join(str(p) for p in tried)
        + "); set VALVE_LIFE_MIGRATIONS_DIR to the repository's migrations/ directory."
    )


def alembic_config(url: str, configured_dir: str | None = None) -> Config:
    """An Alembic configuration for ``url`` without an ini file."""
    cfg = Config()
    cfg.set_main_option("script_location", str(migrations_dir(configured_dir)))
    cfg.attributes["sqlalchemy.url"] = normalise_url(url)
    cfg.attributes["configure_logger"] = False
    return cfg


MIGRATION_LOCK_KEY = 0x76616C76  # "valv": the advisory-lock key on PostgreSQL


def upgrade(
    url: str, revision: str = "head", configured_dir: str | None = None
) -> None:
    """Migrate the database at ``url`` up to ``revision``.

    Safe to run concurrently: on PostgreSQL the migration holds a session-level
    advisory lock, on SQLite an exclusive ``flock`` on ``<file>.migrate-lock``; a
    second ``db upgrade`` waits for the first and then finds nothing to do.
    """
    with migration_lock(url):
        command.upgrade(alembic_config(url, configured_dir), revision)


def sqlite_path(url: str) -> str | None:
    """The file of an ``sqlite:///`` URL (None for memory or another backend)."""
    url = normalise_url(url)
    if not url.startswith("sqlite:///"):
        return None
    path = url[len("sqlite:///") :].split("?", 1)[0]
    return None if path in ("", ":memory:") or path.startswith("file:") else path


@contextlib.contextmanager
def migration_lock(url: str) -> Iterator[None]:
    """Hold the lock that serialises migrations of one database."""
    path = sqlite_path(url)
    if path is not None:
        fd = os.open(path + ".migrate-lock", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            os.close(fd)
        return
    if not normalise_url(url).startswith("postgresql"):
        yield
        return
    engine = create_engine(normalise_url(url), poolclass=pool.NullPool)
    try:
        with engine.connect() as connection:
            connection.execute(
                text("SELECT pg_advisory_lock(:k)"), {"k": MIGRATION_LOCK_KEY}
            )
            connection.commit()
            try:
                yield
            finally:
                connection.execute(
                    text("SELECT pg_advisory_unlock(:k)"), {"k": MIGRATION_LOCK_KEY}
                )
                connection.commit()
    finally:
        engine.dispose()


@dataclass(frozen=True)
class SchemaStatus:
    """The database's schema revision against the code's.

    ``relation`` is ``"current"``, ``"older"`` (migrations to apply), ``"newer"``
    (a revision this code does not know: written by a newer valve-life) or
    ``"empty"`` (no valve-life schema at all).
    """

    current: str | None
    head: str
    relation: str

    def line(self, where: str) -> str:
        """One line for the operator."""
        if self.relation == "newer":
            return (
                f"the database {where} is at schema revision {self.current}, which "
                f"this valve-life ({app.__version__}, newest revision {self.head}) "
                "does not know: it was migrated by a newer version. Run that "
                "version, or restore a backup made for this one."
            )
        if self.relation == "older":
            return (
                f"the database {where} is at schema revision {self.current}, older "
                f"than this code's {self.head}: run `valve-life db upgrade`."
            )
        if self.relation == "empty":
            return (
                f"the database {where} has no valve-life schema: create it with "
                "`valve-life db upgrade` (or `valve-life serve --create`)."
            )
        return f"the database {where} is at schema revision {self.current} (current)."


def schema_status(url: str, configured_dir: str | None = None) -> SchemaStatus:
    """Compare the database's revision with the code's (reads only)."""
    cfg = alembic_config(url, configured_dir)
    script = ScriptDirectory.from_config(cfg)
    head = script.get_current_head()
    assert head is not None
    path = sqlite_path(url)
    if path is not None and not os.path.exists(path):
        raise FileNotFoundError(path)
    engine = create_engine(normalise_url(url), poolclass=pool.NullPool)
    try:
        with engine.connect() as connection:
            current = MigrationContext.configure(connection).get_current_revision()
    finally:
        engine.dispose()
    if current is None:
        return SchemaStatus(None, head, "empty")
    if current == head:
        return SchemaStatus(current, head, "current")
    try:
        known = script.get_revision(current)
    except CommandError:
        known = None
    return SchemaStatus(current, head, "older" if known is not None else "newer")


def downgrade(url: str, revision: str, configured_dir: str | None = None) -> None:
    """Migrate the database at ``url`` down to ``revision``."""
    command.downgrade(alembic_config(url, configured_dir), revision)


def check(url: str, configured_dir: str | None = None) -> None:
    """Raise if the models and the migrations differ (``alembic check``)."""
    command.check(alembic_config(url, configured_dir))


def current_and_head(
    url: str, configured_dir: str | None = None
) -> tuple[str | None, str | None]:
    """The database's revision and the newest one."""
    cfg = alembic_config(url, configured_dir)
    head = ScriptDirectory.from_config(cfg).get_current_head()
    engine = create_engine(normalise_url(url), poolclass=pool.NullPool)
    try:
        with engine.connect() as connection:
            current = MigrationContext.configure(connection).get_current_revision()
    finally:
        engine.dispose()
    return current, head
