"""The life charts: a valve's remaining life (failure distribution and clearance
fan on a calendar axis), a type's erosion rate and the service-life
calculator, plain data in API units to SVG or PNG, drawn with the helpers of
:mod:`app.plots.charts`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes

from app.plots import charts, measurements
from app.plots.data import (
    Calendar,
    ErosionRatePlot,
    RemainingLifePlot,
    ServiceLifePlot,
)
from app.plots.formats import NO_SAMPLES
from app.plots.render import (
    BAND,
    INK,
    LIGHT,
    MID,
    Format,
    new_figure,
    plain,
    style,
    to_bytes,
)


# --------------------------------------------------------------- remaining life
def _polygon(early: Sequence[float], late: Sequence[float]) -> list[float]:
    return [*early, *reversed(late)]


def _calendar_axis(ax: Axes, cal: Calendar) -> None:
    """Dates along the top of ``ax`` at the utilisation (counts below)."""
    from matplotlib import dates as mdates

    epoch = 719163.0  # 1970-01-01 as a proleptic Gregorian ordinal

    def to_date(c: np.ndarray) -> np.ndarray:
        days = (np.asarray(c) - cal.anchor_flight_cycles) / cal.cycles_per_day
        return cal.anchor_ordinal - epoch + days

    def to_cycles(d: np.ndarray) -> np.ndarray:
        days = np.asarray(d) - (cal.anchor_ordinal - epoch)
        return cal.anchor_flight_cycles + days * cal.cycles_per_day

    top = ax.secondary_xaxis("top", functions=(to_date, to_cycles))
    locator = mdates.AutoDateLocator(minticks=2, maxticks=6)
    top.xaxis.set_major_locator(locator)
    top.xaxis.set_major_formatter(mdates.ConciseDateFormatter(locator))


def _failure_panel(ax: Axes, data: RemainingLifePlot, as_of: float) -> None:
    """P(failure) against the count, p05/p50/p95 and deterministic marked."""
    cdf = data.failure_cdf
    assert cdf is not None
    x = as_of + np.asarray(cdf.remaining_flight_cycles, dtype=np.float64)
    p = np.asarray(cdf.probability, dtype=np.float64)
    ax.plot(x, p, color=INK, linewidth=1.6, label="P(failed by)")
    marks = (
        (data.remaining_p05, 0.05, "v", "p05"),
        (data.remaining_p50, 0.50, "o", "p50"),
        (data.remaining_p95, 0.95, "^", "p95"),
    )
    for value, level, marker, name in marks:
        if value is None or not math.isfinite(value):
            continue
        ax.plot(
            [as_of + value],
            [level],
            linestyle="none",
            marker=marker,
            markersize=7,
            markerfacecolor="white",
            markeredgecolor=INK,
            label=f"{name}: {value:,.0f} cycles left",
        )
    if data.remaining_flight_cycles is not None and not data.failed:
        ax.axvline(
            as_of + data.remaining_flight_cycles,
            color=MID,
            linestyle="--",
            linewidth=1.2,
            label=f"deterministic: {data.remaining_flight_cycles:,} cycles left",
        )
    ax.set_ylim(0.0, 1.0)
    ax.set_ylabel("P(failed) [1]")
    ax.legend(loc="best", framealpha=0.8)


def _clearance_panel(ax: Axes, data: RemainingLifePlot) -> None:
    """The clearance so far, its forecast band against the threshold's."""
    assert data.history is not None
    assert data.median is not None
    ax.plot(
        *charts._thinned(
            np.asarray(data.history.flight_cycles, dtype=np.float64),
            np.asarray(data.history.clearance_um, dtype=np.float64),
        ),
        color=INK,
        linewidth=1.6,
        label="clearance so far",
    )
    if data.threshold_band_um is not None:
        lo, hi = data.threshold_band_um
        ax.axhspan(
            lo,
            hi,
            facecolor="0.93",
            edgecolor=LIGHT,
            hatch="..",
            linewidth=0.6,
            label=f"threshold p05-p95 {lo:.1f}-{hi:.1f} µm",
        )
    if data.clearance_band is not None:
        low, high = data.clearance_band
        ax.fill(
            _polygon(low.flight_cycles, high.flight_cycles),
            _polygon(low.clearance_um, high.clearance_um),
            facecolor=BAND,
            edgecolor=MID,
            hatch="\\\\",
            linewidth=0.8,
            label="clearance p05-p95",
        )
    measurements.draw_before(ax, data)
    if len(data.median.flight_cycles) >= 2:
        ax.plot(
            data.median.flight_cycles,
            data.median.clearance_um,
            color=INK,
            linestyle="--",
            linewidth=1.4,
            label="clearance forecast",
        )
    else:
        ax.plot(
            data.median.flight_cycles,
            data.median.clearance_um,
            linestyle="none",
            marker="X",
            markersize=9,
            color=INK,
            label="now: past the threshold",
        )
    charts._threshold_line(ax, data.threshold_clearance_um)
    if data.threshold_band_um is not None:
        # the history is empty while no interval is flown (one sample at the
        # installation): the forecast's start is the lowest drawn clearance then
        bottom = min(
            *data.history.clearance_um,
            *data.median.clearance_um,
            data.threshold_band_um[0],
        )
        top = max(data.threshold_band_um[1], data.threshold_clearance_um)
        pad = 0.05 * (top - bottom)
        ax.set_ylim(bottom - pad, top + pad)
    ax.set_xlabel("Flight cycles")
    ax.set_ylabel("Nozzle-flapper clearance [µm]")
    ax.legend(loc="best", framealpha=0.8)


def remaining_life(data: RemainingLifePlot, fmt: Format = "svg") -> bytes:
    """The remaining-life picture: the probability of failure against the
    count (p05/p50/p95 and the deterministic count marked; dates on top where
    the utilisation is known), and below it the clearance forecast band
    against the threshold's distribution; today marked on both."""
    title = f"Remaining life ({data.scenario}): {data.subject}"
    if data.message is not None or data.median is None or data.history is None:
        return charts._no_data(
            title, data.message or f"{NO_SAMPLES}: nothing to forecast.", fmt
        )
    as_of = data.as_of_flight_cycles or 0.0
    if data.failure_cdf is None:
        fig, (ax_c,) = new_figure(1)
        axes = [ax_c]
    else:
        fig, (ax_p, ax_c) = new_figure(2, sharex=True)
        _failure_panel(ax_p, data, as_of)
        axes = [ax_p, ax_c]
    _clearance_panel(ax_c, data)
    now = data.today_flight_cycles if data.today_flight_cycles is not None else as_of
    for ax in axes:
        ax.axvline(now, color=INK, linewidth=1.0, linestyle=":")
    axes[0].annotate(
        "today" if data.today_flight_cycles is not None else "now",
        (now, 1.0),
        xycoords=("data", "axes fraction"),
        xytext=(3, -3),
        textcoords="offset points",
        va="top",
    )
    if data.calendar is not None:
        _calendar_axis(axes[0], data.calendar)
    if data.failed:
        sub = "The threshold is already passed: 0 cycles left."
    else:
        sub = (
            f"From {as_of:,.0f} cycles: {data.remaining_flight_cycles:,} cycles left "
            "(deterministic)"
        )
    fig.suptitle(plain(f"Remaining life: {data.subject}\n{sub}"))
    desc = (
        f"Probability of failure and forecast nozzle-flapper clearance [µm] "
        f"against flight cycles under the {data.scenario} scenario: {sub}"
    )
    return to_bytes(fig, fmt, title=title, description=desc)


# ---------------------------------------------------------------- erosion rate
def erosion_rate(data: ErosionRatePlot, fmt: Format = "svg") -> bytes:
    """Erosion rate against nozzle-flapper distance, one line per level (log y)."""
    title = f"Erosion rate vs distance: {data.subject}"
    fig, (ax,) = new_figure(1)
    d = np.asarray(data.distance_um, dtype=float)
    for i, (level, rates) in enumerate(sorted(data.rates_by_level.items())):
        s = style(i)
        ax.plot(
            d,
            rates,
            markevery=charts._markevery(len(d), 10),
            markersize=4,
            linewidth=1.4,
            label=f"level {level:g}",
            **s,  # type: ignore[arg-type]
        )
    ax.set_yscale("log")
    ax.axvline(
        data.initial_clearance_um,
        color=MID,
        linestyle="--",
        linewidth=1.0,
        label=f"initial clearance {data.initial_clearance_um:.2f} µm",
    )
    if data.threshold_clearance_um is not None:
        ax.axvline(
            data.threshold_clearance_um,
            color=INK,
            linestyle=(0, (6, 2)),
            linewidth=1.2,
            label=f"threshold {data.threshold_clearance_um:.2f} µm",
        )
    levels = sorted(data.rates_by_level)
    if data.anchors_um and levels:
        base = np.asarray(data.rates_by_level[levels[0]], dtype=float)
        anchors = np.asarray(data.anchors_um, dtype=float)
        ax.plot(
            anchors,
            np.interp(anchors, d, base),
            linestyle="none",
            marker="x",
            markersize=7,
            color=INK,
            label=f"curve anchors (level {levels[0]:g})",
        )
    ax.set_xlabel("Nozzle-flapper distance [µm]")
    ax.set_ylabel("Erosion rate [kg/(m²·s)]")
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    ax.set_title("Rate doubles per contamination level (GJB420B)", fontsize=9)
    desc = (
        "Erosion rate [kg/(m²·s)] on a log scale against nozzle-flapper distance [µm] "
        f"for levels {', '.join(f'{v:g}' for v in levels)}."
    )
    return charts._finish(fig, title, fmt, desc)


# ----------------------------------------------------------------- service life
def service_life(data: ServiceLifePlot, fmt: Format = "svg") -> bytes:
    """Table 4 as a chart: clearance against flight cycles, level by level."""
    title = f"Service life (paper's eqs 25-27): {data.subject}"
    if not data.levels:
        return charts._no_data(title, "The calculator returned no levels.", fmt)
    fig, (ax,) = new_figure(1)
    ax_l = ax.twinx()
    x0 = 0.0
    c0 = data.initial_clearance_um
    xs: list[float] = [x0]
    ys: list[float] = [c0]
    lx: list[float] = []
    lv: list[float] = []
    total = sum(row.flight_cycles for row in data.levels) or 1.0
    for row in data.levels:
        x1 = x0 + row.flight_cycles
        c1 = c0 + row.erosion_um
        xs.append(x1)
        ys.append(c1)
        lx.append(x0)
        lv.append(row.level)
        # labels in the left half start at their segment, those in the right
        # half end at theirs: none runs out of the axes
        left_half = (x0 + x1) / 2.0 < total / 2.0
        ax.annotate(
            f"level {row.level:g}: {row.flight_cycles:,.0f} cycles, "
            f"{row.erosion_um:.4f} µm",
            (x0, c0) if left_half else (x1, c1),
            textcoords="offset points",
            xytext=(6, -12) if left_half else (-6, 8),
            ha="left" if left_half else "right",
            va="top" if left_half else "bottom",
            fontsize=7,
            color=INK,
        )
        x0, c0 = x1, c1
    lx.append(x0)
    lv.append(data.levels[-1].level)
    ax.plot(
        xs, ys, color=INK, marker="o", markersize=5, linewidth=1.8, label="clearance"
    )
    ax_l.step(
        lx,
        lv,
        where="post",
        color=MID,
        linestyle="--",
        linewidth=1.2,
        label="contamination level (right axis)",
    )
    limit = data.initial_clearance_um + data.erosion_allowance_um
    ax.axhline(
        limit,
        color=MID,
        linestyle=":",
        linewidth=1.4,
        label=(
            f"allowance used up: {data.initial_clearance_um:.3f} + "
            f"{data.erosion_allowance_um:.3f} = {limit:.3f} µm"
        ),
    )
    if data.threshold_clearance_um is not None:
        charts._threshold_line(ax, data.threshold_clearance_um)
    tops = [*ys, limit]
    if data.threshold_clearance_um is not None:
        tops.append(data.threshold_clearance_um)
    span = max(tops) - min(ys)
    # head room above the last level's label and the lines (the legend sits
    # upper left; the labels must stay inside the axes)
    ax.set_ylim(min(ys) - 0.2 * span, max(tops) + 0.35 * span)
    ax.axvline(
        data.service_life_flight_cycles,
        color=MID,
        linestyle="-.",
        linewidth=1.0,
        label=f"service life {data.service_life_flight_cycles:,} cycles",
    )
    ax.set_xlabel("Flight cycles")
    ax.set_ylabel("Nozzle-flapper clearance [µm]")
    ax_l.set_ylabel("Contamination level [GJB420B level]")
    lo, hi = min(lv), max(lv)
    ax_l.set_ylim(lo - 1.5, hi + 1.5)
    ax_l.set_yticks(np.arange(math.floor(lo), math.ceil(hi) + 1))
    ax.set_xlim(left=0.0)
    handles, labels = ax.get_legend_handles_labels()
    h2, l2 = ax_l.get_legend_handles_labels()
    ax.legend(handles + h2, labels + l2, loc="upper left", fontsize=8, framealpha=0.9)
    ax.set_title(
        f"One level worse every {data.levels[0].flight_cycles:,.0f} cycles "
        f"({data.flights_per_maintenance:g} flights per maintenance); "
        f"allowance {data.erosion_allowance_um:.2f} µm",
        fontsize=9,
    )
    desc = (
        f"Clearance [µm] against flight cycles for the paper's Table 4 "
        f"schedule: service life {data.service_life_flight_cycles} flight cycles."
    )
    return charts._finish(fig, title, fmt, desc)
