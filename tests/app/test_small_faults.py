"""Small faults, each with its test (through the real stack)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

import pytest

from tests.app.factories import create_valve, sample

ROOT = Path(__file__).resolve().parents[2]


def _capture_figures(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """Keep every figure the charts finish (and still render it)."""
    from app.pages import plot_cache
    from app.plots import charts, life_charts

    # per-type pictures are kept process-wide: start from an empty store
    monkeypatch.setattr(plot_cache, "_PER_TYPE", type(plot_cache._PER_TYPE)(64))
    figures: list[Any] = []
    real = charts.to_bytes

    def keep(fig: Any, *args: Any, **kwargs: Any) -> bytes:
        figures.append(fig)
        return real(fig, *args, **kwargs)

    # every chart (the remaining-life picture too) ends in to_bytes
    for module in (charts, life_charts):
        monkeypatch.setattr(module, "to_bytes", keep)
    return figures


def _failed_valve(client: Any) -> None:
    create_valve(client, "BV-F")
    r = client.post(
        "/oil-samples/batch",
        json={
            "samples": [
                sample("F-0", 0, 6, valve_id="BV-F"),
                sample("F-1", 60_000, 6, valve_id="BV-F"),
            ]
        },
    )
    assert r.status_code == 201, r.text


def _reported_failed_valve(client: Any) -> None:
    """The valve past its point threshold, with its failure report (a removal
    for a confirmed failure at its latest count): failed under the survival
    conditioning too."""
    _failed_valve(client)
    r = client.post(
        "/valves/BV-F/removals",
        json={
            "aircraft_flight_cycles": 60_000,
            "removed_at": "2026-08-01T10:00:00Z",
            "reason": "brake pressure error",
            "confirmed_failure": True,
        },
    )
    assert r.status_code in (200, 201), r.text


def test_failed_valve_failure_count_is_where_the_threshold_was_crossed(client):
    from engine.life import valve_depth_per_cycle
    from engine.parameters import get_preset

    _failed_valve(client)
    # unconditioned: past the point threshold, failed where it crossed it
    one = client.get(
        "/valves/BV-F/remaining-life", params={"condition_on_survival": "false"}
    ).json()
    assert one["failed"] is True
    assert one["as_of_flight_cycles"] == 60_000
    # level 6 throughout: the clearance grows by k per cycle from 50 µm
    k_um = valve_depth_per_cycle(get_preset("nfpsv-paper")) * 1e6
    crossing = (one["threshold_clearance_um"] - 50.0) / k_um
    assert one["predicted_failure_flight_cycles"] == int(crossing)
    assert one["predicted_failure_flight_cycles"] < 60_000
    # in service without a failure report it is conditioned on having survived
    # to 60,000 cycles: not failed, and the fleet row is the valve's own answer
    working = client.get("/valves/BV-F/remaining-life").json()
    assert working["failed"] is False
    fleet = client.get("/fleet/remaining-life").json()["data"][0]
    assert fleet["failed"] is False
    assert (
        fleet["predicted_failure_flight_cycles"]
        == working["predicted_failure_flight_cycles"]
    )


def test_fleet_command_counts_failed_valves_not_model_errors(
    client: Any, db_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    from typer.testing import CliRunner

    from app.cli import cli
    from app.core.config import get_settings

    _reported_failed_valve(client)
    create_valve(client, "BV-OK")
    client.post("/valves/BV-OK/oil-samples", json=sample("OK-0", 100, 6))
    monkeypatch.setenv("VALVE_LIFE_DATABASE_URL", db_url)
    get_settings.cache_clear()
    try:
        out = CliRunner().invoke(cli, ["fleet", "--no-progress"])
    finally:
        get_settings.cache_clear()
    assert out.exit_code == 0, out.output
    assert out.stdout.count("FAILED") == 1
    assert (
        "2 valves: 2 ranked (hold scenario), 0 without oil samples, 1 failed (past "
        "the threshold), 0 not evaluated (model errors)" in out.stdout
    )


def test_axis_label_is_flight_cycles_without_a_unit_echo(client, monkeypatch):
    figures = _capture_figures(monkeypatch)
    _failed_valve(client)
    for path in (
        "/valves/BV-F/plots/clearance",
        "/valves/BV-F/plots/remaining-life",
        "/plots/service-life",
    ):
        r = client.get(path)
        assert r.status_code == 200, r.text
        assert b"Flight cycles [cycles]" not in r.content
        assert b"flight cycles [cycles]" not in r.content
    labels = [ax.get_xlabel() for fig in figures for ax in fig.axes]
    assert labels.count("Flight cycles") >= 3


def test_failed_fan_has_no_legend_entry_without_a_line(client, monkeypatch):
    figures = _capture_figures(monkeypatch)
    _reported_failed_valve(client)
    assert client.get("/valves/BV-F/plots/remaining-life").status_code == 200
    (fig,) = figures
    # the failure panel and the clearance panel each have their legend
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    assert legends
    entries = []
    for legend in legends:
        for handle, text in zip(legend.legend_handles, legend.get_texts(), strict=True):
            if hasattr(handle, "get_xdata"):  # a Line2D: a line or a marker shows
                shows_line = handle.get_linestyle() not in ("None", "", " ")
                shows_marker = handle.get_marker() not in ("None", "", " ", None)
                assert shows_line or shows_marker, text.get_text()
            entries.append(text.get_text())
    # failed (its failure report): no dashed forecast, the present marked
    assert "clearance forecast" not in entries
    assert "now: past the threshold" in entries
    # a drawn forecast is not a lone point on a dashed style
    for ax in fig.axes:
        for line in ax.get_lines():
            if line.get_label() == "clearance forecast":
                assert len(line.get_xdata()) >= 2


def test_table4_labels_stay_inside_the_axes_and_the_threshold_is_61_016(
    client, monkeypatch
):
    figures = _capture_figures(monkeypatch)
    r = client.get("/plots/service-life")
    assert r.status_code == 200, r.text
    (fig,) = figures
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    main = fig.axes[0]
    box = main.get_window_extent(renderer)
    labels = [t for t in main.texts if t.get_text().startswith("level ")]
    assert {t.get_text().split(":")[0] for t in labels} >= {"level 6", "level 9"}
    for t in labels:
        ext = t.get_window_extent(renderer)
        inside = (
            box.y0 <= ext.y0,
            ext.y1 <= box.y1,
            box.x0 <= ext.x0,
            ext.x1 <= box.x1,
        )
        assert all(inside), (t.get_text(), inside)
    threshold = client.get("/valve-types/nfpsv-paper/threshold").json()
    assert round(threshold["threshold_clearance_um"], 3) == 61.016
    assert b"failure threshold 61.016 \xc2\xb5m" in r.content
    assert b"61.00 \xc2\xb5m" not in r.content


def test_fleet_page_with_a_bad_scenario_answers_a_browser_with_html(client):
    for query in ("?scenario=foo", "?within_flight_cycles=abc", "?sort_by=x"):
        r = client.get(f"/ui/fleet{query}", headers={"Accept": "text/html"})
        assert r.status_code == 422, query
        assert r.headers["content-type"].startswith("text/html"), query
        assert "<html" in r.text.lower()
        assert "UnprocessableInput" in r.text
    r = client.get("/ui/valves/NOPE")
    assert r.status_code == 404
    assert r.headers["content-type"].startswith("text/html")
    # the JSON API keeps its envelope
    r = client.get("/fleet/remaining-life?scenario=foo")
    assert r.status_code == 422
    assert set(json.loads(r.text)) == {"error", "detail", "fields"}


def test_pyproject_license_is_an_spdx_string() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert project["project"]["license"] == "MIT"
    build = project["build-system"]["requires"]
    assert any(r.startswith("setuptools>=77") for r in build)  # PEP 639 support
