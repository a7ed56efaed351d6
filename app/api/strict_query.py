"""Strict query strings: a query parameter the route does not declare is a 422.

Request bodies already refuse unknown fields (``extra="forbid"``); this makes the
query string consistent with them, so a mistyped or unsupported filter
(``?aircraft=B-6030`` for ``?aircraft_registration=``) is refused by name instead
of silently returning the unfiltered answer. Installed once for the whole
application (``FastAPI(dependencies=[STRICT_QUERY])``), so it covers every route.
"""

from __future__ import annotations

from fastapi import Depends, Request
from fastapi.routing import APIRoute

from app.api.deps import require_writer
from app.core.errors import UnprocessableInput, field_error

_CACHE_ATTR = "_valve_life_query_names"


def _declared(route: APIRoute) -> frozenset[str]:
    cached: frozenset[str] | None = getattr(route, _CACHE_ATTR, None)
    if cached is not None:
        return cached
    names: set[str] = set()
    stack = [route.dependant]
    while stack:  # the route's parameters and those of its dependencies
        dependant = stack.pop()
        for param in dependant.query_params:
            names.add(param.alias or param.name)
        stack.extend(dependant.dependencies)
    declared = frozenset(names)
    setattr(route, _CACHE_ATTR, declared)  # routes are built once per app
    return declared


def _needs_writer(route: APIRoute) -> bool:
    stack = [route.dependant]
    while stack:
        dependant = stack.pop()
        if dependant.call is require_writer:
            return True
        stack.extend(dependant.dependencies)
    return False


async def reject_unknown_query(request: Request) -> None:
    """422 naming every query parameter the route does not take."""
    if not request.url.query:
        return
    route = request.scope.get("route")
    if not isinstance(route, APIRoute):
        return
    allowed = _declared(route)
    unknown = sorted({k for k in request.query_params if k not in allowed})
    if not unknown:
        return
    if _needs_writer(route):
        # a write without a valid key is a 401 first, whatever its query says
        state = request.app.state.service
        await require_writer(request, state.settings, None)
    known = ", ".join(sorted(allowed)) or "none"
    fields = [
        field_error(
            ["query", name], f"unknown query parameter (this path takes: {known})"
        )
        for name in unknown
    ]
    names = ", ".join(repr(n) for n in unknown)
    raise UnprocessableInput(
        f"Unknown query parameter{'s' if len(unknown) > 1 else ''} {names} for "
        f"{request.method} {route.path}; it takes: {known}.",
        fields,
    )


STRICT_QUERY = Depends(reject_unknown_query)
"""The dependency to install on the application."""
