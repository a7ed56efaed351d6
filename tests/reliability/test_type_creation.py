"""Slow type creation, through real HTTP on both databases.

``POST /valve-types`` answers 202 ``computing``; the type's threshold
distribution is computed in the background; until it is ready its valves get a
503 with ``Retry-After``; then ``ready`` and answers. A server killed while
computing leaves the type ``computing`` with a lease that runs out: the
restarted server takes it over and finishes it.
"""

from __future__ import annotations

import time
from typing import Any

import httpx
import pytest

from tests.reliability.conftest import AUTH

# small threshold distributions (4 x 4 draws) keep each type to a few seconds
ENV = {
    "VALVE_LIFE_TYPE_CALIBRATION_DRAWS": "4",
    "VALVE_LIFE_TYPE_UNIT_DRAWS": "4",
    "VALVE_LIFE_TYPE_MEASUREMENT_UNITS": "2",
    "VALVE_LIFE_TYPE_LEASE_S": "3",
}
BODY = {
    "type_id": "tight-overlap",
    "base_type": "nfpsv-paper",
    "parameter_overrides_si": {"spool.overlap": 3.0e-5},
}
SAMPLE = {
    "sample_id": "S-1",
    "sampled_at": "2026-01-10T09:00:00Z",
    "flight_cycles": 0,
    "contamination_standard": "GJB420B",
    "contamination_class": "6",
}


def _status(http: httpx.Client, type_id: str) -> dict[str, Any]:
    r = http.get(f"/valve-types/{type_id}")
    assert r.status_code == 200, r.text
    return dict(r.json())


def _wait_ready(
    http: httpx.Client, type_id: str, timeout: float = 240.0
) -> dict[str, Any]:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        body = _status(http, type_id)
        if body["status"] != "computing":
            return body
        time.sleep(0.2)
    raise AssertionError(f"{type_id} still computing after {timeout} s")


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_type_computes_in_background_then_answers(
    backend: str, fresh_db: Any, live_server: Any
) -> None:
    url = fresh_db(backend)
    server = live_server(url, env=ENV)
    with httpx.Client(base_url=server.url, headers=AUTH, timeout=60) as http:
        r = http.post("/valve-types", json=BODY)
        assert r.status_code == 202, r.text
        assert r.json()["status"] == "computing"
        assert r.json()["status_reason"] is None
        # a valve of the type can be registered while it computes; its computed
        # answers are a 503 with Retry-After (the error envelope)
        r = http.post(
            "/valves", json={"valve_id": "V-1", "valve_type": "tight-overlap"}
        )
        assert r.status_code == 201, r.text
        r = http.post("/valves/V-1/oil-samples", json=SAMPLE)
        assert r.status_code == 201, r.text
        r = http.get("/valves/V-1/remaining-life")
        if _status(http, "tight-overlap")["status"] == "computing":
            assert r.status_code == 503, r.text
            assert r.headers["Retry-After"] == "5"
            assert r.json()["error"] == "TypeNotReady"
            assert "still computing" in r.json()["detail"]
            seen_503 = True
        else:  # the machine was quick: the answer is there already
            assert r.status_code == 200, r.text
            seen_503 = False
        ready = _wait_ready(http, "tight-overlap")
        assert ready["status"] == "ready", ready
        assert ready["threshold_clearance_um"] > 50
        # an identical re-send: 200 with the current status
        again = http.post("/valve-types", json=BODY)
        assert again.status_code == 200
        assert again.json()["status"] == "ready"
        r = http.post(
            "/valves", json={"valve_id": "V-2", "valve_type": "tight-overlap"}
        )
        assert r.status_code == 201, r.text
        r = http.post("/valves/V-2/oil-samples", json={**SAMPLE, "sample_id": "S-2"})
        assert r.status_code == 201, r.text
        life = http.get("/valves/V-2/remaining-life")
        assert life.status_code == 200, life.text
        body = life.json()
        assert body["remaining_flight_cycles_p05"] <= body["remaining_flight_cycles"]
        assert body["remaining_flight_cycles"] <= body["remaining_flight_cycles_p95"]
        # the presets are ready at once (their tables ship with the package)
        for preset in ("nfpsv-paper", "nfpsv-steel"):
            assert _status(http, preset)["status"] == "ready"
    assert seen_503  # 4 x 4 draws take seconds: the first read comes earlier


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_kill_while_computing_is_recovered_after_restart(
    backend: str, fresh_db: Any, live_server: Any
) -> None:
    url = fresh_db(backend)
    server = live_server(url, env={**ENV, "VALVE_LIFE_TYPE_CALIBRATION_DRAWS": "16"})
    with httpx.Client(base_url=server.url, headers=AUTH, timeout=60) as http:
        r = http.post("/valve-types", json=BODY)
        assert r.status_code == 202, r.text
    server.kill()  # SIGKILL while computing (16 x 4 draws: several seconds)
    server.start()
    with httpx.Client(base_url=server.url, headers=AUTH, timeout=60) as http:
        # still computing (the lease of the dead process), never stuck: the
        # restarted server takes it over when the lease runs out
        assert _status(http, "tight-overlap")["status"] in ("computing", "ready")
        ready = _wait_ready(http, "tight-overlap")
        assert ready["status"] == "ready", ready
        th = http.get("/valve-types/tight-overlap/threshold")
        assert th.status_code == 200, th.text
    assert "Traceback" not in server.log_text()


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_computing_type_shows_its_progress_then_ready(
    backend: str, fresh_db: Any, live_server: Any
) -> None:
    # 8 x 4 draws after an acceptance screening (nfpsv-paper's test): seconds;
    # the default lease (30 s), so no report is read as a dead replica's
    env = {k: v for k, v in ENV.items() if k != "VALVE_LIFE_TYPE_LEASE_S"}
    server = live_server(
        fresh_db(backend), env={**env, "VALVE_LIFE_TYPE_CALIBRATION_DRAWS": "8"}
    )
    stages = ["starting", "acceptance_screening", "threshold_draws"]
    stages.append("measurement_tables")
    with httpx.Client(base_url=server.url, headers=AUTH, timeout=60) as http:
        r = http.post("/valve-types", json=BODY)
        assert r.status_code == 202, r.text
        assert r.json()["progress"] == {
            "stage": "starting",
            "done": None,
            "total": None,
            "fraction": None,
            "updated_at": None,
        }
        seen: list[dict[str, Any]] = []
        end = time.monotonic() + 240
        while time.monotonic() < end:
            body = _status(http, "tight-overlap")
            if body["status"] != "computing":
                break
            seen.append(body["progress"])
            time.sleep(0.05)
        assert body["status"] == "ready", body
        assert body["progress"] is None
        dist = http.get("/valve-types/tight-overlap/threshold").json()["distribution"]
    order = [stages.index(p["stage"]) for p in seen]
    assert order == sorted(order)  # the stages in order, never back
    for p in seen:
        if p["done"] is not None:
            assert 0 <= p["done"] <= p["total"]
            assert p["fraction"] == pytest.approx(p["done"] / p["total"])
        if p["stage"] != "starting":
            assert p["updated_at"] is not None
    stamps = [p["updated_at"] for p in seen if p["updated_at"] is not None]
    assert stamps == sorted(stamps)
    # the draws were seen counting, towards the table's own number of draws
    draws = [p for p in seen if p["stage"] == "threshold_draws"]
    assert draws, seen
    assert {p["total"] for p in draws} == {dist["draws"]}
    assert [p["done"] for p in draws] == sorted(p["done"] for p in draws)
