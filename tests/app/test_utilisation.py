"""app.records.utilisation: cycles per day from (date, counter) readings."""

from __future__ import annotations

from datetime import UTC, date, datetime, timedelta

import pytest

from app.records.utilisation import utilisation

T0 = datetime(2026, 1, 1, tzinfo=UTC)


def _at(days: float) -> datetime:
    return T0 + timedelta(days=days)


def test_rate_is_the_counter_rise_over_the_window_anchored_at_the_latest():
    u = utilisation([(_at(0), 1000), (_at(10), 1800), (_at(40), 4000)])
    assert u is not None
    assert u.cycles_per_day == pytest.approx(3000 / 40)
    assert (u.window_start, u.window_end) == (_at(0), _at(40))
    assert u.anchor_flight_cycles == 4000
    assert u.readings == 3
    assert u.date_at(4000 + 75 * 20) == date(2026, 2, 10) + timedelta(days=20)
    assert u.cycles_at(date(2026, 2, 11)) == pytest.approx(4000 + 75)  # a day on


def test_gaps_do_not_bias_and_old_history_falls_out_of_the_window():
    # 5 cycles a day for years, then 8 a day over the last 170 days (readings
    # with a 120-day gap in between): the window sees only the recent rate
    old = [(_at(d), 5 * d) for d in range(0, 700, 30)]
    last_old = old[-1]
    recent = [
        (last_old[0] + timedelta(days=d), last_old[1] + 8 * d) for d in (20, 140, 170)
    ]
    u = utilisation(old + recent)
    assert u is not None
    assert u.window_end == recent[-1][0]
    assert u.window_start >= recent[-1][0] - timedelta(days=180)
    assert u.cycles_per_day == pytest.approx(8.0, rel=0.05)
    # the same readings, in any order, with the gap: the same answer
    assert utilisation(list(reversed(old + recent))) == u


def test_short_windows_reach_back_and_contradicting_readings_are_dropped():
    u = utilisation([(_at(0), 0), (_at(300), 3000), (_at(305), 3050)])
    assert u is not None  # the window (last 180 days) has 2 readings, 5 days apart
    assert u.window_start == _at(0)
    assert u.cycles_per_day == pytest.approx(3050 / 305)
    bad = utilisation([(_at(0), 0), (_at(5), 99_999), (_at(100), 1000)])
    assert bad is not None
    assert bad.cycles_per_day == pytest.approx(10.0)


def test_no_rate_without_span_or_rise_and_dates_count_as_midnight_utc():
    assert utilisation([]) is None
    assert utilisation([(_at(0), 10)]) is None
    assert utilisation([(_at(0), 10), (_at(3), 40)]) is None  # 3 days < 14
    assert utilisation([(_at(0), 10), (_at(60), 10)]) is None  # parked
    u = utilisation([(date(2026, 1, 1), 0), (date(2026, 1, 31), 600)])
    assert u is not None
    assert u.cycles_per_day == pytest.approx(20.0)
    assert u.window_end == datetime(2026, 1, 31, tzinfo=UTC)


def test_dates_beyond_the_calendar_are_clamped():
    late = datetime(9999, 6, 1, tzinfo=UTC)
    u = utilisation([(late - timedelta(days=100), 0), (late, 100)])
    assert u is not None
    assert u.date_at(1e12) == date.max
    assert u.date_at(-1e12) < late.date()
