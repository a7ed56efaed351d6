"""Fixtures of the reliability suite: live ``valve-life serve`` subprocesses.

A :class:`LiveServer` runs the real command line (migrations, uvicorn, ``--workers``)
on 127.0.0.1 on a free port, in its own process group, and is always stopped in
teardown. ``kill()`` sends SIGKILL to the whole group (the crash tests). The
databases come from the fixtures of ``tests/conftest.py`` (``sqlite_template``,
``postgres_server``, ``postgres_template``), so the PostgreSQL server is the same
throwaway one; under ``CI=true`` a server that cannot start FAILS the test.
"""

from __future__ import annotations

import itertools
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.conftest import PostgresServer, _free_port

API_KEY = "reliability-key-0123456789"
AUTH = {"Authorization": f"Bearer {API_KEY}"}
VALVE_LIFE = str(Path(sys.executable).with_name("valve-life"))
_names = itertools.count()


class LiveServer:
    """One ``valve-life serve`` process group on 127.0.0.1.

    Parameters
    ----------
    database_url : str
        ``VALVE_LIFE_DATABASE_URL``.
    log_path : Path
        Where the server's stdout and stderr go.
    workers : int
        ``--workers``.
    env : dict, optional
        Extra ``VALVE_LIFE_*`` variables.
    """

    def __init__(
        self,
        database_url: str,
        log_path: Path,
        *,
        workers: int = 1,
        env: dict[str, str] | None = None,
    ) -> None:
        self.database_url = database_url
        self.log_path = log_path
        self.workers = workers
        self.extra_env = {"VALVE_LIFE_API_KEYS": API_KEY, **(env or {})}
        self.port = 0
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        """Base URL."""
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout: float = 60.0) -> None:
        """Start and wait for ``/health/live``; raise with the log on failure."""
        self.port = _free_port()
        env = {k: v for k, v in os.environ.items() if not k.startswith("VALVE_LIFE_")}
        env.update(self.extra_env)
        env["VALVE_LIFE_DATABASE_URL"] = self.database_url
        log = self.log_path.open("ab")
        cmd = [VALVE_LIFE, "serve", "--host", "127.0.0.1", "--port", str(self.port)]
        cmd += ["--workers", str(self.workers)]
        self.proc = subprocess.Popen(
            cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True
        )
        log.close()
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise RuntimeError(
                    f"valve-life serve exited with {self.proc.returncode}:\n"
                    + self.log_text()[-4000:]
                )
            try:
                if httpx.get(self.url + "/health/live", timeout=1.0).status_code == 200:
                    if self.workers == 1 or self._all_workers_up():
                        return
            except httpx.HTTPError:
                pass
            time.sleep(0.05)
        self.stop()
        raise RuntimeError("valve-life serve did not answer:\n" + self.log_text())

    def _all_workers_up(self) -> bool:
        text = self.log_text()
        return text.count("Application startup complete") >= self.workers

    def log_text(self) -> str:
        """Everything the server printed so far."""
        return self.log_path.read_text(errors="replace")

    def kill(self) -> None:
        """SIGKILL the whole process group (a crash)."""
        if self.proc is None:
            return
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(timeout=30)
        self.proc = None

    def stop(self) -> None:
        """SIGTERM the group, then SIGKILL what is left after 15 s."""
        if self.proc is None:
            return
        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
            self.proc.wait(timeout=15)
        except ProcessLookupError:
            pass
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(timeout=30)
        self.proc = None


@pytest.fixture
def live_server(tmp_path: Path) -> Iterator[Callable[..., LiveServer]]:
    """``live_server(database_url, workers=1, env={...})``: a started server,
    stopped (its whole process group) at teardown."""
    servers: list[LiveServer] = []

    def start(database_url: str, **kwargs: Any) -> LiveServer:
        server = LiveServer(
            database_url, tmp_path / f"server-{next(_names)}.log", **kwargs
        )
        servers.append(server)
        try:
            server.start()
        except RuntimeError as exc:
            pytest.fail(f"the server must start for this test: {exc}")
        return server

    yield start
    for server in servers:
        server.stop()


@pytest.fixture
def fresh_db(
    request: pytest.FixtureRequest, tmp_path: Path
) -> Iterator[Callable[[str], str]]:
    """``fresh_db("sqlite" | "postgresql")``: the URL of a new migrated database."""
    created: list[tuple[PostgresServer, str]] = []

    def make(backend: str) -> str:
        if backend == "sqlite":
            template: Path = request.getfixturevalue("sqlite_template")
            target = tmp_path / f"rel-{next(_names)}.db"
            shutil.copyfile(template, target)
            return f"sqlite:///{target}"
        # Fails (never skips) under CI=true when PostgreSQL cannot start.
        server: PostgresServer = request.getfixturevalue("postgres_server")
        tmpl: str = request.getfixturevalue("postgres_template")
        name = f"rel_{os.getpid()}_{next(_names)}"
        server.admin(f"CREATE DATABASE {name} TEMPLATE {tmpl}")
        created.append((server, name))
        return server.url(name)

    yield make
    for server, name in created:
        server.admin(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")


def sqlite_path(url: str) -> str:
    """The file of a ``sqlite:///`` URL."""
    assert url.startswith("sqlite:///"), url
    return url[len("sqlite:///") :]


@pytest.fixture
def figures(request: pytest.FixtureRequest) -> Callable[[str], None]:
    """Record a line for the end-of-run summary (fuzz cases, batches, kills).

    The line travels with the test's report (``user_properties``), so that under
    pytest-xdist the controller, which prints the summary, receives it from the
    worker that ran the test."""

    def record(line: str) -> None:
        request.node.user_properties.append(("figure", line))

    return record
