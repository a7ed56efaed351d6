"""Shared field types: strict where a lax coercion would be a bug.

Counts and flight cycles are strict integers (``true``, ``12.5`` and ``"12"`` are
422s; ``12.0`` is the JSON integer 12, as JSON Schema says); numbers are strict
floats (integers accepted, booleans and strings not) and finite; timestamps are
ISO 8601 strings with a time zone (a bare number, or digits in a string such as
``"20260110"``, is not a timestamp); identifiers are normalised
(:mod:`app.core.identifiers`) and text is valid Unicode without control characters.
"""

import re
from datetime import UTC, datetime
from typing import Annotated, Any

from pydantic import AfterValidator, AwareDatetime, BeforeValidator, Field

from app.core.identifiers import normalise_identifier

ID_PATTERN = r"^[^/\x00-\x1f\x7f]+$"


def _valid_unicode(value: str) -> str:
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        raise ValueError("must be valid Unicode (no lone surrogates)") from None
    if "\x00" in value:
        raise ValueError("must not contain NUL characters")
    return value


def _identifier(value: Any) -> Any:
    if not isinstance(value, str):
        return value  # strict str reports it
    _valid_unicode(value)
    return normalise_identifier(value)


ISO_DATETIME = re.compile(
    r"^\d{4}-\d{2}-\d{2}[Tt ]\d{2}:\d{2}(:\d{2}(\.\d{1,9})?)?([Zz]|[+-]\d{2}:?\d{2})$"
)
"""ISO 8601 (RFC 3339) date and time with an offset: the only timestamp text."""


def _timestamp_string(value: Any) -> Any:
    if isinstance(value, datetime):
        return value
    if not isinstance(value, str) or not ISO_DATETIME.match(value.strip()):
        raise ValueError(
            "must be an ISO 8601 date-time string with a time zone, e.g. "
            "2026-01-10T09:00:00Z (a bare number or '20260110' is not a timestamp)"
        )
    return value


Identifier = Annotated[
    str,
    BeforeValidator(_identifier),
    Field(strict=True, min_length=1, max_length=128, pattern=ID_PATTERN),
]
"""An id chosen by the client, normalised (NFKC): 1-128 characters, no '/', no
control, zero-width or direction characters, no leading or trailing space, not
'.' or '..' (:func:`app.core.identifiers.normalise_identifier`)."""

ShortText = Annotated[
    str, Field(strict=True, max_length=128), AfterValidator(_valid_unicode)
]
LongText = Annotated[
    str, Field(strict=True, max_length=2000), AfterValidator(_valid_unicode)
]


def _whole_number(value: Any) -> Any:
    # JSON (RFC 8259) and JSON Schema (draft 6 on) do not tell 12 from 12.0: both
    # are the integer 12, so the schema's "integer" admits 12.0 and so must we.
    # 12.5, booleans, strings and non-finite numbers stay, for strict to reject.
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


WholeNumber = BeforeValidator(_whole_number)
"""Put after a strict int's Field: accepts a JSON number without a fraction (12.0)."""

FlightCycles = Annotated[int, Field(strict=True, ge=0, le=1_000_000_000), WholeNumber]
"""A flight-cycle count: a JSON integer (12 or 12.0, not 12.5), 0 to 1e9."""


def _utc_representable(value: datetime) -> datetime:
    # 9999-12-31T23:00:00-05:00 is a valid ISO 8601 time whose UTC value is in
    # year 10000: converting it for storage raised OverflowError (a 500).
    try:
        value.astimezone(UTC)
    except OverflowError:
        raise ValueError("must lie within the years 1 to 9999 in UTC") from None
    return value


Timestamp = Annotated[
    AwareDatetime,
    BeforeValidator(_timestamp_string),
    AfterValidator(_utc_representable),
]
"""ISO 8601 date-time with a time zone."""


def strict_float(**constraints: Any) -> Any:
    """A finite, strict float field type with the given bounds."""
    return Annotated[float, Field(strict=True, allow_inf_nan=False, **constraints)]


class Units:
    """Unit strings used in descriptions."""

    UM = "[µm]"
    MA = "[mA]"
    MPA = "[MPa]"
    S = "[s]"
    MS = "[ms]"
    PCT = "[%]"
    RATE = "[kg m⁻² s⁻¹]"
    CYCLES = "[flight cycles]"
