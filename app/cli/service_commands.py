"""Service commands of the ``valve-life`` command line: serve, db."""

from __future__ import annotations

import ipaddress
import os

import typer

db_cli = typer.Typer(help="Database schema (Alembic migrations).", no_args_is_help=True)


def _settings():  # type: ignore[no-untyped-def]
    from app.core.config import get_settings

    return get_settings()


def _migrate(revision: str = "head") -> None:
    from app.core import migrations
    from app.core.db import Database, make_engine
    from app.services.valve_types import ensure_presets

    settings = _settings()
    try:
        migrations.upgrade(settings.database_url, revision, settings.migrations_dir)
    except FileNotFoundError as exc:
        typer.echo(f"valve-life: {exc}", err=True)
        raise typer.Exit(1) from None
    if revision == "head":
        db = Database(make_engine(settings.database_url))
        try:
            ensure_presets(db)
        finally:
            db.dispose()


@db_cli.command("upgrade")
def db_upgrade(
    revision: str = typer.Argument("head", help="Target revision."),
) -> None:
    """Migrate the database (VALVE_LIFE_DATABASE_URL) up to a revision."""
    _migrate(revision)
    typer.echo(f"database at revision {revision}: {_redact(_settings().database_url)}")


@db_cli.command("downgrade")
def db_downgrade(revision: str = typer.Argument(..., help="Target revision.")) -> None:
    """Migrate the database down to a revision ('base' drops everything)."""
    from app.core import migrations

    settings = _settings()
    migrations.downgrade(settings.database_url, revision, settings.migrations_dir)
    typer.echo(f"database at revision {revision}")


@db_cli.command("current")
def db_current() -> None:
    """Print the database's revision and the newest one."""
    from app.core import migrations

    settings = _settings()
    current, head = migrations.current_and_head(
        settings.database_url, settings.migrations_dir
    )
    typer.echo(f"current: {current}  head: {head}")


def _redact(url: str) -> str:
    if "@" in url and "://" in url:
        scheme, rest = url.split("://", 1)
        return f"{scheme}://***@{rest.split('@', 1)[1]}"
    return url


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def serve(
    host: str = typer.Option("127.0.0.1", help="Address to bind."),
    port: int = typer.Option(8000, help="Port to bind."),
    workers: int = typer.Option(1, min=1, help="Worker processes."),
    threads: int | None = typer.Option(
        None, min=1, help="Threads per worker for sync routes (VALVE_LIFE_THREADS)."
    ),
    insecure: bool = typer.Option(
        False, help="Allow a non-loopback address without API keys (writes open)."
    ),
    access_log: bool = typer.Option(False, help="Log every request."),
    migrate: bool = typer.Option(True, help="Apply migrations before serving."),
) -> None:
    """Migrate the database, then serve the API (docs at /docs)."""
    import uvicorn

    if threads is not None:
        os.environ["VALVE_LIFE_THREADS"] = str(threads)
    os.environ.setdefault("VALVE_LIFE_WARM_UP", "true")
    settings = _settings()
    if not settings.api_keys:
        if not is_loopback(host) and not insecure:
            typer.echo(
                f"refusing to bind {host}: no VALVE_LIFE_API_KEYS are set, so anyone "
                "could write. Set keys, bind 127.0.0.1, or pass --insecure.",
                err=True,
            )
            raise typer.Exit(2)
        typer.echo(
            "WARNING: no VALVE_LIFE_API_KEYS set: the service runs OPEN (writes "
            "need no key).",
            err=True,
        )
    else:
        typer.echo(f"writes need a bearer key ({len(settings.api_keys)} configured)")
    if migrate:
        _migrate("head")
    typer.echo(
        f"valve-life on http://{host}:{port} (docs /docs), database "
        f"{_redact(settings.database_url)}, {workers} worker(s)"
    )
    uvicorn.run(
        "app.main:create_app",
        factory=True,
        host=host,
        port=port,
        workers=workers,
        access_log=access_log,
        log_level="info",
        timeout_graceful_shutdown=10,
    )


def register(cli: typer.Typer) -> None:
    """Add the service commands to ``cli``."""
    cli.command("serve")(serve)
    cli.add_typer(db_cli, name="db")
