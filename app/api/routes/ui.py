"""Server-rendered pages: ``/ui/valves/{valve_id}`` and ``/ui/fleet``.

Jinja2 templates in ``app/templates`` with autoescaping on, plain CSS from
``app/static``, no JavaScript. The pages are left out of the OpenAPI schema (the
JSON API is the contract; these are for people). Every number shown is the JSON
API's, carried in a ``data-value`` attribute beside its formatted text.
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from typing import Any

from fastapi import APIRouter, FastAPI, Path, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from jinja2 import Environment, PackageLoader, select_autoescape

import app as app_package
from app.api.deps import StateDep
from app.core.errors import AppError, validation_detail, validation_fields
from app.pages import due_pages, site
from app.schemas.common import ID_PATTERN

router = APIRouter(prefix="/ui", include_in_schema=False)

PAGE_HEADERS = {
    # The pages run no script at all; styles and images come from this service.
    "Content-Security-Policy": (
        "default-src 'self'; script-src 'none'; object-src 'none'; "
        "base-uri 'none'; form-action 'self'; frame-ancestors 'none'"
    ),
    "X-Content-Type-Options": "nosniff",
    "Cache-Control": "no-cache",
}


@lru_cache(maxsize=1)
def _env() -> Environment:
    env = Environment(
        loader=PackageLoader("app", "templates"),
        autoescape=select_autoescape(["html"], default=True),
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.globals["version"] = app_package.__version__
    return env


@lru_cache(maxsize=1)
def _css() -> bytes:
    return resources.files("app").joinpath("static/style.css").read_bytes()


def _page(template: str, status_code: int = 200, **context: object) -> HTMLResponse:
    html = _env().get_template(template).render(**context)
    return HTMLResponse(html, status_code=status_code, headers=PAGE_HEADERS)


def _error_page(exc: AppError) -> HTMLResponse:
    return _page(
        "error.html",
        status_code=exc.status_code,
        error=exc.error,
        status_code_text=exc.status_code,
        detail=exc.detail,
    )


def add_page_error_handlers(application: FastAPI) -> None:
    """Errors on ``/ui`` pages as HTML pages (a bad query such as
    ``/ui/fleet?scenario=foo`` included); every other path keeps the JSON
    envelope of the handlers installed before."""
    previous = dict(application.exception_handlers)

    def handler_for(kind: type[Exception]) -> Any:
        fallback = previous[kind]

        async def handle(request: Request, exc: Exception) -> Any:
            if not request.url.path.startswith("/ui/") or request.method != "GET":
                result = fallback(request, exc)
                if hasattr(result, "__await__"):
                    result = await result
                return result
            if isinstance(exc, AppError):
                return _error_page(exc)
            assert isinstance(exc, RequestValidationError)
            fields = validation_fields(exc.errors())
            return _page(
                "error.html",
                status_code=422,
                error="UnprocessableInput",
                status_code_text=422,
                detail=validation_detail(fields),
            )

        return handle

    for kind in (AppError, RequestValidationError):
        application.add_exception_handler(kind, handler_for(kind))


@router.get("", response_class=RedirectResponse)
def index() -> RedirectResponse:
    """The fleet page is the start page."""
    return RedirectResponse("/ui/fleet", status_code=307)


@router.get("/static/style.css")
def stylesheet() -> Response:
    """The pages' stylesheet."""
    return Response(
        _css(), media_type="text/css", headers={"Cache-Control": "max-age=3600"}
    )


@router.get("/fleet", response_class=HTMLResponse)
def fleet(
    state: StateDep,
    scenario: str = Query(default="hold", max_length=32),
    basis: str = Query(default="p05", max_length=32),
    within_flight_cycles: str = Query(default="", max_length=16),
    before: str = Query(default="", max_length=16),
    within_days: str = Query(default="", max_length=16),
    today: str = Query(default="", max_length=16),
    aircraft_registration: str = Query(default="", max_length=128),
    position: str = Query(default="", max_length=128),
    valve_type: str = Query(default="", max_length=128),
    include_off_wing: str = Query(default="", max_length=8),
    sort: str = Query(default="planning_remaining_flight_cycles", max_length=64),
    order: str = Query(default="asc", max_length=8),
) -> HTMLResponse:
    """The planner's page: every valve by remaining cycles on the planning basis,
    bands overdue / due / later (off-wing on request), date and cycle windows,
    filters, sort, export."""
    try:
        page = due_pages.fleet_page(
            state,
            scenario=scenario,
            basis=basis,
            within_flight_cycles=within_flight_cycles,
            before=before,
            within_days=within_days,
            today=today,
            aircraft_registration=aircraft_registration,
            position=position,
            valve_type=valve_type,
            include_off_wing=include_off_wing,
            sort=sort,
            order=order,
        )
    except AppError as exc:
        return _error_page(exc)
    return _page("fleet.html", **page)


@router.get("/valves/{valve_id}", response_class=HTMLResponse)
def valve(
    state: StateDep,
    valve_id: str = Path(min_length=1, max_length=128, pattern=ID_PATTERN),
) -> HTMLResponse:
    """One valve: identity, latest samples, clearance and remaining life, plots."""
    try:
        with state.db.read() as session:
            page = site.valve_page(state, session, valve_id)
    except AppError as exc:
        return _error_page(exc)
    return _page("valve.html", **page)
