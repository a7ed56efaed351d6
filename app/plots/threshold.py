"""The picture of a valve type's threshold distribution (eq 24 over its units).

Pure rendering (:mod:`app.plots`): a histogram of the threshold draws of the
units that pass the type's acceptance test, the point threshold, the type's
initial clearance and the p05, p50 and p95 marked, with the acceptance yield in
the title.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.plots.formats import Format
from app.plots.render import BAND, INK, MID, message_figure, new_figure, plain, to_bytes


@dataclass(frozen=True, slots=True)
class ThresholdPlot:
    """A threshold distribution in API units.

    Attributes
    ----------
    subject : str
        What is drawn (``"valve type nfpsv-paper"``).
    draws_um : sequence of float
        The threshold draws. [µm]
    nominal_um : float
        The point eq 24 threshold. [µm]
    initial_clearance_um : float
        The type's clearance when new. [µm]
    quantiles_um : dict of str to float
        ``p05``, ``p50``, ``p95`` at least. [µm]
    acceptance_yield : float or None
        Share of units within tolerance that pass the acceptance test. [1]
    """

    subject: str
    draws_um: Sequence[float]
    nominal_um: float
    initial_clearance_um: float
    quantiles_um: dict[str, float]
    acceptance_yield: float | None


def threshold_distribution(data: ThresholdPlot | None, fmt: Format = "svg") -> bytes:
    """Histogram of the threshold draws (density per µm), quantiles marked.

    ``None``: the type has no distribution yet (a picture saying so).
    """
    title = "Threshold distribution (eq 24 over calibration and accepted units)"
    if data is None:
        fig = message_figure(title, "No threshold distribution for this type yet.")
        return to_bytes(fig, fmt, title=title)
    title = f"Threshold distribution: {data.subject}"
    d = np.asarray(data.draws_um, dtype=float)
    fig, (ax,) = new_figure(1)
    lo = min(float(d.min()), data.initial_clearance_um)
    hi = float(d.max())
    bins = np.arange(np.floor(lo), np.ceil(hi) + 0.5, 0.5)
    ax.hist(d, bins=bins, density=True, color=BAND, edgecolor=MID, linewidth=0.6)
    ax.axvline(
        data.initial_clearance_um,
        color=MID,
        linestyle="--",
        linewidth=1.0,
        label=f"initial clearance {data.initial_clearance_um:.2f} µm",
    )
    ax.axvline(
        data.nominal_um,
        color=INK,
        linewidth=1.4,
        label=f"point threshold {data.nominal_um:.2f} µm",
    )
    for name, dash in (
        ("p05", (0, (2, 2))),
        ("p50", (0, (6, 2))),
        ("p95", (0, (2, 2))),
    ):
        q = data.quantiles_um.get(name)
        if q is not None:
            ax.axvline(
                q, color=INK, linestyle=dash, linewidth=1.0, label=f"{name} {q:.2f} µm"
            )
    ax.set_xlabel("Threshold clearance [µm]")
    ax.set_ylabel("Density [1/µm]")
    ax.legend(loc="upper left", fontsize=8, framealpha=0.9)
    y = data.acceptance_yield
    note = (
        "every unit within tolerance"
        if y is None
        else f"units that pass the acceptance test ({100 * y:.0f} % yield)"
    )
    ax.set_title(plain(f"{d.size} draws, {note}"), fontsize=9)
    fig.suptitle(plain(title), fontsize=12)
    desc = (
        f"Histogram of {d.size} eq 24 threshold draws [µm] with the point threshold "
        f"{data.nominal_um:.2f} µm, the initial clearance and p05/p50/p95 marked."
    )
    return to_bytes(fig, fmt, title=title, description=desc)
