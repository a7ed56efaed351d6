"""Two nozzle gaps, per-nozzle erosion, duty profiles and the frequency response.

Figures checked against the independent audit of the two-gap model: at 60 mA the
approached face erodes 5.7x faster than the far one; the level-6 dynamic rate is
1.97e-9 at 30 mA and 1.35e-9 at 0 mA against Table 4's 2.745e-9 at 60 mA.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from engine import commands as cm
from engine import duty, frequency, jacobian, metrics, model, quasi_static
from engine.dynamics import simulate
from engine.exceptions import InputRangeError
from engine.life import paper_depth_per_cycle, valve_depth_per_cycle
from engine.parameters import PAPER_VALVE, STEEL_VALVE, Wear
from engine.threshold import cached_failure_threshold, failure_threshold
from engine.units import MICROMETRE, MILLIAMPERE

X0 = PAPER_VALVE.pilot.initial_clearance


def _with_wear(**changes: object) -> object:
    return dataclasses.replace(
        PAPER_VALVE, wear=dataclasses.replace(PAPER_VALVE.wear, **changes)
    )


# ------------------------------------------------------------------ two gaps
def test_equal_gaps_are_the_one_clearance_model_exactly() -> None:
    cmd = cm.CurrentCommand.square_wave(0.06, 0.2)
    one = simulate(PAPER_VALVE, cmd, 0.3, clearance=55 * MICROMETRE)
    two = simulate(PAPER_VALVE, cmd, 0.3, clearance=(55 * MICROMETRE,) * 2)
    assert np.array_equal(one.states, two.states)
    assert two.clearance_by_nozzle == (55 * MICROMETRE, 55 * MICROMETRE)


def test_rhs_mirrors_when_gaps_and_flapper_swap() -> None:
    """Gaps (a, b) at +i and state s equal gaps (b, a) at -i and the mirrored
    state, row by row (spool centred, so both chambers are alike)."""
    a, b = 58 * MICROMETRE, 51 * MICROMETRE
    y = np.array([8e-6 / 0.017, 0.2, 9e6, 4e6, 0.0, 0.0, 0.5e6])
    mirror = np.array([-y[0], -y[1], y[3], y[2], 0.0, 0.0, 0.5e6])
    plus = model.rhs(0.0, y, PAPER_VALVE, (a, b), cm.CurrentCommand.step(0.03))
    minus = model.rhs(0.0, mirror, PAPER_VALVE, (b, a), cm.CurrentCommand.step(-0.03))
    assert minus[0] == pytest.approx(-plus[0], rel=1e-12)
    assert minus[1] == pytest.approx(-plus[1], rel=1e-9)
    assert minus[2] == pytest.approx(plus[3], rel=1e-12)
    assert minus[3] == pytest.approx(plus[2], rel=1e-12)


def test_jacobian_with_two_gaps_matches_central_differences() -> None:
    gaps = (57 * MICROMETRE, 52 * MICROMETRE)
    cmd = cm.CurrentCommand.step(0.03)
    y = np.array([6e-6 / 0.017, 0.1, 8e6, 5e6, 2e-6, 0.001, 9e6])
    j = jacobian.jacobian(0.0, y, PAPER_VALVE, gaps, cmd)
    scale = np.array([1e-3, 1.0, 1e6, 1e6, 1e-4, 1e-2, 1e6])
    for k in range(7):
        h = 1e-6 * scale[k]
        up, down = y.copy(), y.copy()
        up[k] += h
        down[k] -= h
        col = (
            model.rhs(0.0, up, PAPER_VALVE, gaps, cmd)
            - model.rhs(0.0, down, PAPER_VALVE, gaps, cmd)
        ) / (2 * h)
        assert np.allclose(j[:, k], col, rtol=1e-5, atol=1e-6 * np.abs(col).max())


def test_rest_state_has_each_nozzles_own_null_pressure() -> None:
    y = model.initial_state(PAPER_VALVE, (60 * MICROMETRE, 50 * MICROMETRE))
    assert y[2] < y[3]  # the wider gap bleeds more: lower back pressure
    assert y[3] == pytest.approx(model.initial_state(PAPER_VALVE)[2], rel=1e-12)


def test_gaps_are_validated() -> None:
    with pytest.raises(InputRangeError):
        model.check_gaps(PAPER_VALVE, (50e-6,))
    with pytest.raises(InputRangeError):
        model.check_gaps(PAPER_VALVE, (50e-6, 0.0))
    assert model.check_gaps(PAPER_VALVE, None) == (X0, X0)


# ----------------------------------------------------------- per-face rates
def test_face_rates_reproduce_the_audit() -> None:
    e1, e2 = duty.face_erosion_rates(PAPER_VALVE, 60 * MILLIAMPERE)
    assert e1 == pytest.approx(2.7452e-9, rel=1e-9)  # Table 4's dynamic rate
    assert e1 / e2 == pytest.approx(5.7, rel=0.02)
    e30, _ = duty.face_erosion_rates(PAPER_VALVE, 30 * MILLIAMPERE)
    assert e30 == pytest.approx(1.97e-9, rel=0.005)
    z1, z2 = duty.face_erosion_rates(PAPER_VALVE, 0.0)
    assert z1 == pytest.approx(1.35e-9, rel=1e-9)  # E(50 µm): the flapper is centred
    assert z1 == pytest.approx(z2, rel=1e-12)


def test_bipolar_duty_wears_both_sides_alike() -> None:
    bipolar = _with_wear(
        erosion="per_nozzle",
        duty_names=("left", "right"),
        duty_currents=(0.06, -0.06),
        duty_times=(60.0, 60.0),
    )
    k1, k2 = duty.nozzle_depth_per_cycle(bipolar)
    # equal to within the spool's one-sided pressure feedback (0.9 %): at -60 mA
    # the spool rests on its stop with the brake at return pressure
    assert k1 == pytest.approx(k2, rel=0.01)
    unipolar = _with_wear(erosion="per_nozzle")
    u1, u2 = duty.nozzle_depth_per_cycle(unipolar)
    assert u1 / u2 == pytest.approx(5.74, rel=0.01)
    # a duty held at zero current: exactly equal
    idle = _with_wear(erosion="per_nozzle", duty_currents=(0.0,), duty_times=(100.0,))
    i1, i2 = duty.nozzle_depth_per_cycle(idle)
    assert i1 == pytest.approx(i2, rel=1e-12)
    assert i1 == pytest.approx(100.0 * 1.35e-9 / 1070.0, rel=1e-9)


def test_paper_duty_and_symmetric_erosion_are_the_paper() -> None:
    assert not duty.uses_duty_model(PAPER_VALVE)
    k1, k2 = duty.nozzle_depth_per_cycle(PAPER_VALVE)
    assert k1 == k2 == pytest.approx(paper_depth_per_cycle(), rel=1e-12)
    assert valve_depth_per_cycle(PAPER_VALVE) == pytest.approx(3.07873e-10, rel=1e-5)
    profile = duty.duty_profile(PAPER_VALVE)
    assert [(s.current, s.duration) for s in profile.segments] == [(0.06, 120.0)]


def test_steel_duty_is_the_sum_over_its_segments() -> None:
    profile = duty.duty_profile(STEEL_VALVE)
    assert profile.total_time == 1200.0
    assert [s.name for s in profile.segments] == [
        "pressurised idle",
        "taxi braking",
        "landing braking",
        "parking brake",
    ]
    k1 = k2 = 0.0
    for s in profile.segments:
        e1, e2 = duty.face_erosion_rates(STEEL_VALVE, s.current)
        k1 += s.duration * e1 / 7850.0
        k2 += s.duration * e2 / 7850.0
    assert duty.nozzle_depth_per_cycle(STEEL_VALVE) == pytest.approx((k1, k2))
    assert valve_depth_per_cycle(STEEL_VALVE) == pytest.approx(0.5 * (k1 + k2))
    assert k1 > k2
    assert duty.DutyProfile.from_dict(profile.to_dict()) == profile


def test_bad_duty_is_rejected() -> None:
    with pytest.raises(InputRangeError):
        duty.duty_profile(_with_wear(duty_currents=(0.06,), duty_times=(1.0, 2.0)))
    with pytest.raises(InputRangeError):
        duty.duty_profile(_with_wear(duty_currents=(0.06,), duty_times=(0.0,)))
    with pytest.raises(InputRangeError):
        duty.duty_profile(_with_wear(erosion="sideways"))
    with pytest.raises(InputRangeError):
        duty.face_erosion_rates(PAPER_VALVE, 1.0)


def test_duty_table_round_trip_and_nodes() -> None:
    table = duty.duty_rate_table(STEEL_VALVE)
    again = duty.DutyRateTable.from_dict(table.to_dict())
    assert again == table
    assert table(X0) == pytest.approx(
        duty.nozzle_depth_per_cycle(STEEL_VALVE), rel=1e-12
    )
    node = table.clearances[10]
    assert again(node) == pytest.approx(
        duty.nozzle_depth_per_cycle(STEEL_VALVE, node), rel=1e-12
    )
    assert again.mean_depth(np.array([node]))[0] == pytest.approx(
        0.5 * sum(again(node)), rel=1e-12
    )
    with pytest.raises(InputRangeError):
        table(10 * MICROMETRE)


def test_nozzle_gaps_keep_the_mean() -> None:
    g1, g2 = duty.nozzle_gaps(np.array([50e-6, 55e-6]), 50e-6, (3.0, 1.0))
    assert np.allclose(0.5 * (g1 + g2), [50e-6, 55e-6], rtol=1e-14)
    assert g1[1] - 50e-6 == pytest.approx(3 * (g2[1] - 50e-6))


# -------------------------------------------------- threshold in two gaps
def test_per_nozzle_threshold_lies_on_the_eq24_boundary() -> None:
    th = cached_failure_threshold(STEEL_VALVE)
    assert th.clearance_by_nozzle is not None
    g1, g2 = th.clearance_by_nozzle
    assert 0.5 * (g1 + g2) == pytest.approx(th.clearance, rel=1e-12)
    assert g1 > th.clearance > g2
    # the criterion fails at the boundary, not 0.1 µm (mean) before it
    k = duty.nozzle_depth_per_cycle(STEEL_VALVE)
    at = metrics.pulse_metrics(STEEL_VALVE, (g1, g2), width=0.2, duration=0.2)
    before = [float(v) for v in duty.nozzle_gaps(th.clearance - 0.1e-6, X0, k)]
    ok = metrics.pulse_metrics(
        STEEL_VALVE, (before[0], before[1]), width=0.2, duration=0.2
    )
    assert th.governing_criterion == "steady_state_error"
    assert at.steady_state_error > 0.2 > ok.steady_state_error
    # symmetric erosion keeps the paper's 61.02 µm with the same dynamics
    sym = dataclasses.replace(
        STEEL_VALVE, wear=dataclasses.replace(STEEL_VALVE.wear, erosion="symmetric")
    )
    s = failure_threshold(sym)
    assert s.clearance == pytest.approx(61.015625 * MICROMETRE, abs=0.06e-6)
    assert s.clearance_by_nozzle is None
    assert th.clearance < s.clearance


def test_dead_zone_and_null_follow_the_gaps() -> None:
    th = cached_failure_threshold(STEEL_VALVE)
    assert th.clearance_by_nozzle is not None
    new = metrics.valve_static_metrics(STEEL_VALVE)
    worn = metrics.valve_static_metrics(STEEL_VALVE, clearance=th.clearance_by_nozzle)
    sym = metrics.valve_static_metrics(STEEL_VALVE, clearance=th.clearance)
    assert new.dead_zone == pytest.approx(3.2e-3, abs=0.05e-3)
    assert worn.dead_zone > sym.dead_zone > new.dead_zone
    assert quasi_static.null_current(STEEL_VALVE) == 0.0
    g1, g2 = th.clearance_by_nozzle
    i0 = quasi_static.null_current(STEEL_VALVE, (g1, g2))
    m = STEEL_VALVE.torque_motor
    # hand: K_net (g1 - g2) / (2 r K_t), K_net with the flow-force term at the mean
    kf = 8 * math.pi * 0.017**2 * 0.7**2 * 20.5e6 * 0.5 * (g1 + g2)
    k_net = m.spring_tube_stiffness - m.magnetic_stiffness - m.flow_force_sign * kf
    assert i0 == pytest.approx(k_net * (g1 - g2) / (2 * 0.017 * m.torque_constant))
    assert i0 > 0.0


def test_paper_preset_keeps_its_wear_settings() -> None:
    assert PAPER_VALVE.wear == Wear()
    assert PAPER_VALVE.wear.erosion == "symmetric"
    assert STEEL_VALVE.wear.erosion == "per_nozzle"


# -------------------------------------------------------- frequency response
def test_low_frequency_gain_is_the_static_slope() -> None:
    r = frequency.frequency_response(PAPER_VALVE, frequencies=(1.0, 2.0))
    sc = quasi_static.static_characteristic(PAPER_VALVE, np.linspace(0, 0.04, 401))
    i = sc.currents
    sel = (i >= 0.024) & (i <= 0.036)
    slope = np.polyfit(i[sel], sc.rising[sel], 1)[0]
    assert r.gain[0] == pytest.approx(slope, rel=0.1)
    assert r.gain_db[0] == 0.0
    assert r.phase_deg[0] == 0.0


def test_frequency_table_round_trip_and_wear_lowers_the_bandwidth() -> None:
    table = frequency.frequency_table(PAPER_VALVE)
    again = frequency.FrequencyTable.from_dict(table.to_dict())
    assert again == table
    k = table.clearances.index(X0)
    direct = frequency.frequency_response(PAPER_VALVE, X0)
    assert table.bandwidth[k] == pytest.approx(direct.bandwidth, rel=1e-12)
    assert table.gain_db[k][0] == 0.0
    at = table.at(X0)
    assert at["bandwidth"] == table.bandwidth[k]
    worn = table.clearances.index(X0 + 12 * MICROMETRE)
    assert table.bandwidth[worn] < table.bandwidth[k]
    assert table.phase_90[worn] > table.phase_90[k]
    mid = table.at(X0 + 1 * MICROMETRE)["bandwidth"]
    assert mid == pytest.approx(0.5 * (table.bandwidth[k] + table.bandwidth[k + 1]))
    with pytest.raises(InputRangeError):
        table.at(X0 + 40 * MICROMETRE)


def test_steel_frequency_table_runs_along_the_wear_path() -> None:
    table = frequency.frequency_table(STEEL_VALVE)
    k = duty.nozzle_depth_per_cycle(STEEL_VALVE)
    for s, g1, g2 in zip(table.clearances, table.gaps_1, table.gaps_2, strict=True):
        if s > X0:
            e1, e2 = duty.nozzle_gaps(s, X0, k)
            assert (g1, g2) == pytest.approx((float(e1), float(e2)))
        else:
            assert g1 == g2 == s


def test_pilot_response_from_the_jacobian() -> None:
    """At a slow sine the linearised flapper follows the blocked-load torque
    balance, the quasi-static model's flapper slope; wear lowers the pilot's
    bandwidth."""
    r = frequency.pilot_response(PAPER_VALVE, frequencies=(0.01, 1.0, 1e3))
    sc = quasi_static.static_characteristic(
        PAPER_VALVE, np.array([0.0, 0.0295, 0.0305])
    )
    slope = (sc.flapper_offset[2] - sc.flapper_offset[1]) / 0.001
    assert abs(r.flapper[0]) == pytest.approx(slope, rel=0.02)
    assert abs(r.flapper[0].imag) < 1e-2 * abs(r.flapper[0])
    worn = frequency.pilot_response(PAPER_VALVE, 61e-6, frequencies=(1.0, 1e4))
    new = frequency.pilot_response(PAPER_VALVE, frequencies=(1.0, 1e4))
    assert worn.flapper_bandwidth < new.flapper_bandwidth


def test_frequency_inputs_are_checked() -> None:
    with pytest.raises(InputRangeError):
        frequency.frequency_response(PAPER_VALVE, amplitude=0.05)
    with pytest.raises(InputRangeError):
        frequency.frequency_response(PAPER_VALVE, frequencies=(2.0, 1.0))
    with pytest.raises(InputRangeError):
        frequency.frequency_response(PAPER_VALVE, bias=-0.01)
