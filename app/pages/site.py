"""The HTML pages: a valve's page (its pictures and latest samples) and the
fleet's page.
"""

from __future__ import annotations

from typing import Any
from urllib.parse import quote

from sqlalchemy.orm import Session

from app.core.errors import AppError, NoSamples
from app.planning import ranking
from app.prognosis import answers, frequency, life
from app.prognosis import valves as valve_service
from app.records import measurement_rows, population, samples
from app.records.state import ServiceState
from engine import duty as engine_duty

# ------------------------------------------------------------------- the pages
LATEST_SAMPLES = 10


VALVE_PLOTS = (
    ("step-response", "Pulse response now vs new", 800),
    ("pressure-current", "Pressure-current curve", 600),
    ("clearance", "Clearance history", 600),
    ("remaining-life", "Remaining-life forecast", 800),
    ("frequency-response", "Frequency response now vs new", 800),
)


def valve_page(state: ServiceState, session: Session, valve_id: str) -> dict[str, Any]:
    """What ``/ui/valves/{valve_id}`` shows, each number as the JSON API gives it.

    Returns the valve (``GET /valves/{valve_id}``), its latest samples, its
    clearance and remaining life (``GET .../clearance`` and ``.../remaining-life``;
    None without samples, with the 409's detail instead) and the plot URLs.
    """
    valve = valve_service.get(session, valve_id)
    listed = samples.list_samples(session, valve_id, limit=1, offset=0)
    count = int(listed["count"])
    latest: list[dict[str, Any]] = []
    if count:
        offset = max(0, count - LATEST_SAMPLES)
        latest = samples.list_samples(
            session, valve_id, limit=LATEST_SAMPLES, offset=offset
        )["data"]
        latest.reverse()
    clearance_answer = remaining = None
    detail = None
    try:
        clearance_answer = answers.clearance(state, session, valve_id)
        remaining = life.remaining_life(state, session, valve_id)
    except NoSamples as exc:
        detail = exc.detail
    vt = state.types.resolve(session, valve["valve_type"])
    duty_page = {
        "erosion": vt.wear.erosion,
        "segments": [
            {
                "name": seg.name,
                "current_ma": seg.current * 1e3,
                "duration_s": seg.duration,
            }
            for seg in engine_duty.duty_profile(vt).segments
        ],
        "total_s": engine_duty.duty_profile(vt).total_time,
    }
    dynamics: dict[str, Any] | None = None
    dynamics_detail = None
    try:
        dynamics = frequency.valve_frequency_response(state, session, valve_id)
    except AppError as exc:
        dynamics_detail = exc.detail
    measured = [
        m
        for m in measurement_rows.list_for_valve(session, valve_id)["data"]
        if not m.get("voided")
    ]
    inconsistent = list((remaining or {}).get("inconsistent_measurements") or [])
    prior_answer = population.population_public(session, valve["valve_type"])
    session.close()
    base = f"/valves/{quote(valve_id, safe='')}/plots"
    plot_list = [
        {
            "src": f"{base}/{kind}",
            "png": f"{base}/{kind}?format=png",
            "alt": f"{caption} of valve {valve_id}",
            "caption": caption,
            "height": height,
        }
        for kind, caption, height in VALVE_PLOTS
    ]
    return {
        "valve": valve,
        "samples": latest,
        "sample_count": count,
        "clearance": clearance_answer,
        "life": remaining,
        "no_samples_detail": detail,
        "plots": plot_list,
        "duty": duty_page,
        "dynamics": dynamics,
        "dynamics_detail": dynamics_detail,
        "measurements": measured,
        "inconsistent": inconsistent,
        "fleet_prior": prior_answer,
    }


def fleet_page(
    state: ServiceState, session: Session, *, scenario: str, limit: int
) -> dict[str, Any]:
    """What ``/ui/fleet`` shows: ``GET /fleet/remaining-life``'s ranking."""
    answer = ranking.fleet(state, session, scenario=scenario, limit=limit)
    return {
        "rows": answer["data"],
        "without": answer.get("valves_without_samples", 0),
        "scenario": scenario,
        "limit": limit,
    }
