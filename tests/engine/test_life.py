"""Service life (Table 4), history integration, remaining life, Monte Carlo, fleet.

Everything here is closed-form arithmetic with the paper's numbers passed in
(``depth_per_cycle``, ``threshold``, ``erosion_rate``), so no test in this file runs
the valve dynamics. The model-coupled checks are in ``test_erosion.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import engine.uncertainty as uncertainty
from engine.erosion import TABLE4_DYNAMIC_RATE
from engine.exceptions import InputRangeError
from engine.fleet import fleet_remaining_life
from engine.forecast import Forecast, remaining_life
from engine.history import clearance_history, validate_history
from engine.life import paper_depth_per_cycle, service_life
from engine.parameters import PAPER_VALVE, STEEL_VALVE
from engine.threshold import health_index
from engine.uncertainty import Uncertainty, remaining_life_distribution

UM = 1e-6
K = paper_depth_per_cycle()  # 120 s * 2.7452e-9 / 1070 = 3.07873e-10 m per cycle
LN2 = math.log(2.0)
X0 = 50 * UM
TH = 61 * UM
REL = 1e-9


def rl(cycles, levels, **kw):  # type: ignore[no-untyped-def]
    kw.setdefault("initial_clearance", X0)
    kw.setdefault("depth_per_cycle", K)
    kw.setdefault("threshold", TH)
    return remaining_life(None, cycles, levels, **kw)


def ch(cycles, levels, **kw):  # type: ignore[no-untyped-def]
    kw.setdefault("initial_clearance", X0)
    kw.setdefault("depth_per_cycle", K)
    return clearance_history(None, cycles, levels, **kw)


# ------------------------------------------------------------------ Table 4
def test_depth_per_cycle_paper() -> None:
    assert paper_depth_per_cycle() == pytest.approx(3.07873e-10, rel=2e-6)


def test_table4_row_by_row() -> None:
    # nfpsv-paper: rho_e 1070, T_0 120 s; M 500, n_i 10, start level 6, 11 um.
    result = service_life(PAPER_VALVE, erosion_rate=TABLE4_DYNAMIC_RATE)
    assert [r.level for r in result.rows] == [6, 7, 8, 9]
    lives = [r.single_level_life for r in result.rows]
    # Table 4 prints 35729 / 17866 / 8932 / 4466; its 17866 comes from its rounded
    # 5.490e-9 (exact doubling gives 17864.5 -> 17865), hence +-1.
    for ours, paper in zip(lives, [35729, 17866, 8932, 4466], strict=True):
        assert abs(ours - paper) <= 1
    depths = [r.erosion / UM for r in result.rows]
    for ours, paper in zip(depths, [1.5394, 3.0787, 6.1575, 0.2244], strict=True):
        assert ours == pytest.approx(paper, abs=5e-4)
    assert [r.flight_cycles for r in result.rows[:3]] == [5000.0] * 3
    assert result.rows[3].flight_cycles == pytest.approx(91.13, abs=0.01)
    assert [r.erosion_rate for r in result.rows] == pytest.approx(
        [2.7452e-9, 5.4904e-9, 1.09808e-8, 2.19616e-8], rel=1e-12
    )
    assert result.service_life_flight_cycles == 15091
    assert sum(r.erosion for r in result.rows) == pytest.approx(11 * UM, rel=1e-12)


def test_steel_preset_is_shorter() -> None:
    paper = service_life(PAPER_VALVE, erosion_rate=TABLE4_DYNAMIC_RATE)
    steel = service_life(STEEL_VALVE, erosion_rate=TABLE4_DYNAMIC_RATE)
    # k scales with T_0/rho_e: (1200/7850)/(120/1070) = 1.363
    ratio = (1200 / 7850) / (120 / 1070)
    assert steel.rows[0].single_level_life_exact == pytest.approx(
        paper.rows[0].single_level_life_exact / ratio, rel=1e-12
    )
    assert steel.service_life_flight_cycles == 12803


def test_service_life_holds_at_level_12_and_validates() -> None:
    result = service_life(PAPER_VALVE, start_level=12, erosion_rate=TABLE4_DYNAMIC_RATE)
    assert len(result.rows) == 1
    assert result.exact == pytest.approx(11 * UM / (K * 64), rel=1e-12)
    with pytest.raises(InputRangeError, match="start_level"):
        service_life(PAPER_VALVE, start_level=13, erosion_rate=TABLE4_DYNAMIC_RATE)
    with pytest.raises(InputRangeError, match="flights_per_maintenance"):
        service_life(
            PAPER_VALVE, flights_per_maintenance=0, erosion_rate=TABLE4_DYNAMIC_RATE
        )
    with pytest.raises(InputRangeError, match="erosion_allowance"):
        service_life(PAPER_VALVE, erosion_allowance=-1.0, erosion_rate=1e-9)


# ------------------------------------------------------ hand-computed histories
def test_worked_example_model_md_section_7() -> None:
    # samples at 0 (level 6) and 4000 (level 8), as-of 5000, threshold 61 um
    est = ch([0, 4000], [6, 8], as_of_cycles=5000)
    first = 4000 * K * (4 - 1) / (2 * LN2)
    second = 1000 * 4 * K
    assert first / UM == pytest.approx(2.66500, abs=5e-6)
    assert second / UM == pytest.approx(1.23149, abs=5e-6)
    assert est.clearance / UM == pytest.approx(53.8965, abs=5e-5)
    assert est.clearance == pytest.approx(X0 + first + second, rel=REL)
    rows = est.ledger.rows()
    assert [(r.from_flight_cycles, r.to_flight_cycles) for r in rows] == [
        (0.0, 4000.0),
        (4000.0, 5000.0),
    ]
    assert [(r.level_start, r.level_end) for r in rows] == [(6.0, 8.0), (8.0, 8.0)]
    assert [r.erosion for r in rows] == pytest.approx([first, second], rel=REL)

    hold = rl([0, 4000], [6, 8], as_of_cycles=5000)
    expected = (TH - X0 - first - second) / (4 * K)
    assert hold.remaining_flight_cycles_exact == pytest.approx(expected, rel=REL)
    assert hold.remaining_flight_cycles == 5768

    sched = rl(
        [0, 4000], [6, 8], as_of_cycles=5000, forecast=Forecast(scenario="schedule")
    )
    x9000 = X0 + first + second + 4000 * 4 * K
    expected = 4000 + (TH - x9000) / (8 * K)
    assert sched.remaining_flight_cycles_exact == pytest.approx(expected, rel=REL)
    assert sched.remaining_flight_cycles == 4884


def test_steady_history() -> None:
    # install 0; level 7 at 1000 and 3000; as-of 5000: 5000 cycles at 2k per cycle
    est = ch([1000, 3000], [7, 7], as_of_cycles=5000)
    assert est.erosion == pytest.approx(5000 * 2 * K, rel=REL)
    assert len(est.ledger) == 3  # install->1000 (held), 1000->3000, 3000->5000
    r = rl([1000, 3000], [7, 7], as_of_cycles=5000)
    assert r.remaining_flight_cycles_exact == pytest.approx(
        (TH - X0 - 10000 * K) / (2 * K), rel=REL
    )


def test_improving_history() -> None:
    # install 100 at level 9 (sampled at install), 7 at 2100, as-of 3100
    est = ch([100, 2100], [9, 7], install_cycles=100, as_of_cycles=3100)
    exposure = 2000 * (2.0 - 8.0) / (-2 * LN2) + 1000 * 2.0
    assert est.exposure == pytest.approx(exposure, rel=REL)
    assert est.erosion == pytest.approx(exposure * K, rel=REL)
    assert len(est.ledger) == 2  # the sample at the install count adds no interval
    r = rl([100, 2100], [9, 7], install_cycles=100, as_of_cycles=3100)
    assert r.remaining_flight_cycles_exact == pytest.approx(
        (TH - X0 - exposure * K) / (2 * K), rel=REL
    )


def test_first_sample_after_install_holds_back_to_install() -> None:
    # installed at 0, first sample at 1000 cycles (level 8), fractional second level
    est = ch([1000, 1500], [8, 8.5], as_of_cycles=1500)
    exposure = 1000 * 4 + 500 * 4 * (2**0.5 - 1) / (0.5 * LN2)
    assert est.exposure == pytest.approx(exposure, rel=REL)
    assert est.ledger.level_start.tolist() == [8.0, 8.0]


def test_sample_at_install_count_only() -> None:
    est = ch([250], [6], install_cycles=250, as_of_cycles=250)
    assert est.erosion == 0.0
    assert len(est.ledger) == 0
    r = rl([250], [6], install_cycles=250)
    assert r.remaining_flight_cycles_exact == pytest.approx((TH - X0) / K, rel=REL)
    assert r.health == 1.0


def test_future_levels_scenario() -> None:
    # after the last sample (level 6 at 0): linear to 8 at 2000, then held
    r = rl(
        [0],
        [6],
        forecast=Forecast(scenario="future", future_cycles=[2000], future_levels=[8]),
    )
    first = 2000 * (4 - 1) / (2 * LN2)
    expected = 2000 + ((TH - X0) / K - first) / 4
    assert r.remaining_flight_cycles_exact == pytest.approx(expected, rel=REL)
    with pytest.raises(InputRangeError, match="future_cycles"):
        rl(
            [0, 100],
            [6, 6],
            forecast=Forecast(scenario="future", future_cycles=[50], future_levels=[7]),
        )
    with pytest.raises(InputRangeError, match="future"):
        rl([0], [6], forecast=Forecast(future_cycles=[50], future_levels=[7]))


def test_as_of_inside_the_history_uses_later_samples_for_the_path() -> None:
    est = ch([0, 4000], [6, 8], as_of_cycles=2000)
    # level at 2000 is 7 on the linear path
    expected = 2000 * (2 - 1) / (1 * LN2)
    assert est.exposure == pytest.approx(expected, rel=REL)
    r = rl([0, 4000], [6, 8], as_of_cycles=2000)
    full = rl([0, 4000], [6, 8], as_of_cycles=4000)
    assert r.remaining_flight_cycles_exact == pytest.approx(
        full.remaining_flight_cycles_exact + 2000, rel=REL
    )


def test_passed_threshold_is_zero_and_failed() -> None:
    r = rl([0], [12], as_of_cycles=1_000_000)
    assert r.failed
    assert r.remaining_flight_cycles == 0
    assert r.remaining_flight_cycles_exact == 0.0
    assert r.health == 0.0


def test_unsorted_input_and_identical_repeats() -> None:
    a = ch([4000, 0, 4000], [8, 6, 8], as_of_cycles=5000, sample_ids=["b", "a", "c"])
    b = ch([0, 4000], [6, 8], as_of_cycles=5000)
    assert a.clearance == b.clearance
    assert a.history.sample_ids == ("a", "b")


# ----------------------------------------------------------------- properties
histories = st.lists(
    st.tuples(
        st.integers(min_value=0, max_value=50_000),
        st.floats(min_value=-2, max_value=12, allow_nan=False),
    ),
    min_size=1,
    max_size=12,
    unique_by=lambda t: t[0],
)


@settings(max_examples=150, deadline=None)
@given(histories, st.floats(min_value=0, max_value=60_000), st.integers(0, 60_000))
def test_splitting_an_interval_leaves_erosion_unchanged(
    samples: list[tuple[int, float]], split: float, extra: int
) -> None:
    # a sample placed on the level path (interpolated between samples, the first
    # level before them, the last after) changes nothing, wherever it falls
    cycles = np.array([c for c, _ in samples], dtype=float)
    levels = np.array([lv for _, lv in samples])
    as_of = float(cycles.max() + extra)
    if split in set(cycles.tolist()):
        return
    base = ch(cycles, levels, as_of_cycles=as_of)
    order = np.argsort(cycles)
    level_at = float(np.interp(split, cycles[order], levels[order]))
    more = ch(np.append(cycles, split), np.append(levels, level_at), as_of_cycles=as_of)
    assert more.erosion == pytest.approx(base.erosion, rel=1e-10, abs=1e-20)
    assert float(np.sum(more.ledger.erosion)) == pytest.approx(more.erosion, rel=1e-10)
    if len(more.ledger):
        assert more.ledger.to_flight_cycles[-1] == as_of


@settings(max_examples=150, deadline=None)
@given(
    histories,
    st.integers(min_value=0, max_value=11),
    st.floats(min_value=0.01, max_value=3),
    st.integers(min_value=1, max_value=20_000),
    st.sampled_from(["hold", "schedule"]),
)
def test_remaining_never_increases(
    samples: list[tuple[int, float]],
    which: int,
    rise: float,
    later: int,
    scenario: str,
) -> None:
    cycles = np.array([c for c, _ in samples], dtype=float)
    levels = np.array([lv for _, lv in samples])
    as_of = float(cycles.max())
    base = rl(cycles, levels, as_of_cycles=as_of, forecast=Forecast(scenario=scenario))
    worse = levels.copy()
    worse[which % len(worse)] = min(12.0, worse[which % len(worse)] + rise)
    raised = rl(cycles, worse, as_of_cycles=as_of, forecast=Forecast(scenario=scenario))
    assert (
        raised.remaining_flight_cycles_exact
        <= base.remaining_flight_cycles_exact * (1 + 1e-12)
    )
    passed = rl(
        cycles, levels, as_of_cycles=as_of + later, forecast=Forecast(scenario=scenario)
    )
    assert passed.remaining_flight_cycles_exact <= base.remaining_flight_cycles_exact
    if not base.failed:
        assert passed.remaining_flight_cycles_exact < base.remaining_flight_cycles_exact


def test_schedule_never_longer_than_hold() -> None:
    for levels in ([6], [9], [6, 7.5], [12]):
        cycles = list(range(0, 1000 * len(levels), 1000))
        hold = rl(cycles, levels)
        sched = rl(cycles, levels, forecast=Forecast(scenario="schedule"))
        assert sched.remaining_flight_cycles_exact <= hold.remaining_flight_cycles_exact


def test_health_index() -> None:
    assert health_index(X0, X0, TH) == 1.0
    assert health_index(TH, X0, TH) == 0.0
    assert health_index(55.5 * UM, X0, TH) == pytest.approx(0.5)
    assert health_index(70 * UM, X0, TH) == 0.0


# ------------------------------------------------------------------ Monte Carlo
def dist(cycles, levels, **kw):  # type: ignore[no-untyped-def]
    kw.setdefault("initial_clearance", X0)
    kw.setdefault("depth_per_cycle", K)
    kw.setdefault("threshold", TH)
    return remaining_life_distribution(None, cycles, levels, **kw)


@pytest.mark.parametrize("scenario", ["hold", "schedule"])
def test_monte_carlo_quantiles(scenario: str) -> None:
    d = dist([0, 4000], [6, 8], as_of_cycles=5000, forecast=Forecast(scenario=scenario))
    det = d.deterministic
    assert d.remaining_p05 <= d.remaining_p50 <= d.remaining_p95
    assert d.clearance_p05 <= d.clearance_p50 <= d.clearance_p95
    assert d.health_p05 <= d.health_p50 <= d.health_p95
    assert d.remaining_p50 == pytest.approx(det.remaining_flight_cycles_exact, rel=0.02)
    assert d.clearance_p50 == pytest.approx(det.clearance, rel=0.02)
    assert d.uncertainty.draws == uncertainty.DEFAULT_DRAWS == 512
    again = dist(
        [0, 4000], [6, 8], as_of_cycles=5000, forecast=Forecast(scenario=scenario)
    )
    assert again == d  # fixed seed: reproducible


def test_monte_carlo_without_spread_is_deterministic() -> None:
    none = Uncertainty(erosion_sigma_ln=0.0, threshold_sigma=0.0, level_halfwidth=0.0)
    d = dist([0, 4000], [6, 8], as_of_cycles=5000, uncertainty=none)
    exact = d.deterministic.remaining_flight_cycles_exact
    assert d.remaining_p05 == pytest.approx(exact, rel=1e-12)
    assert d.remaining_p95 == pytest.approx(exact, rel=1e-12)


def test_long_history_moment_block_matches_brute_force(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(7)
    n = 300
    cycles = np.cumsum(rng.integers(5, 40, n)).astype(float)
    levels = np.clip(np.round(7 + np.cumsum(rng.normal(0, 0.3, n))), 4, 10)
    hybrid = dist(cycles, levels, threshold=90 * UM)
    monkeypatch.setattr(uncertainty, "TAIL_SAMPLES", 10**6)
    brute = dist(cycles, levels, threshold=90 * UM)
    for q in ("remaining_p05", "remaining_p50", "remaining_p95", "clearance_p50"):
        assert getattr(hybrid, q) == pytest.approx(getattr(brute, q), rel=0.01), q


def test_uncertainty_validation() -> None:
    with pytest.raises(InputRangeError, match="draws"):
        Uncertainty(draws=3)
    with pytest.raises(InputRangeError, match="erosion_sigma_ln"):
        Uncertainty(erosion_sigma_ln=-1.0)


# ----------------------------------------------------------------------- fleet
def _random_fleet(seed: int, n_valves: int, per: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    counts = rng.integers(1, per + 1, n_valves)
    offsets = np.concatenate(([0], np.cumsum(counts)))
    install = rng.integers(0, 500, n_valves).astype(float)
    cycles = np.concatenate(
        [
            i + np.sort(rng.choice(20000, c, replace=False))
            for i, c in zip(install, counts, strict=True)
        ]
    ).astype(float)
    levels = np.round(rng.uniform(3, 10, offsets[-1]) * 2) / 2
    last = np.array([cycles[offsets[v + 1] - 1] for v in range(n_valves)])
    as_of = last + rng.integers(0, 8000, n_valves)
    x0 = rng.uniform(48, 52, n_valves) * UM
    return {
        "cycles": cycles,
        "levels": levels,
        "offsets": offsets,
        "install": install,
        "as_of": as_of,
        "x0": x0,
    }


@pytest.mark.parametrize("scenario", ["hold", "schedule"])
def test_fleet_matches_single_valve(scenario: str) -> None:
    f = _random_fleet(3, 60, 8)
    # reverse the samples within each valve: the fleet function sorts them
    rev = np.concatenate(
        [np.arange(f["offsets"][v + 1] - 1, f["offsets"][v] - 1, -1) for v in range(60)]
    )
    result = fleet_remaining_life(
        None,
        f["cycles"][rev],
        f["levels"][rev],
        f["offsets"],
        install_cycles=f["install"],
        initial_clearance=f["x0"],
        as_of_cycles=f["as_of"],
        forecast=Forecast(scenario=scenario),  # type: ignore[arg-type]
        threshold=TH,
        depth_per_cycle=K,
    )
    for v in range(60):
        s = slice(f["offsets"][v], f["offsets"][v + 1])
        one = remaining_life(
            None,
            f["cycles"][s],
            f["levels"][s],
            install_cycles=f["install"][v],
            initial_clearance=f["x0"][v],
            as_of_cycles=f["as_of"][v],
            forecast=Forecast(scenario=scenario),  # type: ignore[arg-type]
            threshold=TH,
            depth_per_cycle=K,
        )
        assert result.remaining_flight_cycles_exact[v] == pytest.approx(
            one.remaining_flight_cycles_exact, rel=REL
        )
        assert result.clearance[v] == pytest.approx(one.clearance, rel=REL)
        assert result.remaining_flight_cycles[v] == one.remaining_flight_cycles
    ranked = result.remaining_flight_cycles_exact[result.ranking]
    assert np.all(np.diff(ranked) >= 0)


def test_fleet_valve_without_samples_ranks_last() -> None:
    result = fleet_remaining_life(
        None,
        [0, 4000, 0],
        [6, 8, 9],
        [0, 2, 2, 3],
        initial_clearance=X0,
        as_of_cycles=[5000, 0, 100],
        threshold=TH,
        depth_per_cycle=K,
    )
    assert math.isnan(result.remaining_flight_cycles_exact[1])
    assert result.remaining_flight_cycles[1] == -1
    assert result.ranking.tolist() == [2, 0, 1]
    assert result.remaining_flight_cycles[0] == 5768


def test_fleet_bad_input_names_the_valve() -> None:
    kw = {"initial_clearance": X0, "threshold": TH, "depth_per_cycle": K}
    with pytest.raises(InputRangeError, match="valve 'B'") as info:
        fleet_remaining_life(
            None, [0, 10, 10], [6, 6, 7], [0, 1, 3], valve_ids=["A", "B"], **kw
        )
    assert "both at 10" in str(info.value)
    with pytest.raises(InputRangeError, match="valve #1"):
        fleet_remaining_life(
            None, [0, 10], [6, 6], [0, 1, 2], install_cycles=[0, 50], **kw
        )
    with pytest.raises(InputRangeError, match="offsets"):
        fleet_remaining_life(None, [0, 10], [6, 6], [0, 3], **kw)
    with pytest.raises(InputRangeError, match="as_of_cycles"):
        fleet_remaining_life(None, [0, 10], [6, 6], [0, 2], as_of_cycles=5, **kw)


# ------------------------------------------------------------------- bad input
def test_conflicting_samples_name_both() -> None:
    with pytest.raises(InputRangeError, match="sample 's1' and sample 's2'") as info:
        validate_history([0, 100, 100], [6, 6, 8], sample_ids=["s0", "s1", "s2"])
    assert info.value.name == "levels"
    assert "100 flight cycles" in str(info.value)


def test_sample_before_install_is_named() -> None:
    with pytest.raises(InputRangeError, match="sample 'late-lab'") as info:
        validate_history(
            [50, 200], [6, 6], install_cycles=100, sample_ids=["late-lab", "x"]
        )
    assert info.value.name == "cycles"
    with pytest.raises(InputRangeError, match="sample #0"):
        validate_history([50], [6], install_cycles=100)


@pytest.mark.parametrize(
    ("cycles", "levels", "name"),
    [
        ([], [], "cycles"),
        ([0, 1], [6], "levels"),
        ([0, math.nan], [6, 6], "cycles"),
        ([0, 1], [6, 13], "levels"),
        ([0, 1], [6, math.inf], "levels"),
    ],
)
def test_bad_histories(cycles: list[float], levels: list[float], name: str) -> None:
    with pytest.raises(InputRangeError) as info:
        validate_history(cycles, levels)
    assert info.value.name == name


def test_bad_arguments() -> None:
    with pytest.raises(InputRangeError, match="as_of_cycles"):
        rl([10], [6], install_cycles=10, as_of_cycles=5)
    with pytest.raises(InputRangeError, match="scenario"):
        rl([0], [6], forecast=Forecast(scenario="worst"))
    with pytest.raises(InputRangeError, match="threshold"):
        rl([0], [6], threshold=-1.0)
    with pytest.raises(InputRangeError, match="depth_per_cycle"):
        rl([0], [6], depth_per_cycle=0.0)
    with pytest.raises(InputRangeError, match="initial_clearance"):
        rl([0], [6], initial_clearance=math.nan)


def test_monte_carlo_future_scenario() -> None:
    d = dist(
        [0],
        [6],
        forecast=Forecast(scenario="future", future_cycles=[2000], future_levels=[8]),
    )
    assert d.remaining_p05 <= d.remaining_p50 <= d.remaining_p95
    assert d.remaining_p50 == pytest.approx(
        d.deterministic.remaining_flight_cycles_exact, rel=0.02
    )


def test_early_block_moments_match_sampling() -> None:
    # the exact mean and variance of the exposure of the older intervals under
    # independent uniform +-0.5 level errors, against 200,000 sampled histories
    rng = np.random.default_rng(11)
    cycles = np.cumsum(rng.integers(50, 400, 12)).astype(float)
    levels = np.array([6, 6, 7, 7.5, 8, 6, 5, 5, 9, 7, 6, 6], dtype=float)
    h = validate_history(cycles, levels, install_cycles=10.0)
    end = 9
    mean, var = uncertainty._early_moments(h, end, 0.5)
    u = rng.uniform(-0.5, 0.5, size=(200_000, end + 1))
    lv = levels[: end + 1] + u
    n = np.diff(cycles[: end + 1])
    pre = (cycles[0] - 10.0) * np.exp2(lv[:, 0] - 6.0)
    a, b = lv[:, :-1], lv[:, 1:]
    inner = n * (np.exp2(b - 6.0) - np.exp2(a - 6.0)) / ((b - a) * LN2)
    total = pre + inner.sum(axis=1)
    assert mean == pytest.approx(total.mean(), rel=2e-3)
    assert var == pytest.approx(total.var(), rel=2e-2)


def test_forecast_settings_are_checked_when_made() -> None:
    assert Forecast() == Forecast(scenario="hold")
    f = Forecast(
        scenario="future", future_cycles=np.array([10, 20]), future_levels=[7, 8]
    )
    assert f.future_cycles == (10.0, 20.0)
    assert f.future_levels == (7.0, 8.0)
    assert hash(f) == hash(Forecast("future", (10, 20), (7, 8)))
    assert (
        Forecast(flights_per_maintenance=400, maintenances_per_level=5).period == 2000
    )
    for kwargs, name in [
        ({"scenario": "worst"}, "scenario"),
        ({"future_cycles": [10], "future_levels": [7]}, "scenario"),
        ({"scenario": "future", "future_cycles": [10]}, "future_levels"),
        (
            {"scenario": "future", "future_cycles": [10, 5], "future_levels": [7, 7]},
            "future_cycles",
        ),
        (
            {"scenario": "future", "future_cycles": [10], "future_levels": [13]},
            "future_levels",
        ),
        ({"flights_per_maintenance": 0}, "flights_per_maintenance"),
        ({"maintenances_per_level": math.inf}, "maintenances_per_level"),
    ]:
        with pytest.raises(InputRangeError) as info:
            Forecast(**kwargs)  # type: ignore[arg-type]
        assert info.value.name == name


def test_fleet_refuses_a_future_forecast() -> None:
    forecast = Forecast(scenario="future", future_cycles=[10], future_levels=[7])
    with pytest.raises(InputRangeError, match="scenario"):
        fleet_remaining_life(
            None,
            [0.0],
            [6.0],
            [0, 1],
            forecast=forecast,
            threshold=TH,
            initial_clearance=X0,
            depth_per_cycle=K,
        )
