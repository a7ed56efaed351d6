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

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import create_engine, pool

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


def upgrade(
    url: str, revision: str = "head", configured_dir: str | None = None
) -> None:
    """Migrate the database at ``url`` up to ``revision``."""
    command.upgrade(alembic_config(url, configured_dir), revision)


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
