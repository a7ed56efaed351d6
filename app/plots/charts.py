"""The response, clearance and frequency charts: plain data in API units
(:mod:`app.plots.data`) to SVG or PNG; the life charts are in
:mod:`app.plots.life_charts`.

Every function takes its dataclass and a format and returns the bytes. Axes are
labelled with units in brackets; series differ by line style and marker, not by
colour alone, so they survive a grey print. When there is nothing to draw (a
valve with no oil samples) the figure says so instead of failing.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from app.plots import measurements
from app.plots.data import (
    ClearancePlot,
    FrequencyResponsePlot,
    PressureCurrentPlot,
    SampleSeries,
    StepResponsePlot,
)
from app.plots.envelope import envelope_indices
from app.plots.formats import NO_SAMPLES
from app.plots.render import (
    BAND,
    INK,
    LIGHT,
    MID,
    Format,
    message_figure,
    new_figure,
    plain,
    style,
    to_bytes,
)


def _finish(
    fig: Figure, title: str, fmt: Format, description: str, note: str | None = None
) -> bytes:
    if note:
        fig.suptitle(plain(f"{title}\n{note}"), fontsize=11)
    else:
        fig.suptitle(plain(title), fontsize=12)
    return to_bytes(fig, fmt, title=title, description=description)


def _markevery(n: int, marks: int = 12) -> int:
    return max(1, n // marks)


def _no_data(title: str, message: str, fmt: Format) -> bytes:
    return to_bytes(
        message_figure(title, message), fmt, title=title, description=message
    )


# ---------------------------------------------------------------- step response
def step_response(data: StepResponsePlot, fmt: Format = "svg") -> bytes:
    """Brake pressure and flapper offset of a pulse: the valve now vs new.

    The upper panel shades the band within ``error_band_pct`` of the desired
    pressure during the pulse: a settled pressure below it is a failure by the
    steady-state-error criterion of eq 24.
    """
    title = f"Step response: {data.subject}"
    fig, (ax_p, ax_x) = new_figure(2, sharex=True)
    width_ms = data.pulse_width_s * 1e3
    p_des = data.desired_pressure_mpa
    k = data.error_band_pct / 100.0
    ax_p.axhspan(
        p_des * (1 - k),
        p_des * (1 + k),
        xmin=0.0,
        xmax=1.0,
        facecolor=BAND,
        edgecolor=LIGHT,
        hatch="..",
        linewidth=0.0,
        label=f"±{data.error_band_pct:g} % error band about {p_des:g} MPa",
    )
    ax_p.axhline(p_des, color=MID, linewidth=0.8, linestyle=":")
    traces = [(data.new, 1)]
    if data.now is not None:
        traces.append((data.now, 0))
    for trace, i in traces:
        t_ms = np.asarray(trace.t_s, dtype=float) * 1e3
        s = style(i)
        every = _markevery(len(t_ms))
        ax_p.plot(
            t_ms,
            trace.brake_pressure_mpa,
            markevery=every,
            markersize=4,
            linewidth=1.6 if i == 0 else 1.3,
            label=plain(trace.label),
            **s,  # type: ignore[arg-type]
        )
        ax_x.plot(
            t_ms,
            trace.flapper_offset_um,
            markevery=every,
            markersize=4,
            linewidth=1.6 if i == 0 else 1.3,
            label=plain(trace.label),
            **s,  # type: ignore[arg-type]
        )
    for ax in (ax_p, ax_x):
        ax.axvline(width_ms, color=LIGHT, linewidth=0.8, linestyle="--")
    ax_p.set_ylabel("Brake pressure [MPa]")
    ax_x.set_ylabel("Flapper offset [µm]")
    ax_x.set_xlabel("Time [ms]")
    ax_p.set_ylim(bottom=min(0.0, ax_p.get_ylim()[0]))
    ax_p.legend(loc="center right", fontsize=8, framealpha=0.9)
    ax_x.legend(loc="upper right", fontsize=8, framealpha=0.9)
    ax_p.set_title(
        f"{data.current_ma:g} mA pulse of {width_ms:g} ms (dashed vertical: pulse end)",
        fontsize=9,
    )
    desc = (
        f"Brake pressure [MPa] and flapper offset [µm] against time [ms] for a "
        f"{data.current_ma:g} mA, {width_ms:g} ms pulse: "
        + "; ".join(
            f"{t.label}"
            + (
                f" settles at {t.final_pressure_mpa:.2f} MPa"
                if t.final_pressure_mpa is not None
                else ""
            )
            for t, _ in traces
        )
        + "."
    )
    return _finish(fig, title, fmt, desc, data.note)


# ------------------------------------------------------------- pressure-current
def pressure_current(data: PressureCurrentPlot, fmt: Format = "svg") -> bytes:
    """The static pressure-current curve: rising and falling branch, dead zone."""
    title = f"Pressure-current curve: {data.subject}"
    fig, (ax,) = new_figure(1)
    main = data.curve if data.curve is not None else data.reference
    ref = data.reference
    if data.curve is not None:
        ax.plot(
            ref.current_ma,
            ref.rising_mpa,
            color=LIGHT,
            linestyle=":",
            linewidth=1.2,
            label=plain(f"{ref.label}, rising and falling"),
        )
        ax.plot(ref.current_ma, ref.falling_mpa, color=LIGHT, linestyle=":", lw=1.2)
    every = _markevery(len(main.current_ma), 15)
    ax.plot(
        main.current_ma,
        main.rising_mpa,
        color=INK,
        linestyle="-",
        marker="^",
        markevery=every,
        markersize=5,
        linewidth=1.5,
        label=plain(f"{main.label}, rising current"),
    )
    ax.plot(
        main.current_ma,
        main.falling_mpa,
        color=MID,
        linestyle="--",
        marker="v",
        markevery=(every // 2, every),
        markersize=5,
        linewidth=1.5,
        label=plain(f"{main.label}, falling current"),
    )
    if main.dead_zone_ma is not None and math.isfinite(main.dead_zone_ma):
        ax.axvspan(
            0.0,
            main.dead_zone_ma,
            facecolor=BAND,
            edgecolor=LIGHT,
            hatch="//",
            linewidth=0.0,
            label=f"dead zone, 0 to {main.dead_zone_ma:.2f} mA",
        )
        ax.axvline(main.dead_zone_ma, color=INK, linewidth=0.8, linestyle="-.")
    ax.set_xlabel("Current [mA]")
    ax.set_ylabel("Brake pressure [MPa]")
    ax.set_xlim(left=0.0)
    ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]))
    ax.legend(loc="upper left", fontsize=8, framealpha=0.9)
    hyst = (
        f", hysteresis {main.hysteresis_pct:.2f} %"
        if main.hysteresis_pct is not None
        else ""
    )
    dz = (
        f"dead zone {main.dead_zone_ma:.2f} mA"
        if main.dead_zone_ma is not None
        else "no pressure rise in the sweep"
    )
    ax.set_title(
        f"Quasi-static sweep at {main.clearance_um:.2f} µm: {dz}{hyst}", fontsize=9
    )
    desc = (
        f"Brake pressure [MPa] against current [mA], rising and falling branches at "
        f"{main.clearance_um:.2f} µm clearance; {dz}{hyst}."
    )
    return _finish(fig, title, fmt, desc, data.note)


# -------------------------------------------------------------------- clearance
def _threshold_line(ax: Axes, threshold_um: float) -> None:
    ax.axhline(
        threshold_um,
        color=INK,
        linestyle=(0, (9, 3, 2, 3)),
        linewidth=1.8,
        label=f"failure threshold {threshold_um:.3f} µm",
    )


MAX_SAMPLE_MARKERS = 1000
"""Most oil-sample markers on the clearance picture."""


def _thinned(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)`` as drawn: its min/max envelope per pixel column."""
    keep = envelope_indices(x, y)
    return x[keep], y[keep]


def clearance(data: ClearancePlot, fmt: Format = "svg") -> bytes:
    """Clearance history with each oil sample marked and the threshold line.

    Linear in the samples: every series is an array; a long curve is drawn
    through its min/max envelope per pixel column (:mod:`app.plots.envelope`),
    the same line at the picture's resolution, and at most
    :data:`MAX_SAMPLE_MARKERS` samples are marked (one ``Line2D`` each series).
    """
    title = f"Clearance history: {data.subject}"
    n_samples = len(data.samples)
    curve = len(data.flight_cycles) > 0
    if not isinstance(data.samples, SampleSeries) or not (n_samples or curve):
        return _no_data(
            title,
            f"{NO_SAMPLES} for {data.subject}: the clearance is estimated from oil "
            f"samples, so there is no history to plot. Installed at "
            f"{data.initial_clearance_um:.2f} µm; failure threshold "
            f"{data.threshold_clearance_um:.2f} µm.",
            fmt,
        )
    samples = data.samples
    x = np.asarray(data.flight_cycles, dtype=np.float64)
    y = np.asarray(data.clearance_um, dtype=np.float64)
    gaps = None
    if data.gap_1_um is not None and data.gap_2_um is not None:
        gaps = (
            np.asarray(data.gap_1_um, dtype=np.float64),
            np.asarray(data.gap_2_um, dtype=np.float64),
        )
    fig, (ax,) = new_figure(1)
    ax.plot(
        *_thinned(x, y),
        color=INK,
        linestyle="-",
        linewidth=1.6,
        label="estimated clearance",
    )
    if gaps is not None:
        ax.plot(
            *_thinned(x, gaps[0]),
            color=MID,
            linestyle="--",
            linewidth=1.2,
            label="gap of nozzle 1 (approached side)",
        )
        ax.plot(
            *_thinned(x, gaps[1]),
            color=MID,
            linestyle="-.",
            linewidth=1.2,
            label="gap of nozzle 2",
        )
    # Beyond MAX_SAMPLE_MARKERS markers only overlap (and each is one SVG
    # element): every k-th sample is marked, and the legend says so.
    step = max(1, math.ceil(n_samples / MAX_SAMPLE_MARKERS))
    label = f"oil samples ({n_samples})"
    if not n_samples:
        label = "no oil samples on this stretch"
    if step > 1:
        label = f"oil samples ({n_samples}; every {step}th marked)"
    ax.plot(
        samples.flight_cycles[::step],
        samples.clearance_um[::step],
        linestyle="none",
        marker="o",
        markersize=6,
        markerfacecolor="white",
        markeredgecolor=INK,
        markeredgewidth=1.3,
        label=label,
    )
    if n_samples <= 25:
        for c, um, level in zip(
            samples.flight_cycles.tolist(),
            samples.clearance_um.tolist(),
            samples.level.tolist(),
            strict=True,
        ):
            ax.annotate(
                plain(f"L{level:g}"),
                (c, um),
                textcoords="offset points",
                xytext=(0, 8),
                ha="center",
                fontsize=7,
                color=MID,
            )
    _threshold_line(ax, data.threshold_clearance_um)
    m_lo, m_hi = measurements.draw_measurements(ax, data)
    ax.axhline(
        data.initial_clearance_um,
        color=LIGHT,
        linestyle=":",
        linewidth=1.0,
        label=f"installed {data.initial_clearance_um:.2f} µm",
    )
    if (
        data.as_of_flight_cycles is not None
        and data.clearance_p05_um is not None
        and data.clearance_p95_um is not None
    ):
        now = float(y[-1]) if y.size else math.nan
        if data.posterior is not None and len(data.posterior.p50_um):
            now = data.posterior.p50_um[-1]  # the quantiles are the posterior's
        ax.errorbar(
            [data.as_of_flight_cycles],
            [now],
            yerr=[
                [max(now - data.clearance_p05_um, 0.0)],
                [max(data.clearance_p95_um - now, 0.0)],
            ],
            fmt="s",
            color=INK,
            markersize=6,
            capsize=5,
            label=(
                f"now: {now:.2f} µm (p05 {data.clearance_p05_um:.2f}, "
                f"p95 {data.clearance_p95_um:.2f})"
            ),
        )
    drawn = [y, *(gaps or ())]
    finite = [v[np.isfinite(v)] for v in drawn]
    # Lists, not star-args: with a single drawn value (every sample at one
    # count) there is nothing to unpack besides the bound itself.
    lo = min([data.initial_clearance_um, *(float(v.min()) for v in finite if v.size)])
    hi = max([data.threshold_clearance_um, *(float(v.max()) for v in finite if v.size)])
    lo, hi = min(lo, m_lo), max(hi, m_hi)
    pad = 0.08 * (hi - lo) if hi > lo else 1.0
    ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlabel("Flight cycles")
    ax.set_ylabel("Nozzle-flapper clearance [µm]")
    # Wear climbs from the lower left to the right: the middle left is free.
    ax.legend(loc="center left", fontsize=8, framealpha=0.9)
    ax.set_title(
        "Markers: oil samples, labelled with their contamination level", fontsize=9
    )
    desc = (
        f"Nozzle-flapper clearance [µm] against flight cycles with "
        f"{n_samples} oil samples; threshold "
        f"{data.threshold_clearance_um:.2f} µm."
    )
    if gaps is not None and gaps[0].size:
        desc += (
            f" Per-nozzle erosion: nozzle 1 gap {gaps[0][-1]:.2f} µm, "
            f"nozzle 2 gap {gaps[1][-1]:.2f} µm (the clearance is their mean)."
        )
    desc += measurements.measurement_note(data)
    return _finish(fig, title, fmt, desc)


# ----------------------------------------------------------- frequency response
def frequency_response(data: FrequencyResponsePlot, fmt: Format = "svg") -> bytes:
    """Bode plot of current -> brake pressure, the valve now beside new.

    Gain [dB] and phase [deg] against frequency [Hz] on a log axis, the -3 dB
    line dotted and each curve's bandwidth marked by a vertical line.
    """
    title = f"Frequency response: {data.subject}"
    fig, (ax_g, ax_p) = new_figure(2, sharex=True)
    f = np.asarray(data.frequencies_hz, dtype=float)
    curves = [(data.new, 1)]
    if data.now is not None:
        curves.append((data.now, 0))
    ax_g.axhline(-3.0, color=LIGHT, linewidth=0.8, linestyle=":", label="-3 dB")
    ax_p.axhline(-90.0, color=LIGHT, linewidth=0.8, linestyle=":", label="-90°")
    for curve, i in curves:
        s = style(i)
        ax_g.semilogx(
            f,
            curve.gain_db,
            markersize=4,
            linewidth=1.6 if i == 0 else 1.3,
            label=plain(curve.label),
            **s,  # type: ignore[arg-type]
        )
        ax_p.semilogx(
            f,
            curve.phase_deg,
            markersize=4,
            linewidth=1.6 if i == 0 else 1.3,
            label=plain(curve.label),
            **s,  # type: ignore[arg-type]
        )
        if curve.bandwidth_hz is not None:
            ax_g.axvline(
                curve.bandwidth_hz,
                color=MID if i == 0 else LIGHT,
                linewidth=0.8,
                linestyle="--",
            )
    ax_g.set_ylabel("Gain [dB]")
    ax_p.set_ylabel("Phase [deg]")
    ax_p.set_xlabel("Frequency [Hz]")
    ax_g.legend(loc="lower left", fontsize=8, framealpha=0.9)
    ax_g.set_title(
        f"Brake pressure per coil current, {data.bias_ma:g} ± {data.amplitude_ma:g} "
        "mA sine (first harmonic; dashed: bandwidth)",
        fontsize=9,
    )

    def hz(v: float | None) -> str:
        return "not reached" if v is None else f"{v:.1f} Hz"

    desc = (
        "Gain [dB] and phase [deg] of the brake pressure against frequency [Hz]: "
        + "; ".join(
            f"{c.label}: bandwidth {hz(c.bandwidth_hz)}, -90° at {hz(c.phase_90_hz)}"
            for c, _ in curves
        )
        + "."
    )
    return _finish(fig, title, fmt, desc, data.note)
