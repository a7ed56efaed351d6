"""Eq 24 threshold: a type that cannot be healthy when new is refused."""

import pytest

from engine.exceptions import InputRangeError
from engine.parameters import PAPER_VALVE, with_overrides
from engine.threshold import check_healthy_when_new
from tests import accuracy


def test_paper_valve_is_healthy_when_new():
    res = check_healthy_when_new(PAPER_VALVE)
    # 61.0156 um (the shipped tables'), to the point search's bracket
    assert res.clearance == pytest.approx(61.015625e-6, abs=accuracy.SEARCH_UM * 1e-6)


def test_weak_torque_motor_fails_when_new_and_is_refused():
    # K_t = 0.3 N m/A: 60 mA no longer reaches 80 % of 21 MPa on a new valve, so
    # the steady-state error criterion (20 %) fails at the install clearance
    weak = with_overrides(PAPER_VALVE, {"torque_motor.torque_constant": 0.3})
    with pytest.raises(InputRangeError) as info:
        check_healthy_when_new(weak)
    err = info.value
    assert err.name == "threshold_clearance"
    assert err.value == pytest.approx(50e-6)
    assert "steady_state_error" in (err.detail or "")
    assert "cannot be healthy" in (err.detail or "")
