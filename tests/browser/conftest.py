"""Live-server fixtures for the browser tests.

A real ``valve-life serve`` subprocess on 127.0.0.1 with a free port and a
temporary SQLite database (migrated by ``serve`` itself), and headless Debian
Chromium driven by selenium through ``/usr/bin/chromedriver`` (given explicitly,
with ``SE_OFFLINE=true``: selenium-manager never downloads anything). Under
``CI=true`` a browser or server that cannot start FAILS the tests; elsewhere they
are skipped with the reason.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

IS_CI = os.environ.get("CI", "").lower() == "true"
CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"


def _unavailable(reason: str) -> None:
    if IS_CI:
        pytest.fail(f"the browser tests need this under CI=true: {reason}")
    pytest.skip(f"{reason} (set CI=true to make this fail)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _serve_command() -> list[str]:
    script = Path(sys.executable).with_name("valve-life")
    if script.exists():
        return [str(script), "serve", "--create"]
    return [
        sys.executable,
        "-c",
        "from app.cli import main; main()",
        "serve",
        "--create",
    ]


class LiveServer:
    """A ``valve-life serve`` process and an HTTP client for it."""

    def __init__(self, base_url: str, process: subprocess.Popen[bytes], log: Path):
        self.base_url = base_url
        self.process = process
        self.log = log
        self.http = httpx.Client(base_url=base_url, timeout=60.0)

    def get(self, path: str) -> Any:
        """GET a JSON answer (asserting 200)."""
        r = self.http.get(path)
        assert r.status_code == 200, (path, r.status_code, r.text)
        return r.json()

    def post(self, path: str, body: Any) -> Any:
        """POST JSON (asserting 200/201)."""
        r = self.http.post(path, json=body)
        assert r.status_code in (200, 201), (path, r.status_code, r.text)
        return r.json()


@pytest.fixture(scope="session")
def live_server() -> Iterator[LiveServer]:
    """``valve-life serve`` on 127.0.0.1 with a temporary SQLite database."""
    root = Path(tempfile.mkdtemp(prefix="valve-life-browser-"))
    port = _free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("VALVE_LIFE_")}
    env["VALVE_LIFE_DATABASE_URL"] = f"sqlite:///{root / 'live.db'}"
    log = root / "server.log"
    with log.open("wb") as out:
        process = subprocess.Popen(
            [*_serve_command(), "--host", "127.0.0.1", "--port", str(port)],
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
        )
    base = f"http://127.0.0.1:{port}"
    server = LiveServer(base, process, log)
    deadline = time.monotonic() + 60.0
    try:
        while True:
            if process.poll() is not None:
                _unavailable(f"valve-life serve exited: {log.read_text()[-2000:]}")
            try:
                if server.http.get("/health/live").status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                _unavailable(f"valve-life serve did not answer: {log.read_text()}")
            time.sleep(0.1)
        yield server
    finally:
        server.http.close()
        process.terminate()
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=5)
        shutil.rmtree(root, ignore_errors=True)


def start_chromium(*extra_flags: str) -> tuple[Any, str]:
    """A headless Debian Chromium through selenium 4 (nothing downloaded) and its
    profile directory; ``extra_flags`` are added to the command line."""
    os.environ["SE_OFFLINE"] = "true"
    for binary in (CHROMIUM, CHROMEDRIVER):
        if not os.access(binary, os.X_OK):
            _unavailable(
                f"{binary} is missing: install Debian's chromium and chromium-driver"
            )
    from selenium import webdriver
    from selenium.common.exceptions import WebDriverException
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="valve-life-chromium-")
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--disable-quic",
        "--disable-extensions",
        "--hide-scrollbars",
        "--window-size=1280,1000",
        f"--user-data-dir={profile}",
        *extra_flags,
    ):
        options.add_argument(flag)
    try:
        driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    except WebDriverException as exc:
        shutil.rmtree(profile, ignore_errors=True)
        _unavailable(f"Chromium did not start: {exc.msg}")
    driver.set_page_load_timeout(60)
    return driver, profile


@pytest.fixture(scope="session")
def browser() -> Iterator[Any]:
    """Headless Debian Chromium through selenium 4 (nothing downloaded)."""
    driver, profile = start_chromium()
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture(scope="session")
def offline_browser() -> Iterator[Any]:
    """Chromium that reaches nothing but 127.0.0.1: every other host resolves to
    nothing and every other request goes to a dead proxy (an airline network that
    blocks CDNs, and worse)."""
    driver, profile = start_chromium(
        "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
        "--proxy-server=http://127.0.0.1:9",
        "--proxy-bypass-list=127.0.0.1",
    )
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture(scope="session")
def artifacts() -> Path:
    """Where screenshots go (``test-artifacts/``, gitignored)."""
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


def click_and_load(browser: Any, css: str) -> None:
    """Click a link or submit button and wait until the next page has replaced this
    one: WebDriver's click returns before a navigation it starts has finished, so the
    rows read straight after it may be the old page's or a half-parsed new one's."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec
    from selenium.webdriver.support.ui import WebDriverWait

    old = browser.find_element(By.TAG_NAME, "html")
    browser.find_element(By.CSS_SELECTOR, css).click()
    wait = WebDriverWait(browser, 30)
    wait.until(ec.staleness_of(old))
    wait.until(lambda b: b.execute_script("return document.readyState") == "complete")
