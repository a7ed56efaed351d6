"""The clearance picture scales (records read once, arrays, a long curve
drawn through its per-pixel envelope)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from sqlalchemy import event

from app.plots.envelope import envelope_indices
from tests.reliability.clients import seed_history


def _columns(x: np.ndarray, columns: int) -> np.ndarray:
    return np.minimum(
        ((x - x[0]) * (columns / (x[-1] - x[0]))).astype(int), columns - 1
    )


def test_envelope_keeps_the_ends_and_every_columns_extremes_in_order() -> None:
    rng = np.random.default_rng(14)
    n, columns = 50_000, 100
    x = np.cumsum(rng.integers(0, 3, n)).astype(float)  # repeated counts too
    y = np.cumsum(rng.normal(size=n))
    keep = envelope_indices(x, y, columns)
    assert keep[0] == 0
    assert keep[-1] == n - 1
    assert np.all(np.diff(keep) > 0)  # increasing: the line keeps its order
    assert keep.size <= 4 * columns
    col = _columns(x, columns)
    for c in range(columns):
        mine = col == c
        kept = keep[col[keep] == c]
        assert y[kept].min() == y[mine].min()
        assert y[kept].max() == y[mine].max()
        assert kept[0] == np.flatnonzero(mine)[0]
        assert kept[-1] == np.flatnonzero(mine)[-1]
    # Short series are drawn as they are.
    np.testing.assert_array_equal(
        envelope_indices(x[:400], y[:400], columns), range(400)
    )


def test_envelope_keeps_gaps_and_a_constant_count() -> None:
    y = np.arange(1000.0)
    y[500] = np.nan
    keep = envelope_indices(np.arange(1000.0), y, 10)
    assert 500 in keep  # the line still breaks there
    assert np.nanmax(y[keep]) == 999.0
    flat = envelope_indices(np.zeros(1000), np.sin(np.arange(1000.0)), 10)
    assert flat.tolist() == sorted(
        {0, 999, *np.argsort(np.sin(np.arange(1000.0)))[[0, -1]]}
    )


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_clearance_picture_reads_the_history_once_and_spans_it(
    client: Any, db_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    from app.plots import charts

    n = 3_000
    seed_history(db_url, "BIG", n)
    state = client.app.state.service
    statements: list[str] = []

    def seen(_c: Any, _cur: Any, sql: str, *_a: Any) -> None:
        statements.append(sql)

    drawn: list[Any] = []
    real = charts.clearance

    def capture(data: Any, fmt: str = "svg") -> bytes:
        drawn.append(data)
        return real(data, fmt)

    monkeypatch.setattr(charts, "clearance", capture)
    event.listen(state.db.engine, "before_cursor_execute", seen)
    try:
        r = client.get("/valves/BIG/plots/clearance")
    finally:
        event.remove(state.db.engine, "before_cursor_execute", seen)
    assert r.status_code == 200, r.text
    reads = [s for s in statements if "FROM oil_samples" in s]
    assert len(reads) == 1, reads
    assert f"oil samples ({n}; every 3th marked)".encode() in r.content

    cl = client.get("/valves/BIG/clearance").json()
    (data,) = drawn
    xs = np.asarray(data.flight_cycles)
    ys = np.asarray(data.clearance_um)
    assert xs[0] == 0.0
    assert xs[-1] == cl["as_of_flight_cycles"] == 2 * n  # the valve's counter
    assert ys[0] == cl["initial_clearance_um"] == 50.0
    assert ys[-1] == pytest.approx(cl["clearance_um"], rel=1e-12)
    assert np.all(np.diff(ys) >= 0)  # wear only grows
    marks = data.samples
    assert len(marks) == n
    np.testing.assert_array_equal(marks.flight_cycles, 2.0 * np.arange(n))
    np.testing.assert_array_equal(marks.level, 3.0 + np.arange(n) % 3)
    # Every sample is a ledger entry: its marker sits on the curve's own point.
    ends = {e["to_flight_cycles"]: i + 1 for i, e in enumerate(cl["ledger"])}
    on_curve = ys[[ends.get(c, 0) for c in marks.flight_cycles]]
    np.testing.assert_allclose(marks.clearance_um[1:], on_curve[1:], rtol=1e-12)
