"""Service commands of the ``valve-life`` command line: serve, db."""

from __future__ import annotations

import ipaddress
import os
from typing import Any

import typer

db_cli = typer.Typer(help="Database schema (Alembic migrations).", no_args_is_help=True)


def _settings():  # type: ignore[no-untyped-def]
    from app.core.config import get_settings

    return get_settings()


def _settings_cache_clear() -> None:
    from app.core.config import get_settings

    get_settings.cache_clear()


def _fail(message: str) -> typer.Exit:
    typer.echo(f"valve-life: {message}", err=True)
    return typer.Exit(1)


def _migrate(revision: str = "head") -> None:
    from alembic.util.exc import CommandError
    from sqlalchemy.exc import SQLAlchemyError

    from app.core import migrations
    from app.core.db import Database, make_engine
    from app.core.storage import stray_companions
    from app.records.valve_types import ensure_presets

    settings = _settings()
    where = _redact(settings.database_url)
    path = migrations.sqlite_path(settings.database_url)
    if path is not None and not os.path.exists(path):
        stray = stray_companions(os.path.abspath(path))
        if stray:
            raise _fail(
                f"no database file at {os.path.abspath(path)}, but {stray} are "
                "there: the write-ahead log of a deleted database, holding its "
                "last writes. Restore the database file beside them (or move "
                "them away to start an empty database); nothing was created."
            )
    try:
        if revision == "head":
            status = migrations.schema_status(
                settings.database_url, settings.migrations_dir
            )
            if status.relation == "newer":
                raise _fail(status.line(where))
    except FileNotFoundError:
        pass  # a new SQLite file: the upgrade creates it
    except SQLAlchemyError as exc:
        raise _fail(f"cannot read the database {where}: {_one_line(exc)}") from None
    try:
        migrations.upgrade(settings.database_url, revision, settings.migrations_dir)
    except FileNotFoundError as exc:
        raise _fail(str(exc)) from None
    except CommandError as exc:
        raise _fail(f"cannot migrate the database {where}: {exc}") from None
    except SQLAlchemyError as exc:
        raise _fail(f"cannot migrate the database {where}: {_one_line(exc)}") from None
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
    from app.core import first_run, migrations

    _migrate(revision)
    path = migrations.sqlite_path(_settings().database_url)
    if path is not None:
        first_run.write_marker(path)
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


@db_cli.command("check")
def db_check() -> None:
    """List stored records that break the service's rules (identifiers and the
    records' rules), with what to do (exit status 1 when there are any)."""
    from app.core.db import Database, make_engine
    from app.records import record_checks
    from app.records.identifier_check import check_identifiers

    settings = _settings()
    db = Database(make_engine(settings.database_url))
    try:
        with db.read() as session:
            findings = [f.line() for f in check_identifiers(session)]
            records = [f.line() for f in record_checks.findings(session)]
    finally:
        db.dispose()
    findings += records
    for line in findings:
        typer.echo(line)
    typer.echo(
        f"{len(findings)} finding(s) in {_redact(settings.database_url)} "
        f"({len(records)} record(s) break the records' rules)"
    )
    if findings:
        raise typer.Exit(1)


@db_cli.command("backup")
def db_backup(
    file: str = typer.Argument(..., help="The backup file to write (a new file)."),
    force: bool = typer.Option(False, help="Replace FILE if it exists."),
) -> None:
    """Back up the SQLite database while the service runs (SQLite's online
    backup API); for PostgreSQL, print how to use pg_dump."""
    from app.core import backup, migrations

    settings = _settings()
    path = migrations.sqlite_path(settings.database_url)
    if path is None:
        typer.echo(backup.PG_DUMP_GUIDANCE)
        raise typer.Exit(2)
    try:
        done = backup.backup_sqlite(os.path.abspath(path), file, overwrite=force)
    except backup.BackupError as exc:
        raise _fail(str(exc)) from None
    typer.echo(
        f"backed up {os.path.abspath(path)} to {done.path} ({done.pages} pages, "
        f"{done.bytes} bytes, integrity ok). Restore it with the service "
        f"stopped: valve-life db restore {done.path}"
    )


@db_cli.command("restore")
def db_restore(
    file: str = typer.Argument(..., help="A backup file from `valve-life db backup`."),
    yes: bool = typer.Option(
        False, "--yes", help="Replace the database that is there (stop the service)."
    ),
) -> None:
    """Replace the SQLite database with a backup (with the service stopped)."""
    from app.core import backup, first_run, migrations

    settings = _settings()
    path = migrations.sqlite_path(settings.database_url)
    if path is None:
        typer.echo(backup.PG_DUMP_GUIDANCE)
        raise typer.Exit(2)
    path = os.path.abspath(path)
    if os.path.exists(path) and not yes:
        raise _fail(
            f"{path} exists; stop the service and pass --yes to replace it with {file}"
        )
    try:
        done = backup.restore_sqlite(file, path)
    except backup.BackupError as exc:
        raise _fail(str(exc)) from None
    first_run.write_marker(path)
    typer.echo(f"restored {file} into {done.path} ({done.pages} pages)")


def _one_line(exc: BaseException) -> str:
    orig = getattr(exc, "orig", None) or exc
    return " ".join(str(orig).split())[:300]


def _check_database(create: bool, migrate: bool) -> None:
    """Before serving: the database exists (or is created) and its schema fits.

    Plain ``serve`` never creates a database: a missing SQLite file (deleted, or
    never created) is said in one line, not replaced by an empty one.
    """
    from sqlalchemy.exc import SQLAlchemyError

    from app.core import first_run, migrations

    settings = _settings()
    url = settings.database_url
    where = _redact(url)
    path = migrations.sqlite_path(url)
    if path is not None and not os.path.exists(path):
        if not create:
            raise _fail(
                f"no database file at {os.path.abspath(path)} (deleted, moved, or "
                "never created). Restore it, or create an empty one with "
                "`valve-life db upgrade` or `valve-life serve --create`."
            )
        marker = first_run.marker_path(path)
        if os.path.exists(marker):
            raise _fail(
                f"no database file at {os.path.abspath(path)}, but one was created "
                f"there before ({marker} says when): it was deleted or moved. "
                "Restore it (or its backup: `valve-life db backup`); to start an "
                "EMPTY database on purpose, delete that marker file first."
            )
        _migrate("head")
        first_run.write_marker(path)
        return
    if path is not None and create:
        # created before markers existed: mark it, so --create never replaces it
        first_run.write_marker(path)
    try:
        status = migrations.schema_status(url, settings.migrations_dir)
    except FileNotFoundError as exc:
        raise _fail(str(exc)) from None
    except SQLAlchemyError as exc:
        raise _fail(f"cannot read the database {where}: {_one_line(exc)}") from None
    if status.relation == "newer":
        raise _fail(status.line(where))
    if status.relation == "empty" and not create:
        raise _fail(status.line(where))
    if status.relation == "older" and not migrate:
        raise _fail(status.line(where) + " (--no-migrate was given)")
    if status.relation == "empty" and not migrate:
        raise _fail(status.line(where) + " (--no-migrate was given)")
    if status.relation == "older":
        typer.echo(f"migrating: {status.line(where)}")
    if migrate:
        _migrate("head")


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
    migrate: bool = typer.Option(
        True, help="Apply migrations before serving (else only check the revision)."
    ),
    create: bool = typer.Option(
        False,
        help="Create the database on the first start (else refuse); never over a "
        "deleted one (its first-run marker stays) nor beside a stray -wal/-shm.",
    ),
    max_header_bytes: int | None = typer.Option(
        None, help="Largest request headers, else 431 (VALVE_LIFE_MAX_HEADER_BYTES)."
    ),
    max_headers: int | None = typer.Option(
        None, help="Most request headers, else 431 (VALVE_LIFE_MAX_HEADERS)."
    ),
    header_timeout: float | None = typer.Option(
        None, help="Seconds to send the headers (VALVE_LIFE_HEADER_TIMEOUT_S)."
    ),
    body_timeout: float | None = typer.Option(
        None, help="Seconds to send a body, else 408 (VALVE_LIFE_BODY_TIMEOUT_S)."
    ),
    keep_alive_timeout: float | None = typer.Option(
        None, help="Idle keep-alive seconds (VALVE_LIFE_KEEP_ALIVE_TIMEOUT_S)."
    ),
    max_connections: int | None = typer.Option(
        None, help="Open connections per worker (VALVE_LIFE_MAX_CONNECTIONS)."
    ),
    max_requests: int | None = typer.Option(
        None,
        help="Requests in progress per worker, else 503 "
        "(VALVE_LIFE_MAX_CONCURRENT_REQUESTS).",
    ),
    max_writes: int | None = typer.Option(
        None, help="Concurrent writes per worker (VALVE_LIFE_MAX_CONCURRENT_WRITES)."
    ),
    cache_bytes: int | None = typer.Option(
        None, help="Memory of the answer caches (VALVE_LIFE_RESULT_CACHE_BYTES)."
    ),
    worker_healthcheck_timeout: int = typer.Option(
        60,
        min=1,
        help="Seconds a worker process may take to start or to answer the "
        "supervisor's health check before it is restarted (with --workers > 1).",
    ),
) -> None:
    """Check (and migrate) the database, then serve the API (docs at /docs)."""
    import uvicorn

    options = {
        "THREADS": threads,
        "MAX_HEADER_BYTES": max_header_bytes,
        "MAX_HEADERS": max_headers,
        "HEADER_TIMEOUT_S": header_timeout,
        "BODY_TIMEOUT_S": body_timeout,
        "KEEP_ALIVE_TIMEOUT_S": keep_alive_timeout,
        "MAX_CONNECTIONS": max_connections,
        "MAX_CONCURRENT_REQUESTS": max_requests,
        "MAX_CONCURRENT_WRITES": max_writes,
        "RESULT_CACHE_BYTES": cache_bytes,
    }
    for name, value in options.items():
        if value is not None:
            # The environment carries them to every worker process.
            os.environ[f"VALVE_LIFE_{name}"] = str(value)
    if access_log:
        os.environ["VALVE_LIFE_ACCESS_LOG"] = "true"
    _settings_cache_clear()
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
    _check_database(create, migrate)
    typer.echo(
        f"valve-life on http://{host}:{port} (docs /docs), database "
        f"{_redact(settings.database_url)}, {workers} worker(s)"
    )
    from app.core import worker_supervisor
    from app.core.request_log import log_config

    server: dict[str, Any] = {
        "app": "app.main:create_app",
        "factory": True,
        "host": host,
        "port": port,
        "workers": workers,
        # the access line is the service's own (request id, secrets redacted)
        "access_log": False,
        "log_config": log_config(settings.request_log_format),
        "log_level": "info",
        "timeout_graceful_shutdown": 10,
        # h11, not httptools: h11 bounds the request line plus headers.
        "http": "app.core.protocol:BoundedH11Protocol",
        "h11_max_incomplete_event_size": settings.max_header_bytes,
        "timeout_keep_alive": settings.keep_alive_timeout_s,
        "limit_concurrency": settings.max_connections,
        # uvicorn's default of 5 s restarts a worker that is still importing
        # numpy/scipy on a loaded host, again and again: the service never starts.
        "timeout_worker_healthcheck": worker_healthcheck_timeout,
    }
    directory = _share_metrics(workers)
    if directory is not None and workers > 1:
        # uvicorn's supervisor, marking each gone worker's metric files dead
        worker_supervisor.run(directory, **server)
    else:
        uvicorn.run(**server)


def _share_metrics(workers: int) -> str | None:
    """The workers' metrics directory (Prometheus multi-process mode), emptied:
    PROMETHEUS_MULTIPROC_DIR if set, else a new one for several workers (None
    for one worker without it: its metrics stay in its memory)."""
    import tempfile

    from app.core import worker_supervisor
    from app.core.metrics import MULTIPROC_ENV

    directory = os.environ.get(MULTIPROC_ENV)
    if directory:
        worker_supervisor.clean(directory)
    elif workers > 1:
        directory = tempfile.mkdtemp(prefix="valve-life-metrics-")
        os.environ[MULTIPROC_ENV] = directory
    return directory or None


def register(cli: typer.Typer) -> None:
    """Add the service commands to ``cli``."""
    cli.command("serve")(serve)
    cli.add_typer(db_cli, name="db")
