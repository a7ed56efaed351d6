"""Pure rendering of valve-life's pictures: plain data in API units to SVG/PNG.

No database, no engine, no HTTP: :mod:`app.pages.valve_plots` gathers the data and
calls these. See :mod:`app.plots.render` for the thread-safety and determinism
rules and :mod:`app.plots.charts` and :mod:`app.plots.life_charts` for the
charts.

matplotlib is imported on the first render, not with the service (it costs
about 0.5 s and 30 MB that a process serving no picture need not pay): the chart
functions are loaded lazily (PEP 562).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from app.plots.formats import FORMATS, MEDIA_TYPES, NO_SAMPLES, Format

if TYPE_CHECKING:
    from app.plots.charts import (
        clearance,
        frequency_response,
        pressure_current,
        step_response,
    )
    from app.plots.life_charts import erosion_rate, remaining_life, service_life
    from app.plots.measurements import erosion_factor

_CHARTS = frozenset(
    {
        "clearance",
        "frequency_response",
        "pressure_current",
        "step_response",
    }
)
_LIFE_CHARTS = frozenset({"erosion_rate", "remaining_life", "service_life"})
_MEASUREMENT_CHARTS = frozenset({"erosion_factor"})

__all__ = [
    "FORMATS",
    "MEDIA_TYPES",
    "NO_SAMPLES",
    "Format",
    "clearance",
    "erosion_factor",
    "erosion_rate",
    "frequency_response",
    "pressure_current",
    "remaining_life",
    "service_life",
    "step_response",
]


def __getattr__(name: str) -> Any:
    if name in _CHARTS:
        from app.plots import charts

        return getattr(charts, name)
    if name in _LIFE_CHARTS:
        from app.plots import life_charts

        return getattr(life_charts, name)
    if name in _MEASUREMENT_CHARTS:
        from app.plots import measurements

        return getattr(measurements, name)
    raise AttributeError(f"module 'app.plots' has no attribute {name!r}")
