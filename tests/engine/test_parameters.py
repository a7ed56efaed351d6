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


def test_every_overridable_parameter_has_a_physical_range():
    from engine.parameters import PARAMETER_RANGES, check_parameters

    names = set(override_names()) - {
        "wear.erosion_curve_distances",
        "wear.erosion_curve_rates",
    }
    assert set(PARAMETER_RANGES) == names
    for preset in PRESETS.values():
        check_parameters(preset)  # the presets are inside every range


@pytest.mark.parametrize(
    ("key", "value", "words"),
    [
        ("torque_motor.flow_force_sign", 5.0, "exactly -1 or 1"),
        ("torque_motor.flow_force_sign", 0.5, "exactly -1 or 1"),
        ("wear.eroded_density", 1e-3, "500 <= value <= 25000"),
        ("oil.density", 10.0, "600 <= value <= 1500"),
        ("spool.overlap", 1e300, "0 <= value <= 0.0005"),
        ("pilot.initial_clearance", 1.0, "5e-06 <= value <= 0.0005"),
        ("spool.friction_force", 1e4, "0 <= value <= 200"),
    ],
)
def test_out_of_range_override_names_the_field_and_range(key, value, words):
    with pytest.raises(InputRangeError) as info:
        with_overrides(PAPER_VALVE, {key: value})
    assert info.value.name == key
    assert words in info.value.allowed
    assert "(SI): " in info.value.allowed  # followed by the reason


def test_flow_force_sign_minus_one_is_allowed():
    v = with_overrides(PAPER_VALVE, {"torque_motor.flow_force_sign": -1.0})
    assert v.torque_motor.flow_force_sign == -1.0


def test_return_pressure_above_supply_is_a_clear_error():
    with pytest.raises(InputRangeError) as info:
        with_overrides(PAPER_VALVE, {"supply.return_pressure": 25e6})
    assert info.value.name == "supply.return_pressure"
    assert "below supply pressure" in info.value.allowed
    with pytest.raises(InputRangeError) as info:
        with_overrides(PAPER_VALVE, {"supply.supply_pressure": 0.4e6})
    assert info.value.name == "supply.supply_pressure"
    # a type built directly (not through overrides) is refused by the model too
    from engine import dynamics, parameters
    from engine.commands import CurrentCommand

    direct = dataclasses.replace(
        PAPER_VALVE,
        supply=parameters.Supply(supply_pressure=21e6, return_pressure=22e6),
    )
    with pytest.raises(InputRangeError, match=r"supply\.return_pressure"):
        dynamics.simulate(direct, CurrentCommand.square_wave(), 0.01)


def test_fixed_threshold_must_be_above_the_initial_clearance():
    with pytest.raises(InputRangeError) as info:
        with_overrides(PAPER_VALVE, {"wear.failure_threshold": 40e-6})
    assert info.value.name == "wear.failure_threshold"
    assert "a new valve must be healthy" in info.value.allowed


def test_flow_gain_override_takes_effect_through_eq21():
    p = PAPER_VALVE.pilot
    v = with_overrides(PAPER_VALVE, {"pilot.flow_gain": 0.08})
    expected = fixed_orifice_conductance_from_flow_gain(
        0.08, p.nozzle_diameter, p.nozzle_discharge_coefficient, 50e-6, 20.5e6, 1070.0
    )
    assert v.pilot.fixed_orifice_conductance == pytest.approx(expected, rel=1e-12)
    assert v.pilot.fixed_orifice_conductance < p.fixed_orifice_conductance
    # the answer changes with it: the flow gain reaches the dynamics
    from engine import model

    kqp = model._coefficients(v, 50e-6, "linearised").kqp
    assert kqp == pytest.approx(0.08, rel=1e-9)
    with pytest.raises(InputRangeError) as info:
        with_overrides(
            PAPER_VALVE,
            {"pilot.flow_gain": 0.08, "pilot.fixed_orifice_conductance": 2e-8},
        )
    assert info.value.name == "pilot.flow_gain"
    assert "not both" in info.value.allowed
    with pytest.raises(InputRangeError) as info:
        with_overrides(PAPER_VALVE, {"pilot.flow_gain": 5.0})  # above stiff-orifice
    assert info.value.name == "pilot.flow_gain"
    assert "eq 21" in info.value.allowed
