"""The engine commands of the valve-life CLI: simulate, threshold, calibrate."""

import json

from typer.testing import CliRunner

from app.cli import cli

runner = CliRunner()


def test_simulate_prints_table2_metrics_as_json():
    res = runner.invoke(
        cli, ["simulate", "--clearance-um", "50", "--current-ma", "60", "--json"]
    )
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert abs(data["final_brake_pressure_mpa"] - 21.0) < 0.2
    assert abs(data["rise_time_ms"] - 44.0) < 4.4
    assert abs(data["dead_zone_ma"] - 3.2) < 0.4


def test_simulate_text_and_bad_clearance():
    res = runner.invoke(cli, ["simulate", "--clearance-um", "50"])
    assert res.exit_code == 0
    assert "rise_time_ms" in res.output
    bad = runner.invoke(cli, ["simulate", "--clearance-um", "-5"])
    assert bad.exit_code != 0
    assert "clearance" in bad.output


def test_threshold_json():
    res = runner.invoke(cli, ["threshold", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert abs(data["threshold_clearance_um"] - 61.0) < 1.0
    assert data["governing_criterion"] == "steady_state_error"


def test_calibrate_bad_targets_file(tmp_path):
    f = tmp_path / "t.json"
    f.write_text(json.dumps({"nope_ms": {"value": 1}}))
    res = runner.invoke(cli, ["calibrate", "--targets", str(f), "--json"])
    assert res.exit_code != 0
    assert "targets" in res.output
