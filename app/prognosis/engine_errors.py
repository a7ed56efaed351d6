"""Turn engine errors into API errors that name the API field and its unit."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager

from app.core.errors import UnprocessableInput, field_error
from engine.exceptions import InputRangeError


@contextmanager
def api_fields(
    names: Mapping[str, str], loc_prefix: Sequence[str | int] = ()
) -> Iterator[None]:
    """Re-raise :class:`InputRangeError` as a 422 naming the API field.

    Parameters
    ----------
    names : mapping
        Engine argument name to API field name (``{"clearance": "clearance_um"}``).
    loc_prefix : sequence, optional
        Prefix of the ``loc`` of the field error (a batch item's index).
    """
    try:
        yield
    except InputRangeError as exc:
        raise unprocessable(exc, names, loc_prefix) from exc


def unprocessable(
    exc: InputRangeError,
    names: Mapping[str, str],
    loc_prefix: Sequence[str | int] = (),
) -> UnprocessableInput:
    """The 422 for an engine range error."""
    base = exc.name.split("[", 1)[0]
    field = names.get(exc.name) or names.get(base) or exc.name
    msg = f"value {exc.value!r} is not allowed: the model expects {exc.allowed}"
    if exc.detail:
        msg += f" ({exc.detail})"
    if field != exc.name:
        msg += f" (model argument '{exc.name}', SI units)"
    detail = f"{field}: {msg}"
    return UnprocessableInput(detail, [field_error([*loc_prefix, field], msg)])
