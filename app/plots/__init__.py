"""Pure rendering of valve-life's pictures: plain data in API units to SVG/PNG.

No database, no engine, no HTTP: :mod:`app.services.plots` gathers the data and
calls these. See :mod:`app.plots.render` for the thread-safety and determinism
rules and :mod:`app.plots.charts` for the charts.
"""

from app.plots.charts import (
    clearance,
    erosion_rate,
    pressure_current,
    remaining_life,
    service_life,
    step_response,
)
from app.plots.render import FORMATS, MEDIA_TYPES, Format

__all__ = [
    "FORMATS",
    "MEDIA_TYPES",
    "Format",
    "clearance",
    "erosion_rate",
    "pressure_current",
    "remaining_life",
    "service_life",
    "step_response",
]
