"""Parameter sets: Table 1 values in SI, derived values, immutability, overrides."""

import dataclasses
import math

import pytest
from numpy.testing import assert_allclose

from engine.exceptions import InputRangeError
from engine.parameters import (
    PAPER_VALVE,
    PRESETS,
    STEEL_VALVE,
    fixed_orifice_conductance_from_flow_gain,
    get_preset,
    override_names,
    with_overrides,
)


def test_table1_values_in_si():
    v = PAPER_VALVE
    assert v.torque_motor.armature_inertia == 1.2e-7
    assert v.torque_motor.spring_tube_stiffness == 20.85
    assert v.pilot.flapper_length == 0.017
    assert v.pilot.initial_clearance == pytest.approx(5e-5)
    assert v.spool.control_area == 2.87e-5
    assert v.spool.feedback_area == 3.74e-6
    # Table 1 prints N/m; N/mm is the physical reading (model.md section 2).
    assert v.spool.spring_stiffness == 20.6e3
    assert v.spool.flow_force_stiffness == 2.58e3
    assert v.brake.volume == pytest.approx(4e-4)  # 400 mL
    assert v.supply.supply_pressure == 21e6
    assert v.supply.return_pressure == 0.5e6


def test_nozzle_diameter_derived_from_nozzle_area():
    # d_N = sqrt(4 A_p / pi) = 0.600 mm (model.md section 2)
    assert_allclose(PAPER_VALVE.pilot.nozzle_diameter, 0.600e-3, rtol=1e-3)


def test_fixed_orifice_conductance_reproduces_table1_flow_gain():
    p = PAPER_VALVE.pilot
    cja = fixed_orifice_conductance_from_flow_gain(
        p.flow_gain,
        p.nozzle_diameter,
        p.nozzle_discharge_coefficient,
        p.initial_clearance,
        20.5e6,
        1070.0,
    )
    # model.md: a = 2.62 at 50 um, C_jA_j = 2.51e-8 m^2
    assert_allclose(cja, 2.51e-8, rtol=5e-3)
    assert_allclose(p.fixed_orifice_conductance, cja, rtol=1e-3)
    a = p.nozzle_discharge_coefficient * math.pi * p.nozzle_diameter * 5e-5 / cja
    assert_allclose(a, 2.62, rtol=2e-3)


def test_presets_are_frozen_and_hashable():
    with pytest.raises(dataclasses.FrozenInstanceError):
        PAPER_VALVE.spool.overlap = 1.0  # type: ignore[misc]
    assert hash(PAPER_VALVE) != hash(STEEL_VALVE)
    assert set(PRESETS) == {"nfpsv-paper", "nfpsv-steel"}
    assert get_preset("nfpsv-steel").wear.eroded_density == 7850.0
    with pytest.raises(InputRangeError, match="nfpsv-paper"):
        get_preset("nope")


def test_with_overrides_makes_a_new_type_and_leaves_the_base():
    new = with_overrides(PAPER_VALVE, {"spool.overlap": 30e-6}, name="custom")
    assert new.spool.overlap == 30e-6
    assert new.name == "custom"
    assert PAPER_VALVE.spool.overlap == pytest.approx(33.8724e-6)
    assert "spool.overlap" in override_names()


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("spool.nope", 1.0),
        ("spool.overlap", float("nan")),
        ("spool.mass", -1.0),
        ("spool.mass", True),
        ("spool.overlap", -1e-6),
    ],
)
def test_with_overrides_rejects_bad_input(key, value):
    with pytest.raises(InputRangeError):
        with_overrides(PAPER_VALVE, {key: value})
