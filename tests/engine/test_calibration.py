"""Calibration: targets as data, the preset is a fixed point of the fit."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from engine.calibration import (
    DEFAULT_BOUNDS,
    EXPERIMENT_TARGETS,
    STEEL_PARAMETERS,
    CalibrationTargets,
    calibrate,
    evaluate_targets,
    first_missed,
    parameter_covariance,
)
from engine.exceptions import InputRangeError
from engine.parameters import PAPER_VALVE, STEEL_VALVE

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


@pytest.mark.slow
def test_steel_preset_is_a_fixed_point_off_every_bound():
    # nfpsv-steel: Table 1's K_m = 11.4 with the centring flow force, B_a assumed
    # (damping ratio ~0.5); the fitted parameters are inside their bounds, not on
    # them, and re-fitting from the preset moves none by more than 1 %
    tm = STEEL_VALVE.torque_motor
    assert tm.magnetic_stiffness == 11.4
    assert tm.flow_force_sign == -1.0
    assert 0.37e-3 < tm.armature_damping < 2.6e-3  # damping ratio 0.1-0.7
    tg = dataclasses.replace(CalibrationTargets(), parameters=STEEL_PARAMETERS)
    rep = calibrate(STEEL_VALVE, tg, max_evaluations=40)
    for name, value in rep.parameters.items():
        assert value == pytest.approx(rep.initial_parameters[name], rel=0.01), name
        lo, hi = DEFAULT_BOUNDS[name]
        # the overlap is a servo valve's lap, 6 % above its 5 um bound: the spool
        # feedback spring carries most of the 2 % hysteresis (docs/model.md,
        # "Mid-range steps")
        margin = 1.05 if name == "spool.overlap" else 1.2
        assert lo * margin < value < hi / 1.2, name
    lines = {t.name: t for t in rep.targets}
    assert lines["threshold_clearance"].achieved == pytest.approx(61e-6, abs=0.2e-6)
    assert abs(lines["rise_time"].achieved - 0.044) < 0.5e-3
    assert abs(lines["fall_time"].achieved - 0.045) < 0.5e-3
    assert abs(lines["dead_zone"].achieved - 3.2e-3) < 0.05e-3
    assert abs(lines["hysteresis"].achieved - 0.02) < 0.0005
    assert rep.governing_criterion == "steady_state_error"


def test_parameter_covariance_reports_identifiability():
    cov = parameter_covariance(PAPER_VALVE)
    assert cov.parameters == CalibrationTargets().parameters
    assert cov.covariance.shape == (7, 7)
    assert np.allclose(cov.covariance, cov.covariance.T)
    assert np.all(np.linalg.eigvalsh(cov.covariance) > 0)
    sd = dict(zip(cov.parameters, cov.relative_sd, strict=True))
    # K_t is pinned by the threshold and the steady state to about 1 %, while
    # K_m = 0.1 (far below K_a = 20.85) is not identified: its posterior is the prior
    assert sd["torque_motor.torque_constant"] < 0.03
    assert sd["torque_motor.magnetic_stiffness"] == pytest.approx(0.5, rel=0.05)
    data = dict(zip(cov.parameters, cov.data_sd, strict=True))
    assert data["torque_motor.magnetic_stiffness"] > 10.0
    assert np.all(np.abs(cov.correlation) <= 1.0 + 1e-9)
    assert EXPERIMENT_TARGETS.linearity.weight == 0.0
    with pytest.raises(InputRangeError, match="prior_log_sd"):
        parameter_covariance(PAPER_VALVE, prior_log_sd=0.0)


def test_success_only_when_every_reported_target_is_met():
    tg = CalibrationTargets()
    lines = evaluate_targets(PAPER_VALVE, tg)
    # every line at its target: nothing missed
    exact = tuple(dataclasses.replace(t, achieved=t.target) for t in lines)
    assert first_missed(exact, tg) is None
    # a 58.37 um threshold (the full eq 24 check of a fit whose linearised
    # criterion looked fine) misses its 61 +- 0.1 um target: named
    low = tuple(
        dataclasses.replace(t, achieved=58.37e-6)
        if t.name == "threshold_clearance"
        else t
        for t in exact
    )
    assert first_missed(low, tg) == "threshold_clearance"
    # the paper's preset meets eq 24 (61.02 um) and the dynamics, but not the
    # published 2.8 % linearity (1.12 %, docs/model.md: unreachable here), the
    # first missed in priority order
    assert first_missed(lines, tg) == "linearity"
    rep = calibrate(PAPER_VALVE, tg, max_evaluations=1)
    assert rep.success is False
    assert rep.missed == "linearity"
    assert "linearity missed" in rep.message
