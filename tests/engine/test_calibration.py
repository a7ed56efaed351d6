"""Calibration: targets as data, the preset is a fixed point of the fit."""

import json
from pathlib import Path

import pytest

from engine.calibration import CalibrationTargets, calibrate, evaluate_targets
from engine.exceptions import InputRangeError
from engine.parameters import PAPER_VALVE

DOCS = Path(__file__).resolve().parents[2] / "docs" / "calibration-targets.toml"


def test_targets_file_equals_the_defaults():
    assert CalibrationTargets.from_file(DOCS) == CalibrationTargets()


def test_targets_from_json_and_bad_files(tmp_path):
    p = tmp_path / "t.json"
    p.write_text(json.dumps({"rise_time_ms": {"value": 43.0, "tolerance": 1.0}}))
    t = CalibrationTargets.from_file(p)
    assert t.rise_time.value == pytest.approx(0.043)
    assert t.rise_time.weight == CalibrationTargets().rise_time.weight
    bad = tmp_path / "b.json"
    bad.write_text(json.dumps({"rise_time_s": {"value": 1}}))
    with pytest.raises(InputRangeError, match="targets"):
        CalibrationTargets.from_file(bad)
    with pytest.raises(InputRangeError, match="path"):
        CalibrationTargets.from_file(tmp_path / "t.csv")
    with pytest.raises(InputRangeError, match="parameters"):
        CalibrationTargets.from_mapping({"parameters": ["spool.nope"]})
    with pytest.raises(InputRangeError, match="max_evaluations"):
        calibrate(PAPER_VALVE, max_evaluations=0)


@pytest.mark.slow
def test_preset_is_a_fixed_point_of_the_calibration():
    # re-fitting from the preset must not move any parameter by more than 1 %
    rep = calibrate(PAPER_VALVE, max_evaluations=40)
    for name, value in rep.parameters.items():
        assert value == pytest.approx(rep.initial_parameters[name], rel=0.01), name
    lines = {t.name: t for t in rep.targets}
    assert lines["threshold_clearance"].achieved == pytest.approx(61e-6, abs=0.2e-6)
    assert abs(lines["rise_time"].achieved - 0.044) < 0.5e-3
    assert rep.governing_criterion == "steady_state_error"


def test_evaluate_targets_reports_every_target():
    res = evaluate_targets(PAPER_VALVE)
    assert [r.name for r in res] == list(CalibrationTargets.names())
