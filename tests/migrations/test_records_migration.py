"""Migration 0002 (fleet records) carries existing data over, and back, on SQLite
and PostgreSQL; the migrated valves answer as before."""

from __future__ import annotations

from datetime import UTC, datetime

import pytest
from sqlalchemy import create_engine, pool, text

from app.core import migrations
from app.core.db import normalise_url

BEFORE = "0001_create_valve_tables"
T0 = datetime(2026, 1, 5, 8, tzinfo=UTC)


def _engine(url: str):  # type: ignore[no-untyped-def]
    return create_engine(normalise_url(url), poolclass=pool.NullPool)


def _seed(url: str) -> None:
    engine = _engine(url)
    valves = [
        # valve_id, aircraft, at_install, counter
        ("V-A", "B-1", 0, 8000),
        ("V-B", "B-1", 100, 7500),  # same aircraft, counter behind
        ("V-C", None, 0, 300),
    ]
    with engine.begin() as conn:
        for vid, reg, at_install, counter in valves:
            conn.execute(
                text(
                    "INSERT INTO valves (valve_id, valve_type, aircraft_registration, "
                    "position, flight_cycles_at_install, initial_clearance_um, "
                    "flight_cycles, revision, created_at, updated_at) VALUES (:v, "
                    "'nfpsv-paper', :r, 'left', :i, 50, :c, 0, :t, :t)"
                ),
                {"v": vid, "r": reg, "i": at_install, "c": counter, "t": T0},
            )
            for n, (cycles, level) in enumerate([(at_install, 6.0), (counter, 7.0)]):
                conn.execute(
                    text(
                        "INSERT INTO oil_samples (sample_id, valve_id, sampled_at, "
                        "flight_cycles, contamination_standard, contamination_class, "
                        "level, created_at) VALUES (:s, :v, :t, :c, 'GJB420B', :k, "
                        ":l, :t)"
                    ),
                    {
                        "s": f"{vid}-{n}",
                        "v": vid,
                        "t": T0.replace(day=5 + n),
                        "c": cycles,
                        "k": str(int(level)),
                        "l": level,
                    },
                )
    engine.dispose()


def _answers(url: str) -> dict[str, object]:
    from fastapi.testclient import TestClient

    from app.core.config import Settings
    from app.main import create_app

    with TestClient(create_app(Settings(database_url=url))) as client:
        return {
            v: (
                client.get(f"/valves/{v}").json()["flight_cycles"],
                client.get(f"/valves/{v}/clearance").json()["clearance_um"],
            )
            for v in ("V-A", "V-B", "V-C")
        }


def test_records_migration_carries_data_over_and_back(empty_db_url):
    url = empty_db_url
    migrations.upgrade(url, BEFORE)
    _seed(url)
    migrations.upgrade(url, "head")
    engine = _engine(url)
    with engine.connect() as conn:
        aircraft = conn.execute(
            text("SELECT registration, flight_cycles, systems FROM aircraft")
        ).all()
        installs = conn.execute(
            text(
                "SELECT valve_id, aircraft_registration, system, "
                "aircraft_flight_cycles_at_install, flight_cycles_at_install, "
                "flight_cycles_at_removal FROM installations ORDER BY valve_id"
            )
        ).all()
        readings = conn.execute(
            text("SELECT registration, flight_cycles FROM aircraft_counter_readings")
        ).all()
    engine.dispose()
    assert [(a.registration, a.flight_cycles) for a in aircraft] == [("B-1", 8000)]
    assert [tuple(r) for r in readings] == [("B-1", 8000)]
    assert [tuple(i) for i in installs] == [
        ("V-A", "B-1", "brake", 0, 0, None),
        # offset -500 kept: valve count = aircraft count - 500
        ("V-B", "B-1", "brake", 600, 100, None),
        ("V-C", None, None, None, 0, None),  # the open placeholder
    ]
    answers = _answers(url)
    assert answers["V-A"][0] == 8000
    assert answers["V-B"][0] == 7500
    assert answers["V-C"][0] == 300
    from fastapi.testclient import TestClient

    from app.core.config import Settings
    from app.main import create_app

    with TestClient(create_app(Settings(database_url=url))) as client:
        # The aircraft moves 100: V-B keeps its offset.
        client.patch("/aircraft/B-1", json={"flight_cycles": 8100})
        assert client.get("/valves/V-B").json()["flight_cycles"] == 7600
        client.post("/oil-samples/V-A-1/void", json={"reason": "test of the downgrade"})
    migrations.downgrade(url, BEFORE)
    engine = _engine(url)
    with engine.connect() as conn:
        valves = conn.execute(
            text(
                "SELECT valve_id, aircraft_registration, flight_cycles FROM valves "
                "ORDER BY valve_id"
            )
        ).all()
        samples = conn.execute(
            text("SELECT sample_id FROM oil_samples ORDER BY sample_id")
        ).all()
    engine.dispose()
    assert [tuple(v) for v in valves] == [
        ("V-A", "B-1", 8100),
        ("V-B", "B-1", 7600),
        ("V-C", None, 300),
    ]
    # The voided sample does not come back as a live one.
    assert [s.sample_id for s in samples] == [
        "V-A-0",
        "V-B-0",
        "V-B-1",
        "V-C-0",
        "V-C-1",
    ]
    migrations.upgrade(url, "head")
    migrations.check(url)


def test_clearance_unchanged_by_the_migration(empty_db_url, tmp_path):
    """The answer of a valve that never moves is the same before and after."""
    url = empty_db_url
    migrations.upgrade(url, BEFORE)
    _seed(url)
    migrations.upgrade(url, "head")
    after = _answers(url)
    # Hand check, V-C: level 6 -> 7 linear over 300 cycles from 50 um; the same
    # as an engine run on the raw samples.
    import numpy as np

    from engine import history
    from engine.parameters import PRESETS

    vt = PRESETS["nfpsv-paper"]
    for vid, (at_install, counter) in {
        "V-A": (0, 8000),
        "V-B": (100, 7500),
        "V-C": (0, 300),
    }.items():
        est = history.clearance_history(
            vt,
            np.array([at_install, counter], dtype=float),
            np.array([6.0, 7.0]),
            install_cycles=float(at_install),
            initial_clearance=50e-6,
            as_of_cycles=float(counter),
        )
        assert after[vid][1] == pytest.approx(est.clearance / 1e-6, rel=1e-9)


def test_installation_voids_revision_both_ways(empty_db_url):
    """0006: installations gain void columns (none voided); the downgrade drops
    the voided installations, leaving the valve as the void left it."""
    from fastapi.testclient import TestClient

    from app.core.config import Settings
    from app.main import create_app

    url = empty_db_url
    migrations.upgrade(url, "head")
    with TestClient(create_app(Settings(database_url=url))) as client:
        client.post("/valves", json={"valve_id": "V-1", "aircraft_registration": "B-1"})
        client.post("/aircraft", json={"registration": "B-2", "flight_cycles": 900})
        r = client.post(
            "/valves/V-1/removals",
            json={"aircraft_flight_cycles": 0, "removed_at": "2026-01-02T00:00:00Z"},
        )
        assert r.status_code == 201, r.text
        r = client.post(
            "/valves/V-1/installations",
            json={
                "aircraft_registration": "B-2",
                "aircraft_flight_cycles": 900,
                "installed_at": "2026-01-03T00:00:00Z",
            },
        )
        wrong = r.json()["id"]
        r = client.post(f"/installations/{wrong}/void", json={"reason": "typo"})
        assert r.status_code == 201, r.text
    migrations.downgrade(url, "0005_measurements")
    engine = _engine(url)
    with engine.connect() as conn:
        rows = conn.execute(
            text("SELECT id, aircraft_registration FROM installations ORDER BY id")
        ).all()
    engine.dispose()
    assert [tuple(r) for r in rows] == [(wrong - 1, "B-1")]
    migrations.upgrade(url, "head")
    migrations.check(url)
    engine = _engine(url)
    with engine.connect() as conn:
        voided = conn.execute(
            text("SELECT voided_at, void_reason, voided_by FROM installations")
        ).all()
    engine.dispose()
    assert [tuple(v) for v in voided] == [(None, None, None)]
