"""Plot endpoints: SVG by default, PNG with ``?format=png`` (reads: no key needed).

==============================================  =======================================
Path                                            Picture
==============================================  =======================================
``GET /valves/{valve_id}/plots/step-response``  pulse response now vs new (20 % band)
``GET /valves/{valve_id}/plots/pressure-current``  static curve, dead zone marked
``GET /valves/{valve_id}/plots/clearance``      clearance history, samples, threshold
``GET /valves/{valve_id}/plots/remaining-life``  forecast fan (p05-p95, median)
``GET /valves/{valve_id}/plots/frequency-response``  Bode plot now beside new
``GET /valve-types/{type_id}/plots/erosion-rate``  erosion rate vs distance (Fig 11)
``GET /valve-types/{type_id}/plots/erosion-factor``  erosion-factor population
``GET /valve-types/{type_id}/plots/threshold``  threshold distribution, yield
``GET /plots/service-life``                     Table 4 as a clearance-vs-cycles chart
==============================================  =======================================

A valve without oil samples gets a picture that says so, never an error; an
unknown valve or type is the usual 404 envelope (JSON).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import anyio
import anyio.to_thread
from fastapi import APIRouter, Query, Response
from pydantic import ValidationError

from app.api.deps import StateDep, TypeId, ValveId
from app.core.errors import UnprocessableInput, validation_detail, validation_fields
from app.pages import fleet_plots, life_plots
from app.pages import valve_plots as service
from app.plots import MEDIA_TYPES
from app.prognosis import threshold_distribution as threshold_published
from app.records.state import ServiceState
from app.schemas.common import ID_PATTERN
from app.schemas.errors import error_responses
from app.schemas.life import Scenario, ServiceLifeRequest

router = APIRouter(tags=["plots"])

PlotFormat = Literal["svg", "png"]
FormatQuery = Query(
    default="svg",
    alias="format",
    description="`svg` (default, image/svg+xml) or `png` (image/png).",
)


def _image_responses(what: str, *codes: int) -> dict[int | str, dict[str, Any]]:
    return {
        200: {
            "description": f"{what}: SVG by default, PNG with `?format=png`.",
            "content": {
                "image/svg+xml": {"schema": {"type": "string"}},
                "image/png": {"schema": {"type": "string", "format": "binary"}},
            },
        }
    } | error_responses(*codes)


async def _render(state: ServiceState, draw: Callable[..., bytes], *args: Any) -> bytes:
    """Draw in a thread of the pictures' own small pool (``max_concurrent_renders``).

    Renders are long; in the request threads, eight requests for one picture (one
    rendering, seven waiting for its result) took every thread and stalled
    ``GET /valves/{id}``. Here waiting requests hold no thread at all.
    """
    if state.render_limiter is None:
        state.render_limiter = anyio.CapacityLimiter(
            state.settings.max_concurrent_renders
        )

    def run() -> bytes:
        with state.db.read() as session:
            return draw(state, session, *args)

    return await anyio.to_thread.run_sync(run, limiter=state.render_limiter)


def _image(body: bytes, fmt: PlotFormat) -> Response:
    return Response(
        content=body,
        media_type=MEDIA_TYPES[fmt],
        headers={
            "Cache-Control": "no-cache",
            "X-Content-Type-Options": "nosniff",
            # An SVG opened on its own is a document: it may run nothing.
            "Content-Security-Policy": "default-src 'none'; style-src 'unsafe-inline'",
        },
    )


@router.get(
    "/valves/{valve_id}/plots/step-response",
    response_class=Response,
    summary="Plot: pulse response of the valve now vs new",
    responses=_image_responses("Brake pressure and flapper offset", 404, 422),
)
async def step_response(
    state: StateDep,
    valve_id: str = ValveId,
    fmt: PlotFormat = FormatQuery,
) -> Response:
    """Brake pressure [MPa] and flapper offset [µm] against time [ms] for the
    paper's 60 mA, 0.2 s pulse, at the valve's estimated clearance and at its
    installed clearance, with the ±20 % steady-state error band of eq 24. Without
    oil samples only the installed clearance is drawn and the picture says so."""
    image = await _render(state, service.step_response_image, valve_id, fmt)
    return _image(image, fmt)


@router.get(
    "/valves/{valve_id}/plots/pressure-current",
    response_class=Response,
    summary="Plot: static pressure-current curve with the dead zone",
    responses=_image_responses("Pressure-current curve", 404, 422),
)
async def pressure_current(
    state: StateDep,
    valve_id: str = ValveId,
    fmt: PlotFormat = FormatQuery,
) -> Response:
    """Brake pressure [MPa] against current [mA], rising and falling branches of
    a 0-60-0 mA quasi-static sweep at the valve's estimated clearance (the new
    valve's curve dotted), the dead zone shaded."""
    image = await _render(state, service.pressure_current_image, valve_id, fmt)
    return _image(image, fmt)


@router.get(
    "/valves/{valve_id}/plots/clearance",
    response_class=Response,
    summary="Plot: clearance history with the oil samples and the threshold",
    responses=_image_responses("Clearance history", 404, 422),
)
async def clearance(
    state: StateDep,
    valve_id: str = ValveId,
    fmt: PlotFormat = FormatQuery,
) -> Response:
    """Nozzle-flapper clearance [µm] against flight cycles, through every entry of
    ``GET /valves/{valve_id}/clearance``'s ledger, each oil sample marked with its
    level, the failure threshold as a line and today's p05-p95 as an error bar."""
    image = await _render(state, service.clearance_image, valve_id, fmt)
    return _image(image, fmt)


@router.get(
    "/valves/{valve_id}/plots/frequency-response",
    response_class=Response,
    summary="Plot: Bode plot of current -> brake pressure now vs new",
    responses=_image_responses("Frequency response", 404, 422),
)
def frequency_response(
    state: StateDep,
    valve_id: str = ValveId,
    fmt: PlotFormat = FormatQuery,
) -> Response:
    """Gain [dB] and phase [deg] against frequency [Hz] of the brake pressure for
    the 30 ± 6 mA sine test of ``GET /valves/{valve_id}/frequency-response``, at
    the valve's estimated clearance beside its installed clearance, each
    bandwidth (-3 dB) marked."""
    with state.db.read() as session:
        image = service.frequency_response_image(state, session, valve_id, fmt)
    return _image(image, fmt)


@router.get(
    "/valves/{valve_id}/plots/remaining-life",
    response_class=Response,
    summary="Plot: remaining-life forecast fan to the threshold",
    responses=_image_responses("Remaining-life forecast", 404, 422),
)
async def remaining_life(
    state: StateDep,
    valve_id: str = ValveId,
    fmt: PlotFormat = FormatQuery,
    scenario: Scenario = Query(default="hold", description="Forecast scenario."),
) -> Response:
    """Clearance [µm] against flight cycles: the history, then the median forecast
    and a band whose edges reach the threshold at the p05 and p95 remaining life
    of ``GET /valves/{valve_id}/remaining-life`` (the deterministic path under the
    scenario, stretched in cycles to each quantile)."""
    image = await _render(
        state, life_plots.remaining_life_image, valve_id, fmt, scenario
    )
    return _image(image, fmt)


@router.get(
    "/valve-types/{type_id}/plots/erosion-rate",
    response_class=Response,
    summary="Plot: erosion rate against nozzle-flapper distance",
    responses=_image_responses("Erosion-rate curve", 404, 422),
)
async def erosion_rate(
    state: StateDep,
    type_id: str = TypeId,
    fmt: PlotFormat = FormatQuery,
) -> Response:
    """Erosion rate [kg/(m²·s)] on a log scale against distance [µm], 10-90 µm, at
    levels 6-9, with the type's initial clearance and threshold (Fig 11)."""
    image = await _render(state, life_plots.erosion_rate_image, type_id, fmt)
    return _image(image, fmt)


@router.get(
    "/valve-types/{type_id}/plots/erosion-factor",
    response_class=Response,
    summary="Plot: the type's erosion-factor population (fleet learning)",
    responses=_image_responses("Erosion-factor population", 404, 422),
)
async def erosion_factor(
    state: StateDep,
    type_id: str = TypeId,
    fmt: PlotFormat = FormatQuery,
) -> Response:
    """Density of the log erosion-rate factor over the type's valves as fitted
    (``GET /valve-types/{type_id}/erosion-factor``) against the model's default
    prior, each informing valve's own evidence as a bar (mean and 90 %), and
    whether the fleet prior is on."""
    image = await _render(state, fleet_plots.erosion_factor_image, type_id, fmt)
    return _image(image, fmt)


@router.get(
    "/valve-types/{type_id}/plots/threshold",
    response_class=Response,
    summary="Plot: the type's eq 24 threshold distribution",
    responses=_image_responses("Threshold distribution", 404, 422),
)
async def threshold(
    state: StateDep,
    type_id: str = TypeId,
    fmt: PlotFormat = FormatQuery,
) -> Response:
    """Histogram of the threshold draws [µm] of the units that pass the type's
    acceptance test (``GET /valve-types/{type_id}/threshold``'s
    ``distribution``), with the point threshold, the initial clearance and
    p05/p50/p95 marked, and the acceptance yield."""
    image = await _render(state, threshold_published.image, type_id, fmt)
    return _image(image, fmt)


@router.get(
    "/plots/service-life",
    response_class=Response,
    summary="Plot: the paper's Table 4 as a clearance-vs-cycles chart",
    responses=_image_responses("Service-life chart", 404, 422),
)
async def service_life(
    state: StateDep,
    fmt: PlotFormat = FormatQuery,
    valve_type: str = Query(
        default="nfpsv-paper", min_length=1, max_length=128, pattern=ID_PATTERN
    ),
    start_level: int = Query(default=6, ge=-2, le=12, description="[1]"),
    flights_per_maintenance: int = Query(
        default=500, ge=1, le=1_000_000, description="M. [flight cycles]"
    ),
    maintenances_per_level: int = Query(
        default=10, ge=1, le=100_000, description="n_i. [1]"
    ),
    erosion_allowance_um: float = Query(
        default=11.0,
        ge=0.001,
        le=1000.0,
        allow_inf_nan=False,
        description="Erosion the valve may take, 0.001 to 1000. [µm]",
    ),
) -> Response:
    """The calculator of ``POST /service-life`` (eqs 25-27) drawn: clearance [µm]
    against flight cycles, level by level, with the contamination level as steps
    on the right axis. The defaults are Table 4's case (15091 cycles)."""
    try:
        body = ServiceLifeRequest(
            valve_type=valve_type,
            start_level=start_level,
            flights_per_maintenance=flights_per_maintenance,
            maintenances_per_level=maintenances_per_level,
            erosion_allowance_um=erosion_allowance_um,
        )
    except ValidationError as exc:
        fields = validation_fields(
            [{**e, "loc": ("query", *e["loc"])} for e in exc.errors()]
        )
        raise UnprocessableInput(validation_detail(fields), fields) from None
    image = await _render(state, life_plots.service_life_image, body, fmt)
    return _image(image, fmt)
