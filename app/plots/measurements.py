"""Measurements in the pictures: layers on the clearance history and the
remaining-life fan, and the chart of a type's erosion-factor population.

- :func:`draw_measurements`: the posterior clearance band (p05-p95 and median)
  and each measurement mapped to clearance with its 90 % interval (teardown
  readings as squares, bench and BITE readings as diamonds, inconsistent ones as
  crosses, so they differ by shape as well as by grey);
- :func:`draw_before`: the oil-only fan outlined beside the answer's;
- :func:`erosion_factor`: the fitted lognormal population of the factor against
  the model's default, with each informing valve's evidence as a bar.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.axes import Axes

from app.plots.data import ClearancePlot, ErosionFactorPlot, RemainingLifePlot
from app.plots.render import BAND, INK, LIGHT, MID, Format, new_figure, plain, to_bytes

_Z90 = 1.6448536269514722
MAX_MEASUREMENT_MARKERS = 200
"""Most measurement markers on the clearance picture (the latest are kept)."""


def draw_measurements(ax: Axes, data: ClearancePlot) -> tuple[float, float]:
    """Draw the posterior band and the measurements; their clearance range. [µm]"""
    lo, hi = math.inf, -math.inf
    band = data.posterior
    if band is not None and len(band.flight_cycles) >= 2:
        ax.fill_between(
            band.flight_cycles,
            band.p05_um,
            band.p95_um,
            facecolor=BAND,
            edgecolor=LIGHT,
            hatch="//",
            linewidth=0.6,
            label=f"given the measurements: p05-p95 ({band.prior} prior)",
            zorder=0,
        )
        ax.plot(
            band.flight_cycles,
            band.p50_um,
            color=MID,
            linestyle=(0, (4, 2)),
            linewidth=1.3,
            label="given the measurements: median",
        )
        lo, hi = min(band.p05_um), max(band.p95_um)
    points = list(data.measurements)[-MAX_MEASUREMENT_MARKERS:]
    groups = (
        ("teardown clearance", "s", INK, "white", [p for p in points if _direct(p)]),
        (
            "bench/BITE reading as clearance",
            "D",
            MID,
            "white",
            [p for p in points if not _direct(p) and not p.inconsistent],
        ),
        (
            "inconsistent measurement",
            "X",
            INK,
            INK,
            [p for p in points if p.inconsistent and not _direct(p)],
        ),
    )
    for label, marker, colour, face, group in groups:
        if not group:
            continue
        ys = np.array([p.clearance_um for p in group])
        lower = ys - np.array([p.clearance_p05_um for p in group])
        upper = np.array([p.clearance_p95_um for p in group]) - ys
        ax.errorbar(
            [p.flight_cycles for p in group],
            ys,
            yerr=[np.maximum(lower, 0.0), np.maximum(upper, 0.0)],
            fmt=marker,
            color=colour,
            markerfacecolor=face,
            markersize=6,
            capsize=3,
            linewidth=1.0,
            label=f"{label} ({len(group)}), 90 % interval",
        )
        lo = min(lo, min(p.clearance_p05_um for p in group))
        hi = max(hi, max(p.clearance_p95_um for p in group))
    for p in points:
        if p.inconsistent and _direct(p):
            ax.plot(
                [p.flight_cycles],
                [p.clearance_um],
                linestyle="none",
                marker="X",
                markersize=8,
                color=INK,
                label="inconsistent teardown clearance",
            )
    return lo, hi


def _direct(p: object) -> bool:
    return getattr(p, "kind", "") == "clearance_um"


def measurement_note(data: ClearancePlot) -> str:
    """The description's sentence on the measurements."""
    n = len(data.measurements)
    if not n and data.posterior is None:
        return ""
    bad = sum(1 for p in data.measurements if p.inconsistent)
    text = f" {n} measurements mapped to clearance with their 90 % intervals"
    if bad:
        text += f" ({bad} inconsistent with the history)"
    if data.posterior is not None:
        last = data.posterior
        text += (
            f"; clearance given the measurements now {last.p50_um[-1]:.2f} µm "
            f"(p05 {last.p05_um[-1]:.2f}, p95 {last.p95_um[-1]:.2f}, "
            f"{last.prior} prior)"
        )
    return text + "."


def draw_before(ax: Axes, data: RemainingLifePlot) -> None:
    """Outline the oil-only fan (before the measurements) on the fan picture."""
    b = data.before
    if b is None:
        return
    xs = [*b.early.flight_cycles, *reversed(b.late.flight_cycles)]
    ys = [*b.early.clearance_um, *reversed(b.late.clearance_um)]
    ax.fill(
        xs,
        ys,
        facecolor="none",
        edgecolor=MID,
        linestyle=(0, (2, 2)),
        linewidth=1.1,
        label=(
            f"before (oil only): p05-p95 {b.remaining_p05:,.0f}-"
            f"{b.remaining_p95:,.0f} cycles"
        ),
    )
    if len(b.median.flight_cycles) >= 2:
        ax.plot(
            b.median.flight_cycles,
            b.median.clearance_um,
            color=MID,
            linestyle=":",
            linewidth=1.3,
            label=f"before: median, {b.remaining_p50:,.0f} cycles left",
        )


def erosion_factor(data: ErosionFactorPlot, fmt: Format = "svg") -> bytes:
    """The type's erosion-factor population against the model's default."""
    title = f"Erosion-rate factor population: {data.subject}"
    fig, (ax,) = new_figure(1)
    lo = min(
        math.log(data.median) - 3.5 * data.log_sigma,
        math.log(data.default_median) - 3.5 * data.default_log_sigma,
        min(data.valve_means, default=0.0) - 0.2,
    )
    hi = max(
        math.log(data.median) + 3.5 * data.log_sigma,
        math.log(data.default_median) + 3.5 * data.default_log_sigma,
        max(data.valve_means, default=0.0) + 0.2,
    )
    u = np.linspace(lo, hi, 241)
    f = np.exp(u)

    def density(median: float, sigma: float) -> np.ndarray:
        z = (u - math.log(median)) / sigma
        return np.exp(-0.5 * z * z) / (sigma * math.sqrt(2.0 * math.pi))

    fleet = density(data.median, data.log_sigma)
    default = density(data.default_median, data.default_log_sigma)
    ax.plot(
        f,
        default,
        color=MID,
        linestyle="--",
        linewidth=1.3,
        label=(
            f"model default: median {data.default_median:.2f}, "
            f"log-sigma {data.default_log_sigma:.2f}"
        ),
    )
    ax.fill_between(f, 0.0, fleet, facecolor=BAND, edgecolor="none")
    ax.plot(
        f,
        fleet,
        color=INK,
        linestyle="-",
        linewidth=1.8,
        label=(
            f"fleet: median {data.median:.3f} [{data.median_p05:.3f}, "
            f"{data.median_p95:.3f}], log-sigma {data.log_sigma:.3f}"
        ),
    )
    ax.axvline(data.median, color=INK, linewidth=0.8, linestyle=":")
    top = float(max(fleet.max(), default.max()))
    if data.valve_means:
        means = np.asarray(data.valve_means, dtype=float)
        sds = np.asarray(data.valve_sds, dtype=float)
        order = np.argsort(means)
        n = means.size
        step = max(1, math.ceil(n / 150))
        sel = order[::step]
        m = sel.size
        ys = -top * (0.06 + 0.3 * (np.arange(m) + 0.5) / m)
        centre = np.exp(means[sel])
        ax.errorbar(
            centre,
            ys,
            xerr=[
                centre - np.exp(means[sel] - _Z90 * sds[sel]),
                np.exp(means[sel] + _Z90 * sds[sel]) - centre,
            ],
            fmt="o",
            color=MID,
            markerfacecolor="white",
            markersize=3.5,
            linewidth=0.7,
            label=f"valves' own evidence ({n}; mean and 90 % of each)",
        )
        ax.set_ylim(-top * 0.4, top * 1.15)
    else:
        ax.set_ylim(0.0, top * 1.15)
    ax.set_xscale("log")
    ax.axhline(0.0, color=LIGHT, linewidth=0.6)
    ax.set_xlabel("Erosion-rate factor f (log scale) [1]")
    ax.set_ylabel("Density of ln f [1]")
    state = "on: the prior of every valve" if data.enabled else "off: default prior"
    sub = f"{data.valves} valves, {data.measurements} measurements; fleet prior {state}"
    ax.set_title(plain(sub), fontsize=9)
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    desc = (
        f"Density of the log erosion-rate factor of the type's valves: fitted "
        f"median {data.median:.3f} (90 % {data.median_p05:.3f} to "
        f"{data.median_p95:.3f}), log-sigma {data.log_sigma:.3f}, against the "
        f"model's default (median {data.default_median:.2f}, log-sigma "
        f"{data.default_log_sigma:.2f}). {sub}."
    )
    fig.suptitle(plain(title), fontsize=12)
    return to_bytes(fig, fmt, title=title, description=desc)
