"""An aircraft's utilisation (flight cycles per day) from its counter readings.

A pure function of ``(date, counter)`` readings, so it serves any source: the
aircraft's flight-cycle counter history where one is recorded, and, until then,
the dates and counts of the oil samples of the valves on the aircraft (the
fallback the due list uses today).

The rate is the counter's rise over the window divided by the days it spans,
anchored at the latest reading: a cumulative counter read at a few dates gives
the mean rate between any two readings exactly, whatever was missed in between,
so gaps in the readings do not bias it. The window is the last
:data:`WINDOW_DAYS` before the latest reading (recent utilisation is what the
next month will look like); when fewer than two readings, or fewer than
:data:`MIN_SPAN_DAYS` of them, fall in it, it reaches back to the nearest
earlier reading. Readings that contradict the anchor (a higher count at an
earlier date) are left out.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from datetime import UTC, date, datetime, timedelta

WINDOW_DAYS = 180
"""Default look-back from the latest reading. [days]"""
MIN_SPAN_DAYS = 14
"""Shortest span a rate is computed over. [days]"""


@dataclass(frozen=True, slots=True)
class Utilisation:
    """Flight cycles per day and the readings it was computed from.

    Attributes
    ----------
    cycles_per_day : float
        Mean rate over the window. [flight cycles / day]
    window_start, window_end : datetime
        The first and last reading used (``window_end`` is the anchor). [UTC]
    anchor_flight_cycles : int
        The counter at ``window_end``. [flight cycles]
    readings : int
        Readings in the window.
    source : str
        Where the readings came from (``"oil samples"`` or ``"counter"``).
    """

    cycles_per_day: float
    window_start: datetime
    window_end: datetime
    anchor_flight_cycles: int
    readings: int
    source: str

    @property
    def window_days(self) -> float:
        """Days between the window's first and last reading. [days]"""
        return (self.window_end - self.window_start).total_seconds() / 86400.0

    def date_at(self, flight_cycles: float) -> date:
        """The date the counter reaches ``flight_cycles`` at this rate."""
        days = (flight_cycles - self.anchor_flight_cycles) / self.cycles_per_day
        days = max(min(days, 365.0 * 200), -365.0 * 200)
        try:
            return (self.window_end + timedelta(days=days)).date()
        except OverflowError:  # beyond year 9999 (or before year 1)
            return date.max if days > 0 else date.min

    def cycles_at(self, when: date) -> float:
        """The counter expected at the start of day ``when``. [flight cycles]"""
        at = datetime(when.year, when.month, when.day, tzinfo=UTC)
        days = (at - self.window_end).total_seconds() / 86400.0
        return self.anchor_flight_cycles + days * self.cycles_per_day


def _aware(at: datetime | date) -> datetime:
    if isinstance(at, datetime):
        return at if at.tzinfo is not None else at.replace(tzinfo=UTC)
    return datetime(at.year, at.month, at.day, tzinfo=UTC)


def utilisation(
    readings: Iterable[tuple[datetime | date, int | float]],
    *,
    window_days: float = WINDOW_DAYS,
    min_span_days: float = MIN_SPAN_DAYS,
    source: str = "counter",
) -> Utilisation | None:
    """Flight cycles per day from counter readings, anchored at the latest.

    Parameters
    ----------
    readings : iterable of (datetime or date, number)
        ``(when, counter)`` pairs in any order; naive times are UTC.
    window_days : float, optional
        Look-back from the latest reading (default 180). [days]
    min_span_days : float, optional
        Shortest span to compute a rate over (default 14). [days]
    source : str, optional
        Label of the readings, carried into the result.

    Returns
    -------
    Utilisation or None
        None when the readings span less than ``min_span_days`` in all, or the
        counter did not rise (an aircraft parked: no date can be given).
    """
    points = sorted((_aware(t), float(c)) for t, c in readings)
    if not points:
        return None
    end_at = points[-1][0]
    end_count = max(c for t, c in points if t == end_at)
    # a reading that says more cycles at an earlier date contradicts the anchor
    points = [(t, c) for t, c in points if c <= end_count]
    start_limit = end_at - timedelta(days=window_days)
    inside = [p for p in points if p[0] >= start_limit]
    earlier = [p for p in points if p[0] < start_limit]
    span = (end_at - inside[0][0]).total_seconds() / 86400.0
    if (len(inside) < 2 or span < min_span_days) and earlier:
        inside = [earlier[-1], *inside]
    start_at, start_count = min(inside, key=lambda p: (p[0], p[1]))
    days = (end_at - start_at).total_seconds() / 86400.0
    if days < min_span_days or end_count <= start_count:
        return None
    return Utilisation(
        cycles_per_day=(end_count - start_count) / days,
        window_start=start_at,
        window_end=end_at,
        anchor_flight_cycles=int(end_count),
        readings=len(inside),
        source=source,
    )
