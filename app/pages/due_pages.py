"""The due list as bytes and as a page: its JSON or CSV body memoised per fleet
state and query (CSV cells safe to open in a spreadsheet), and the fleet
page's table.
"""

from __future__ import annotations

import csv
import io
from datetime import date, datetime
from typing import Any, Literal

import pydantic_core

from app.core.csv_guard import guard_text
from app.core.errors import AppError, UnprocessableInput, field_error
from app.planning import due, forecast
from app.records.state import ServiceState


def due_body(state: ServiceState, fmt: Literal["json", "csv"], **params: Any) -> bytes:
    """The due list as JSON or CSV bytes, memoised per fleet state and query.

    ``params``: those of :func:`due_list`. The JSON is the answer as built
    (``app.schemas.due.DuePublic`` documents it; the tests check every answer
    against it): validating 10,000 rows would double the cold time.
    """
    if params.get("today") is None:  # the memo key carries the date
        from datetime import UTC

        params["today"] = datetime.now(UTC).date()
    key = ("fleet-due", *forecast.fleet_key(state), fmt, tuple(sorted(params.items())))
    hit: bytes | None = state.answers.get(key)
    if hit is not None:
        return hit
    answer = due.due_list(state, **params)
    if fmt == "csv":
        body = due_csv(answer).encode()
    else:
        body = pydantic_core.to_json(answer)
    if not answer["types_not_evaluated"]:  # else a type may be ready next time
        state.answers.put(key, body)
    return body


# ----------------------------------------------------------------------- CSV
CSV_COLUMNS = (
    "valve_id",
    "part_number",
    "serial_number",
    "aircraft_registration",
    "position",
    "valve_type",
    "band",
    "off_wing",
    "failed",
    "as_of_flight_cycles",
    "due_date_{basis}",
    "days_to_due_{basis}",
    "planning_remaining_flight_cycles_{basis}",
    "predicted_failure_flight_cycles_{basis}",
    "remaining_flight_cycles_deterministic",
    "remaining_flight_cycles_p05",
    "remaining_flight_cycles_p50",
    "remaining_flight_cycles_p95",
    "probability_failure_before",
    "measurements",
    "cycles_per_day",
    "utilisation_window_start",
    "utilisation_window_end",
    "utilisation_source",
    "clearance_um",
    "clearance_basis",
    "threshold_clearance_um",
)
"""The CSV's columns; ``{basis}`` is the answer's planning basis (the header
names it, e.g. ``due_date_p05``)."""


CSV_DIGITS = {"clearance_um": 3, "threshold_clearance_um": 3, "cycles_per_day": 4}
"""Decimals of the CSV's non-integer numbers: µm to the nanometre, the
utilisation as the JSON gives it (cycles are whole, probabilities 4 significant
digits already)."""


def safe_cell(value: Any) -> Any:
    """A CSV cell a spreadsheet will not run as a formula.

    Text that would start a formula gets an apostrophe before it
    (:func:`app.core.csv_guard.guard_text`: also after leading spaces and
    after ``;``, OWASP's advice for CSV injection); numbers stay
    numbers, booleans are ``true``/``false``, None is an empty cell.
    """
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return value
    if isinstance(value, datetime):
        return value.isoformat().replace("+00:00", "Z")
    if isinstance(value, date):
        return value.isoformat()
    return guard_text(str(value))


def due_csv(answer: dict[str, Any]) -> str:
    """The due list's rows as CSV (one valve a row, ``CSV_COLUMNS``; the
    planning columns' headers name the basis)."""
    basis = answer["basis"]
    header = [c.format(basis=basis) for c in CSV_COLUMNS]
    fields = [c.replace("_{basis}", "") for c in CSV_COLUMNS]
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\r\n")
    writer.writerow(header)
    for r in answer["data"]:
        u = r["utilisation"] or {}
        flat = {
            **r,
            "utilisation_window_start": u.get("window_start"),
            "utilisation_window_end": u.get("window_end"),
            "utilisation_source": u.get("source"),
        }
        for name, digits in CSV_DIGITS.items():
            if flat[name] is not None:
                flat[name] = round(float(flat[name]), digits)
        writer.writerow([safe_cell(flat[c]) for c in fields])
    return out.getvalue()


# ------------------------------------------------------------- the fleet page
PAGE_COLUMNS = (
    ("band", "Band", False),
    ("due_date", "Due date ({basis})", False),
    ("valve_id", "Valve", False),
    ("aircraft_registration", "Aircraft / position", False),
    ("remaining_flight_cycles_p05", "p05 [flight cycles]", True),
    ("remaining_flight_cycles_p50", "p50 [flight cycles]", True),
)
"""The fleet page's columns: (row field, heading, numeric); the rest of a row is
in its details."""


DETAIL_FIELDS = (
    ("valve_type", "Type", None),
    ("part_number", "Part number", None),
    ("serial_number", "Serial number", None),
    ("position", "Position", None),
    ("as_of_flight_cycles", "As of [flight cycles]", 0),
    ("clearance_um", "Clearance ({clearance_basis}) [µm]", 3),
    ("threshold_clearance_um", "Threshold [µm]", 3),
    (
        "remaining_flight_cycles",
        "Remaining (deterministic) [flight cycles]",
        0,
    ),
    ("remaining_flight_cycles_p95", "p95 [flight cycles]", 0),
    ("planning_remaining_flight_cycles", "Remaining ({basis}) [flight cycles]", 0),
    ("predicted_failure_flight_cycles", "Failure at ({basis}) [flight cycles]", 0),
    ("days_to_due", "Days to due ({basis}) [days]", 0),
    ("probability_failure_before", "P(failure before {before}) [1]", 4),
    ("cycles_per_day", "Utilisation [flight cycles/day]", 1),
    ("measurements", "Measurements", 0),
)
"""A row's details on the fleet page: (row field, label, decimals or None for
text); labels name the basis of each quantity."""


def _page_error(name: str, value: str, allowed: str) -> AppError:
    msg = f"{value!r} is not allowed: {allowed}"
    return UnprocessableInput(f"{name}: {msg}", [field_error(["query", name], msg)])


def _page_date(name: str, value: str) -> date | None:
    text = value.strip()
    if not text:
        return None
    try:
        if len(text) != 10:
            raise ValueError(text)
        return date.fromisoformat(text)
    except ValueError:
        raise _page_error(name, text, "a date YYYY-MM-DD") from None


def _page_count(name: str, value: str, unit: str) -> int | None:
    text = value.strip()
    if not text:
        return None
    if not (text.isdigit() and int(text) <= forecast._INT_CAP):
        raise _page_error(name, text, f"a whole number of {unit} >= 0")
    return int(text)


def fleet_page(
    state: ServiceState,
    *,
    scenario: str = "hold",
    basis: str = "p05",
    within_flight_cycles: str = "",
    before: str = "",
    within_days: str = "",
    today: str = "",
    aircraft_registration: str = "",
    position: str = "",
    valve_type: str = "",
    include_off_wing: str = "",
    sort: str = "planning_remaining_flight_cycles",
    order: str = "asc",
) -> dict[str, Any]:
    """What ``/ui/fleet`` shows: the due list with every valve (bands overdue,
    due, later; off-wing on request), its filters, sort links and the export of
    exactly the rows shown. Text inputs as a form sends them (empty: not set); a
    bad value is a 422 naming it."""
    if scenario not in ("hold", "schedule"):
        raise _page_error("scenario", scenario, "hold or schedule")
    if basis not in ("p05", "p50", "deterministic"):
        raise _page_error("basis", basis, "p05, p50 or deterministic")
    if sort not in due.SORT_KEYS:
        raise _page_error("sort", sort, "a column of the table")
    if order not in ("asc", "desc"):
        raise _page_error("order", order, "asc or desc")
    if include_off_wing not in ("", "true", "false"):
        raise _page_error("include_off_wing", include_off_wing, "true or false")
    days = _page_count("within_days", within_days, "days")
    if days is not None and days > 36_500:
        raise _page_error("within_days", within_days, "at most 36500 days")
    query: dict[str, Any] = {
        "scenario": scenario,
        "basis": basis,
        "within_flight_cycles": _page_count(
            "within_flight_cycles", within_flight_cycles, "flight cycles"
        ),
        "before": _page_date("before", before),
        "within_days": days,
        "today": _page_date("today", today),
        "aircraft_registration": aircraft_registration or None,
        "position": position or None,
        "valve_type": valve_type or None,
        "include_off_wing": include_off_wing == "true",
    }
    answer = due.due_list(
        state,
        **query,
        only_due=False,
        sort=sort,
        order=order,  # type: ignore[arg-type]
    )
    fc = forecast.fleet_forecast(state, scenario)
    own = forecast.own_answers(state, scenario)
    with_samples = [v for v in fc.valves if v.valve_id in own.entries]
    options = {
        "aircraft_registration": sorted(
            {v.aircraft_registration for v in with_samples if v.aircraft_registration}
        ),
        "position": sorted({v.position for v in with_samples if v.position}),
        "valve_type": sorted({v.valve_type for v in with_samples}),
    }
    shown = {
        k: (v.isoformat() if isinstance(v, date) else "true" if v is True else v)
        for k, v in query.items()
        if v is not None and v is not False
    }
    sort_links = {}
    for field, _, _ in PAGE_COLUMNS:
        flip = "desc" if (field == sort and order == "asc") else "asc"
        sort_links[field] = {**shown, "sort": field, "order": flip}
    export = {**shown, "sort": sort, "order": order, "include_later": "true"}
    if "today" not in export:
        export["today"] = answer["today"].isoformat()
    bands = {
        b: sum(1 for r in answer["data"] if r["band"] == b) for b in due._BAND_ORDER
    }
    heads = {"basis": basis, "before": answer["before"] or "the date asked"}
    return {
        "rows": answer["data"],
        "packages": answer["work_packages"],
        "columns": [(f, h.format(**heads), n) for f, h, n in PAGE_COLUMNS],
        "details": DETAIL_FIELDS,
        "heads": heads,
        "bands": bands,
        "today": answer["today"],
        "before": answer["before"],
        "without": answer["valves_without_samples"],
        "off_wing": answer["valves_off_wing"],
        "not_evaluated": answer["types_not_evaluated"],
        "query": query,
        "sort": sort,
        "order": order,
        "sort_links": sort_links,
        "export_query": {**export, "format": "csv"},
        "export_json_query": export,
        "options": options,
    }
