"""Property-based API fuzzing with schemathesis: every operation of the OpenAPI
document, every phase and every check, a fixed seed.

In-process (ASGI, on a migrated SQLite copy) and once over HTTP against a live
``valve-life serve`` (about 60 s). Writes carry the bearer key. Any failure is
listed with a reproduction: a server error, a response that breaks its schema,
an undocumented status code, a schema-valid request rejected, an invalid one
accepted (a lax coercion: ``true`` as a count, ``0`` as a timestamp, ``12.5``
cycles), a wrong ``Allow``, content type or header.
"""

from __future__ import annotations

from typing import Any

import httpx
import pytest
import schemathesis

from tests.reliability import fuzzing
from tests.reliability.conftest import AUTH


def _operations(app: Any) -> set[str]:
    paths = app.openapi()["paths"]
    return {f"{m.upper()} {p}" for p, ops in paths.items() for m in ops}


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_fuzz_in_process(fresh_db: Any, figures: Any) -> None:
    from app.core.config import Settings
    from app.core.db import Database, make_engine
    from app.main import create_app
    from app.prognosis import frequency as prognosis_frequency
    from app.records.valve_types import ensure_presets
    from engine import frequency as engine_frequency
    from engine import parameters

    url = fresh_db("sqlite")
    db = Database(make_engine(url))
    ensure_presets(db)
    db.dispose()
    app = create_app(Settings(database_url=url, api_keys=(AUTH["Authorization"][7:],)))
    # The first frequency response of a type at an amplitude computes the type's
    # table (1-5 s, then persisted); on a loaded 2-core runner that can pass the
    # fuzzer's 10 s read timeout, which is not what this test looks for: the
    # presets' tables are computed before the fuzzing starts.
    state = app.state.service
    for name, vt in parameters.PRESETS.items():
        for amplitude in engine_frequency.TABULATED_AMPLITUDES:
            prognosis_frequency.table_of(state, name, vt, amplitude)
    schema = schemathesis.openapi.from_asgi(
        "/openapi.json", app, config=fuzzing.config(AUTH, 25, 40)
    )
    report = fuzzing.run(schema)
    figures(
        f"schemathesis in-process: {report.cases} cases over "
        f"{len(report.operations)} operations ({report.stop_reason})"
    )
    assert report.operations >= _operations(app)
    assert report.clean, report.describe()


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_fuzz_live_server(fresh_db: Any, live_server: Any, figures: Any) -> None:
    server = live_server(fresh_db("sqlite"))
    schema = schemathesis.openapi.from_url(
        server.url + "/openapi.json", config=fuzzing.config(AUTH, 50, 60)
    )
    report = fuzzing.run(schema)
    figures(
        f"schemathesis live (valve-life serve): {report.cases} cases over "
        f"{len(report.operations)} operations ({report.stop_reason})"
    )
    paths = httpx.get(server.url + "/openapi.json").json()["paths"]
    assert report.operations >= {f"{m.upper()} {p}" for p in paths for m in paths[p]}
    log = server.log_text()
    tracebacks = log[log.find("Traceback") :][:6000] if "Traceback" in log else ""
    assert report.clean, report.describe() + "\n" + tracebacks
    assert not tracebacks, tracebacks
