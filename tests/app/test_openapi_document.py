"""The OpenAPI document is a function of the code alone: no setting changes it.

The test clients (``make_client`` in ``tests/conftest.py``) rely on this: each
test's app is handed the process's one ``openapi_document`` instead of building
it again at start-up. Here apps built with the settings the tests vary build it
themselves, at start-up as a served app does, and serve exactly that document.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.core.config import Settings
from app.main import create_app

VARIED: list[dict[str, Any]] = [
    {},
    {"api_keys": "ops:admin:TOPSECRET,lab:records:LABSECRET0123"},
    {"access_log": True, "max_body_bytes": 2000, "max_batch_samples": 5},
    {
        "lab_timezone": "Europe/Berlin",
        "lab_column_aliases": {"Probe": "sample_id"},
        "max_cycles_per_day_by_aircraft_type": {"ATR72": 14.0},
    },
    {"sqlite_busy_timeout_ms": 100, "pg_lock_timeout_ms": 100},
]


@pytest.mark.parametrize("overrides", VARIED, ids=range(len(VARIED)))
def test_every_app_builds_the_shared_document(
    overrides: dict[str, Any], openapi_document: dict[str, Any], tmp_path: Path
) -> None:
    url = f"sqlite:///{tmp_path / 'empty.db'}"
    application = create_app(Settings(database_url=url, **overrides))
    assert application.openapi_schema is None
    with TestClient(application) as client:
        served = client.get("/openapi.json")
    assert served.status_code == 200
    assert served.json() == openapi_document
    assert len(openapi_document["paths"]) > 40
