"""``valve-life fleet``: recompute each valve with a progress bar, rank as the API."""

from __future__ import annotations

import json
from typing import Any

import pytest
from typer.testing import CliRunner

from app.cli import cli
from tests.app.factories import create_valve, sample


@pytest.fixture(params=["sqlite"])
def backend(request: pytest.FixtureRequest) -> str:
    """SQLite only: the command reads through the services tested on both."""
    return str(request.param)


def test_fleet_command_ranks_like_the_api(
    client: Any, db_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    for vid, level in (("BV-A", 6), ("BV-B", 9), ("BV-C", 7)):
        create_valve(client, vid)
        r = client.post(
            f"/valves/{vid}/oil-samples", json=sample(f"{vid}-1", 800, level)
        )
        assert r.status_code == 201, r.text
    create_valve(client, "BV-EMPTY")
    api = client.get("/fleet/remaining-life").json()

    from app.core.config import get_settings

    monkeypatch.setenv("VALVE_LIFE_DATABASE_URL", db_url)
    get_settings.cache_clear()
    try:
        runner = CliRunner()
        result = runner.invoke(cli, ["fleet", "--json"])
        assert result.exit_code == 0, result.output
        out = json.loads(result.stdout)
        assert [e["valve_id"] for e in out["data"]] == [
            e["valve_id"] for e in api["data"]
        ]
        assert [e["remaining_flight_cycles"] for e in out["data"]] == [
            e["remaining_flight_cycles"] for e in api["data"]
        ]
        assert out["valves_without_samples"] == ["BV-EMPTY"]
        for e in out["data"]:
            one = client.get(f"/valves/{e['valve_id']}/remaining-life").json()
            assert (
                e["remaining_flight_cycles_p05"] == one["remaining_flight_cycles_p05"]
            )
        assert "fleet: 100%" in result.stderr  # the progress bar ran to the end
        text = runner.invoke(cli, ["fleet", "--no-progress", "--limit", "2"])
        assert text.exit_code == 0, text.output
        assert (
            "4 valves: 3 ranked (hold scenario), 1 without oil samples" in text.stdout
        )
        assert "BV-B" in text.stdout
        assert "... 1 more (--limit)" in text.stdout
        assert "fleet:" not in text.stderr
    finally:
        get_settings.cache_clear()
