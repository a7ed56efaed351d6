"""The due list (``GET /fleet/due``)."""

import re
from datetime import date, datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, Field

from app.schemas.life import Scenario, TypeNotEvaluated

Basis = Literal["p05", "p50", "deterministic"]


def _iso_date(value: Any) -> Any:
    """Only ``YYYY-MM-DD`` (pydantic would also read ``0`` as a Unix time)."""
    if isinstance(value, str) and not re.fullmatch(r"\d{4}-\d{2}-\d{2}", value):
        raise ValueError("a date YYYY-MM-DD")
    return value


IsoDate = Annotated[date, BeforeValidator(_iso_date)]
"""A calendar date written ``YYYY-MM-DD``."""
Band = Literal["overdue", "due", "later", "off-wing"]
DueSort = Literal[
    "planning_remaining_flight_cycles",
    "valve_id",
    "aircraft_registration",
    "position",
    "valve_type",
    "band",
    "as_of_flight_cycles",
    "clearance_um",
    "remaining_flight_cycles",
    "remaining_flight_cycles_p05",
    "remaining_flight_cycles_p50",
    "remaining_flight_cycles_p95",
    "predicted_failure_flight_cycles",
    "due_date",
    "days_to_due",
    "probability_failure_before",
    "cycles_per_day",
]


class UtilisationPublic(BaseModel):
    """An aircraft's utilisation and the readings it rests on."""

    cycles_per_day: float = Field(description="[flight cycles / day]")
    window_start: datetime = Field(description="First reading used.")
    window_end: datetime = Field(description="Latest reading: the anchor of dates.")
    window_days: float = Field(description="[days]")
    readings: int = Field(description="Readings in the window.")
    anchor_flight_cycles: int = Field(
        description="The counter at window_end. [flight cycles]"
    )
    source: str = Field(
        description="'oil samples' (the samples' dates and counts) or 'counter'."
    )


class DueRow(BaseModel):
    """One valve of the due list."""

    valve_id: str
    valve_type: str
    part_number: str | None
    serial_number: str | None
    aircraft_registration: str | None
    position: str | None
    band: Band = Field(
        description=(
            "overdue: failed, no cycles left on the basis, or a due date before "
            "today; due: within the window asked for; later: beyond it; "
            "off-wing: removed from its aircraft (listed with include_off_wing)."
        )
    )
    off_wing: bool = Field(
        description="Removed from its last aircraft and not installed on another."
    )
    failed: bool = Field(description="The deterministic clearance is past threshold.")
    as_of_flight_cycles: int = Field(description="[flight cycles]")
    clearance_um: float = Field(
        description="The valve's own answer's (clearance_basis says which). [µm]"
    )
    clearance_basis: Literal["deterministic", "p50"] = Field(
        description=(
            "deterministic: the oil-only clearance; p50: the posterior median "
            "given the valve's measurements."
        )
    )
    threshold_clearance_um: float = Field(description="[µm]")
    remaining_flight_cycles: int = Field(description="Deterministic. [flight cycles]")
    remaining_flight_cycles_deterministic: int = Field(
        description="The same as remaining_flight_cycles, named by its basis. "
        "[flight cycles]"
    )
    remaining_flight_cycles_p05: int = Field(
        description=(
            "5th percentile: the valve's own GET /valves/{id}/remaining-life "
            "answer's. [flight cycles]"
        )
    )
    remaining_flight_cycles_p50: int = Field(description="[flight cycles]")
    remaining_flight_cycles_p95: int = Field(description="[flight cycles]")
    planning_remaining_flight_cycles: int = Field(
        description="The remaining cycles on the basis asked for. [flight cycles]"
    )
    planning_basis: Basis = Field(
        description=(
            "The basis of planning_remaining_flight_cycles, "
            "predicted_failure_flight_cycles and due_date."
        )
    )
    predicted_failure_flight_cycles: int = Field(
        description=(
            "Counter at failure on the basis (failed valves: the count where the "
            "threshold was crossed). [flight cycles]"
        )
    )
    due_date: date | None = Field(
        description="When the counter reaches it at the aircraft's utilisation."
    )
    days_to_due: int | None = Field(
        description="due_date minus today (negative: overdue). [days]"
    )
    probability_failure_before: float | None = Field(
        description=(
            "P(failure before `before`), with the utilisation (4 significant "
            "digits). [1]"
        )
    )
    measurements: int = Field(
        description="Measurements weighing the valve's answer (0: oil only)."
    )
    cycles_per_day: float | None = Field(description="[flight cycles / day]")
    utilisation: UtilisationPublic | None


class WorkPackageValve(BaseModel):
    """A valve in a work package."""

    valve_id: str
    position: str | None
    band: Band
    due_date: date | None
    planning_remaining_flight_cycles: int = Field(description="[flight cycles]")


class WorkPackage(BaseModel):
    """What is due on one aircraft."""

    aircraft_registration: str | None
    count: int
    overdue: int
    valves: list[WorkPackageValve]
    earliest_due_date: date | None
    fewest_remaining_flight_cycles: int = Field(description="[flight cycles]")
    cycles_per_day: float | None = Field(description="[flight cycles / day]")
    utilisation: UtilisationPublic | None


class DuePublic(BaseModel):
    """Valves due for replacement, fewest remaining cycles (on the basis) first."""

    basis: Basis
    bases: dict[str, str] = Field(
        description=(
            "Each row quantity's basis (p05, p50, p95 or deterministic), by field."
        )
    )
    scenario: Scenario
    today: date = Field(
        description="The date a due date before which is overdue (today= or the "
        "server's UTC date)."
    )
    within_flight_cycles: int | None
    before: date | None = Field(
        description="The date asked for, or today + within_days."
    )
    within_days: int | None = Field(description="[days]")
    count: int
    data: list[DueRow]
    work_packages: list[WorkPackage]
    expected_failures_before: float | None = Field(
        description=(
            "Expected failures before `before`: the sum of the probabilities of "
            "every valve the filters match (listed as due or not)."
        )
    )
    valves_without_samples: int
    valves_off_wing: int = Field(
        description="Valves the filters match that are off-wing (listed only "
        "with include_off_wing)."
    )
    types_not_evaluated: list[TypeNotEvaluated]
