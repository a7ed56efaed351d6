"""Shared fixtures: databases built by the migrations, on SQLite and PostgreSQL.

PostgreSQL: the session starts a throwaway server itself. It finds
``/usr/lib/postgresql/*/bin/initdb`` and ``pg_ctl`` (``scripts/test`` installs the
Debian package when missing), runs ``initdb`` into a fresh temporary directory (as
the ``postgres`` OS user when the tests run as root, since PostgreSQL refuses to
run as root), starts it on 127.0.0.1 on a free port with its socket in that
directory and ``fsync=off`` for speed, and stops it at the end of the session.
When ``CI=true`` and the server cannot start, the PostgreSQL tests FAIL; they are
never silently skipped there.

Isolation: the schema is built once per backend by ``alembic upgrade head`` into a
template; every test gets its own copy (a file copy on SQLite, ``CREATE DATABASE
... TEMPLATE`` on PostgreSQL), so a test sees real commits, real ``BEGIN
IMMEDIATE`` and real constraint checks, and nothing leaks between tests.
"""

from __future__ import annotations

import copy
import glob
import itertools
import os
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from tests import kernels

IS_CI = os.environ.get("CI", "").lower() == "true"
_counter = itertools.count()


def pytest_configure(config: pytest.Config) -> None:
    """Load (or compile once) the engine's compiled code before any worker starts.

    In the controlling process (the only one without ``-n``), so that numba's
    on-disk cache is in place when the pytest-xdist workers import the engine:
    each then loads the machine code instead of compiling it again.
    """
    if not hasattr(config, "workerinput"):
        from engine import compiled

        compiled.warm_up()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class PostgresServer:
    """A throwaway PostgreSQL cluster on 127.0.0.1."""

    def __init__(self) -> None:
        initdbs = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
        if not initdbs:
            raise RuntimeError(
                "PostgreSQL server binaries not found (/usr/lib/postgresql/*/bin); "
                "install the Debian package 'postgresql' (scripts/test does)."
            )
        self.bindir = Path(initdbs[-1]).parent
        self.root = Path(tempfile.mkdtemp(prefix="valve-life-pg-"))
        self.data = self.root / "data"
        self.log = self.root / "server.log"
        self.port = _free_port()
        self.prefix: list[str] = []
        if os.geteuid() == 0:
            self.prefix = ["runuser", "-u", "postgres", "--"]
            os.chmod(self.root, 0o755)
            shutil.chown(self.root, "postgres", "postgres")

    def _run(self, *args: str) -> None:
        subprocess.run(
            [*self.prefix, *args],
            check=True,
            capture_output=True,
            text=True,
            timeout=120,
        )

    def start(self) -> None:
        """initdb and start; raise with the server log on failure."""
        try:
            self._run(
                str(self.bindir / "initdb"),
                "-D",
                str(self.data),
                "-U",
                "postgres",
                "--auth=trust",
                "-E",
                "UTF8",
                "--no-sync",
            )
            options = (
                f"-k {self.root} -p {self.port} -c listen_addresses=127.0.0.1 "
                "-c fsync=off -c synchronous_commit=off -c full_page_writes=off "
                "-c max_connections=200"
            )
            self._run(
                str(self.bindir / "pg_ctl"),
                "-D",
                str(self.data),
                "-l",
                str(self.log),
                "-o",
                options,
                "-w",
                "-t",
                "60",
                "start",
            )
        except subprocess.CalledProcessError as exc:
            log = self.log.read_text() if self.log.exists() else ""
            raise RuntimeError(
                f"PostgreSQL did not start: {exc.stderr or exc.stdout}\n{log}"
            ) from exc

    def stop(self) -> None:
        """Stop the server and delete its files."""
        try:
            self._run(
                str(self.bindir / "pg_ctl"), "-D", str(self.data), "-m", "fast", "stop"
            )
        except (subprocess.CalledProcessError, subprocess.TimeoutExpired):
            pass
        shutil.rmtree(self.root, ignore_errors=True)

    def url(self, database: str) -> str:
        """SQLAlchemy URL of a database on this server."""
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{database}"

    def admin(self, sql: str) -> None:
        """Run one statement on the maintenance database (autocommit)."""
        import psycopg

        with psycopg.connect(
            host="127.0.0.1",
            port=self.port,
            user="postgres",
            dbname="postgres",
            autocommit=True,
        ) as conn:
            conn.execute(sql)


@pytest.fixture(autouse=True)
def _environment_restored() -> Iterator[None]:
    """Each test leaves the process environment as it found it: ``valve-life
    serve`` run in process (CliRunner) exports its settings and the metrics
    directory for its workers, which would leak into the next test of this
    worker (e.g. Prometheus multi-process mode)."""
    before = dict(os.environ)
    yield
    if os.environ != before:
        os.environ.clear()
        os.environ.update(before)


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[PostgresServer]:
    """The session's PostgreSQL server (FAILS under CI=true if it cannot start)."""
    try:
        server = PostgresServer()
        server.start()
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as exc:
        if IS_CI:
            pytest.fail(f"PostgreSQL is required under CI=true: {exc}")
        pytest.skip(f"PostgreSQL unavailable (set CI=true to make this fail): {exc}")
    try:
        yield server
    finally:
        server.stop()


def _migrate(url: str) -> None:
    from app.core import migrations

    migrations.upgrade(url, "head")


@pytest.fixture(scope="session")
def sqlite_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A SQLite file migrated to head, copied for each test."""
    path = tmp_path_factory.mktemp("sqlite-template") / "template.db"
    _migrate(f"sqlite:///{path}")
    return path


@pytest.fixture(scope="session")
def postgres_template(postgres_server: PostgresServer) -> str:
    """A PostgreSQL database migrated to head, used as a template."""
    postgres_server.admin("CREATE DATABASE vl_template")
    _migrate(postgres_server.url("vl_template"))
    return "vl_template"


@pytest.fixture(params=["sqlite", "postgresql"])
def backend(request: pytest.FixtureRequest) -> str:
    """Each database test runs on both backends."""
    return str(request.param)


@pytest.fixture
def db_url(
    backend: str, request: pytest.FixtureRequest, tmp_path: Path
) -> Iterator[str]:
    """A fresh, migrated database for one test."""
    if backend == "sqlite":
        template: Path = request.getfixturevalue("sqlite_template")
        target = tmp_path / "test.db"
        shutil.copyfile(template, target)
        yield f"sqlite:///{target}"
        return
    server: PostgresServer = request.getfixturevalue("postgres_server")
    tmpl: str = request.getfixturevalue("postgres_template")
    name = f"t_{os.getpid()}_{next(_counter)}"
    server.admin(f"CREATE DATABASE {name} TEMPLATE {tmpl}")
    try:
        yield server.url(name)
    finally:
        server.admin(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")


@pytest.fixture
def empty_db_url(
    backend: str, request: pytest.FixtureRequest, tmp_path: Path
) -> Iterator[str]:
    """An empty database (no schema) for migration tests."""
    if backend == "sqlite":
        yield f"sqlite:///{tmp_path / 'empty.db'}"
        return
    server: PostgresServer = request.getfixturevalue("postgres_server")
    name = f"e_{os.getpid()}_{next(_counter)}"
    server.admin(f"CREATE DATABASE {name}")
    try:
        yield server.url(name)
    finally:
        server.admin(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")


@pytest.fixture(scope="session")
def openapi_document(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The OpenAPI document the app builds, built once per test process.

    It is a function of the code alone (the routes and schemas are module-level;
    no setting changes it: ``tests/app/test_openapi_document.py`` checks that
    apps built with different settings give this very document). Building it
    takes about 0.4 CPU-seconds per app, so ``make_client`` hands each test's app
    a copy of it instead of building it again at start-up.
    """
    from app.core.config import Settings
    from app.main import create_app

    url = f"sqlite:///{tmp_path_factory.mktemp('openapi') / 'unused.db'}"
    return create_app(Settings(database_url=url)).openapi()


@pytest.fixture
def make_client(
    db_url: str, openapi_document: dict[str, Any]
) -> Iterator[Callable[..., Any]]:
    """Build a TestClient on the test's database: ``make_client(api_keys=...)``.

    The app is built afresh for each client (its own engine, caches, metrics and
    background workers); only its OpenAPI document is the process's shared one
    (a deep copy, set before start-up, which then does not build it again).
    """
    from fastapi.testclient import TestClient

    from app.core.config import Settings
    from app.main import create_app

    clients: list[Any] = []

    def make(raise_server_exceptions: bool = True, **overrides: Any) -> Any:
        settings = Settings(database_url=db_url, **overrides)
        application = create_app(settings)
        application.openapi_schema = copy.deepcopy(openapi_document)
        client = TestClient(
            application, raise_server_exceptions=raise_server_exceptions
        )
        client.__enter__()
        clients.append(client)
        return client

    yield make
    from app.records import aircraft_duty

    for c in clients:
        # the background computations (types, aircraft duties) end before the
        # database goes: none may outlive its test with connections open
        service = c.app.state.service
        service.types.wait_all(timeout=300)
        aircraft_duty.wait(service, timeout=300)
        c.__exit__(None, None, None)
    _release_apps()


def _release_apps() -> None:
    """Let the finished tests' apps be garbage: FastAPI's callable-classification
    caches (``lru_cache`` of 4096 entries in ``fastapi.dependencies.models``) hold
    each app's route closures, hence the whole app (about 16,000 objects and
    3.5 MB): a worker would keep every app of its few hundred tests and the
    cyclic GC scan them all, ever slower. Clearing only costs re-classifying a
    callable on its next call."""
    from fastapi.dependencies import models

    for name in (
        "_is_gen_callable_cached",
        "_is_async_gen_callable_cached",
        "_is_coroutine_callable_cached",
    ):
        cached = getattr(models, name, None)
        if cached is not None:
            cached.cache_clear()


@pytest.fixture
def client(make_client: Callable[..., Any]) -> Any:
    """A client of an open service (no API keys) on a fresh database."""
    return make_client()


def wait_for(predicate: Callable[[], bool], timeout: float = 30.0) -> None:
    """Poll until ``predicate()`` or fail."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError("condition not met in time")


# Figures that tests record for the end-of-run summary (fuzz cases, batches, kills):
# they travel in each report's user_properties, so that under pytest-xdist the
# controller, which prints the summary, receives them from the workers. These hooks
# live in the top conftest because the controller collects nothing below it.
FIGURES: list[str] = []


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    """Collect the figures of each finished test."""
    if report.when == "call":
        FIGURES.extend(str(v) for k, v in report.user_properties if k == "figure")


def pytest_terminal_summary(terminalreporter: Any) -> None:
    """Print the recorded figures."""
    if FIGURES:
        terminalreporter.section("reliability figures")
        for line in FIGURES:
            terminalreporter.write_line(line)


def _start_rank(module_items: list[pytest.Item]) -> int:
    """When a test module starts under pytest-xdist: the long ones first.

    ``--dist loadscope --no-loadscope-reorder`` (pyproject's addopts) hands the
    workers whole modules in collection order, each worker taking the next one as
    it frees. A long module handed out last keeps one worker busy while the other
    has nothing left: so the reliability modules (live servers, client processes,
    a minute or more each; those with a ``slow`` test the very first), then the
    browser ones, then the other modules with a ``slow`` test, the rest of the
    service's, and the engine's many short ones last, to fill the end evenly.
    """
    path = module_items[0].nodeid.split("::")[0]
    slow = any(item.get_closest_marker("slow") for item in module_items)
    if path.startswith("tests/reliability/"):
        return 0 if slow else 1
    if path.startswith("tests/browser/"):
        return 2
    if slow:
        return 3
    return 5 if path.startswith("tests/engine/") else 4


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Order the modules for the workers (``_start_rank``); the tests of a module
    keep their order, and modules of one rank their collection order."""
    modules: dict[str, list[pytest.Item]] = {}
    for item in items:
        modules.setdefault(item.nodeid.split("::")[0], []).append(item)
    ordered = sorted(modules.values(), key=_start_rank)
    items[:] = [item for module in ordered for item in module]


def pytest_sessionstart(session: pytest.Session) -> None:
    """Under ``scripts/test-other-kernels``: check, in the controller and in every
    worker, that numpy and OpenBLAS run the requested kernels (``tests/kernels.py``)
    before any test runs."""
    if os.environ.get(kernels.REQUEST) == "1":
        kernels.check_baseline_kernels()


def pytest_report_header(config: pytest.Config) -> str:
    """The kernels numpy and OpenBLAS run, on the session's first lines."""
    return kernels.describe()
