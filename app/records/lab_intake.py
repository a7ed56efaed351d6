"""Lab CSV files as labs write them (``text/csv`` to ``POST /oil-samples/batch``).

What is read (docs/service.md, "Lab files"):

- the delimiter is sniffed from the header line: ``,`` ``;`` or a tab; with ``;``
  or a tab, a decimal comma in a number (``1234,5``) is read as a decimal point;
- a UTF-8 byte-order mark is dropped;
- column names are matched without regard to case, spaces, ``-`` and ``_``;
  built-in aliases of common lab exports (:data:`BUILTIN_ALIASES`) and the
  configured ones (``VALVE_LIFE_LAB_COLUMN_ALIASES``, a JSON object
  ``{"lab column": "field"}``) map them to the API's fields;
- every other column is kept with the sample as lab metadata (returned with it,
  never used by the model); the answer lists these columns, so a mistyped counts
  column is seen at once;
- standards with or without spaces and the ``SAE`` prefix (``ISO 4406``,
  ``NAS 1638``, ``SAE AS4059``); ISO 4406 with three numbers or two (``16/13``
  is ``-/16/13``); AS4059 classes per size (``7A/8B/7C/6D``: the sample's class is
  the highest, ``8B``, the text as reported is kept in the metadata);
- dates without a zone are in ``VALVE_LIFE_LAB_TIMEZONE`` (default UTC), echoed in
  the answer; ``05.02.2026`` or ``05/02/2026`` only with
  ``VALVE_LIFE_LAB_DATE_ORDER`` = ``day-first`` (or ``month-first``), never guessed.

Every error keeps ``loc[0]`` as the item index (the data row, from 0) and adds the
CSV ``line`` (the header is line 1), the ``sample_id`` and the ``column``. A file is
still stored all or nothing.
"""

from __future__ import annotations

import io
import math
import re
import unicodedata
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import date, datetime, time
from typing import IO, Any, Literal
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

from pydantic import ValidationError

from app.core.errors import (
    AppError,
    UnprocessableInput,
    field_error,
    validation_detail,
)
from app.records.batch_stream import CsvRows
from app.records.sample_classes import Prepared
from app.records.samples import prepare_item
from app.schemas.oil_sample import OilSampleBatchItem
from engine import contamination
from engine.exceptions import InputRangeError

DateOrder = Literal["iso", "day-first", "month-first"]
COUNT_FIELD = "particle_counts_per_100ml"
COUNT_PREFIX = COUNT_FIELD + "."
FIELDS = tuple(f for f in OilSampleBatchItem.model_fields if f != COUNT_FIELD)
"""The API fields a column can carry (besides the counts)."""
REQUIRED = ("valve_id", "sample_id", "sampled_at", "flight_cycles")

BUILTIN_ALIASES: Mapping[str, str] = {
    "valve": "valve_id",
    "valve serial": "valve_id",
    "valve sn": "valve_id",
    "valve s/n": "valve_id",
    "serial number": "valve_id",
    "component serial": "valve_id",
    "sample": "sample_id",
    "sample no": "sample_id",
    "sample number": "sample_id",
    "lab sample id": "sample_id",
    "lab id": "sample_id",
    "sample date": "sampled_at",
    "date sampled": "sampled_at",
    "sampling date": "sampled_at",
    "date": "sampled_at",
    "cycles": "flight_cycles",
    "fc": "flight_cycles",
    "flight cycle count": "flight_cycles",
    "csn": "flight_cycles",
    "standard": "contamination_standard",
    "cleanliness standard": "contamination_standard",
    "class": "contamination_class",
    "cleanliness class": "contamination_class",
    "cleanliness code": "contamination_class",
    "iso code": "contamination_class",
    "nas class": "contamination_class",
    "5-15 um": COUNT_PREFIX + "5-15",
    "15-25 um": COUNT_PREFIX + "15-25",
    "25-50 um": COUNT_PREFIX + "25-50",
    "50-100 um": COUNT_PREFIX + "50-100",
    ">100 um": COUNT_PREFIX + ">100",
    "5-15 µm": COUNT_PREFIX + "5-15",
    "15-25 µm": COUNT_PREFIX + "15-25",
    "25-50 µm": COUNT_PREFIX + "25-50",
    "50-100 µm": COUNT_PREFIX + "50-100",
    ">100 µm": COUNT_PREFIX + ">100",
}
"""Column names of common lab exports and the field each carries."""

REPORTED_CLASS_KEY = "contamination_class as reported"
"""Metadata key of an AS4059 per-size class as the lab wrote it."""


def column_key(name: str) -> str:
    """How column names are compared: case, spaces, ``-`` and ``_`` ignored, and
    look-alike characters made one (NFKC: the micro sign ``µ`` is the Greek
    ``μ``)."""
    text = unicodedata.normalize("NFKC", name.strip().lstrip("\ufeff"))
    return re.sub(r"[\s_\-]+", "", text).lower()


@dataclass(frozen=True, slots=True)
class LabSettings:
    """How lab files are read (from the service settings)."""

    timezone: str = "UTC"
    date_order: DateOrder = "iso"
    aliases: Mapping[str, str] = field(default_factory=dict)

    def zone(self) -> ZoneInfo:
        """The zone of dates without one."""
        try:
            return ZoneInfo(self.timezone)
        except (ZoneInfoNotFoundError, ValueError):
            raise UnprocessableInput(
                f"VALVE_LIFE_LAB_TIMEZONE={self.timezone!r} is not an IANA time zone "
                "(e.g. UTC, Europe/Berlin); fix the service setting.",
                [field_error(["settings", "lab_timezone"], "unknown time zone")],
            ) from None


def check_zone(timezone: str) -> None:
    """422 quoting a request's ``timezone`` unless it is an IANA zone."""
    try:
        ZoneInfo(timezone)
    except (ZoneInfoNotFoundError, ValueError):
        msg = f"{timezone!r} is not an IANA time zone (e.g. UTC, Europe/Berlin)"
        raise UnprocessableInput(
            f"timezone: {msg}.", [field_error(["query", "timezone"], msg)]
        ) from None


@dataclass(slots=True)
class LabRow:
    """One data row: its record for the schema and its lab metadata."""

    index: int
    line: int
    record: dict[str, Any]
    metadata: dict[str, str]


@dataclass(slots=True)
class LabFile:
    """A parsed lab file."""

    rows: list[LabRow]
    columns: dict[str, str]
    """API field (or ``particle_counts_per_100ml.<bin>``) -> the file's header."""
    metadata_columns: list[str]
    delimiter: str
    timezone: str
    date_order: DateOrder
    items: list[Prepared] = field(default_factory=list)

    def answer(self) -> dict[str, Any]:
        """What the batch answer adds for a CSV file."""
        return {
            "metadata_columns": self.metadata_columns,
            "lab_timezone": self.timezone,
            "date_order": self.date_order,
            "delimiter": {",": ",", ";": ";", "\t": "tab"}[self.delimiter],
        }

    def enrich(self, fields: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
        """Add the CSV ``line``, ``sample_id`` and ``column`` to item errors."""
        out = []
        for f in fields:
            loc = f.get("loc") or []
            if loc and isinstance(loc[0], int) and 0 <= loc[0] < len(self.rows):
                row = self.rows[loc[0]]
                name = ".".join(str(p) for p in loc[1:3]) if len(loc) > 2 else None
                key = loc[1] if len(loc) > 1 else None
                column = self.columns.get(name or "") or self.columns.get(str(key))
                if key == COUNT_FIELD and column is None:
                    column = COUNT_PREFIX + "<bin>"
                f = {
                    **f,
                    "line": row.line,
                    "sample_id": row.record.get("sample_id"),
                    "column": column,
                }
            out.append(f)
        return out

    def enrich_error(self, exc: AppError) -> AppError:
        """The same error with its item fields enriched."""
        exc.fields = self.enrich(exc.fields)
        return exc


_DECIMAL_COMMA = re.compile(r"^[+-]?[0-9]+,[0-9]+$")
_NUMBER_RE = re.compile(r"^[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?$")
_INT_RE = re.compile(r"^[0-9]+$")
_ZONED = re.compile(r"(Z|z|[+-]\d{2}:?\d{2})$")
_ISO_DATE = re.compile(
    r"^(\d{4})-(\d{2})-(\d{2})(?:[T ](\d{2}):(\d{2})(?::(\d{2})(?:\.(\d{1,6}))?)?)?$"
)
_LOCAL_DATE = re.compile(
    r"^(\d{1,2})([./])(\d{1,2})\2(\d{4})(?:[ T](\d{1,2}):(\d{2})(?::(\d{2}))?)?$"
)


def _number(cell: str, decimal_comma: bool) -> Any:
    if decimal_comma and _DECIMAL_COMMA.match(cell):
        cell = cell.replace(",", ".")
    if not _NUMBER_RE.match(cell):
        return cell  # left as text: the schema reports it
    value = float(cell)
    return value if math.isfinite(value) else cell


def _bad_cell(msg: str) -> ValueError:
    return ValueError(msg)


def read_date(cell: str, settings: LabSettings, zone: ZoneInfo) -> str:
    """A CSV date cell as a zoned ISO 8601 string (``ValueError`` when unreadable)."""
    text = cell.strip()
    if _ZONED.search(text) and "T" in text.upper():
        return text  # zoned ISO 8601: the schema checks it
    m = _ISO_DATE.match(text)
    if m:
        y, mo, d = int(m[1]), int(m[2]), int(m[3])
    else:
        m = _LOCAL_DATE.match(text)
        if m is None:
            raise _bad_cell(
                f"{cell!r} is not a date: write 2026-02-05T10:00:00Z, 2026-02-05 "
                "10:00:00 or 2026-02-05 (read in VALVE_LIFE_LAB_TIMEZONE), or "
                "05.02.2026 with VALVE_LIFE_LAB_DATE_ORDER=day-first"
            )
        a, b, y = int(m[1]), int(m[3]), int(m[4])
        order = settings.date_order
        if order == "iso":
            # a day above 12 decides it; otherwise the service does not guess
            if a > 12 >= b:
                order = "day-first"
            elif b > 12 >= a:
                order = "month-first"
            else:
                raise _bad_cell(
                    f"{cell!r} could be day-first or month-first; the service does "
                    "not guess: send ?date_order=day-first (05.02.2026 is 5 "
                    "February) or month-first with the file, set "
                    "VALVE_LIFE_LAB_DATE_ORDER=day-first (or month-first), or "
                    "write 2026-02-05"
                )
        d, mo = (a, b) if order == "day-first" else (b, a)
        hh, mm, ss = m[5], m[6], m[7]
        try:
            at = datetime.combine(
                date(y, mo, d), time(int(hh or 0), int(mm or 0), int(ss or 0))
            )
        except ValueError as exc:
            raise _bad_cell(f"{cell!r} is not a date ({exc})") from None
        return at.replace(tzinfo=zone).isoformat()
    try:
        at = datetime.combine(
            date(y, mo, d),
            time(
                int(m[4] or 0),
                int(m[5] or 0),
                int(m[6] or 0),
                int((m[7] or "0").ljust(6, "0")),
            ),
        )
    except ValueError as exc:
        raise _bad_cell(f"{cell!r} is not a date ({exc})") from None
    return at.replace(tzinfo=zone).isoformat()


def read_standard(cell: str) -> str:
    """The canonical standard of a cell (``ValueError`` when unknown)."""
    try:
        return contamination.normalize_standard(cell)
    except InputRangeError as exc:
        raise _bad_cell(
            f"{cell!r} is not a standard: expected {exc.allowed} (spaces and the "
            "SAE prefix are fine)"
        ) from None


_AS_PER_SIZE = re.compile(r"^\s*(\d{1,3})\s*([A-F])\s*(/\s*\d{1,3}\s*[A-F]\s*)+$")


_CLASS_WORDS = re.compile(
    r"^(?:(?:sae\s*)?(?:nas\s*(?:1638)?|as\s*4059\s*(?:rev\s*)?[a-f]?|gjb\s*420b?|"
    r"iso\s*4406(?:\s*:\s*(?:19|20)\d\d)?)\s*)?(?:class|cl\.|klasse)?\s*(?=\S)",
    re.IGNORECASE,
)
"""A standard's name and the word "class" before a class (``NAS 7``, ``NAS1638
class 7``, ``Class 7``), dropped."""


def read_class(standard: str | None, cell: str) -> tuple[str, str | None]:
    """The class text to validate, and the text as reported if it was rewritten
    (a standard's name or "class" before it dropped, ``07`` read as ``7``)."""
    text = _CLASS_WORDS.sub("", cell.strip(), count=1)
    if text.isascii() and text.isdigit() and text.strip("0") and text[0] == "0":
        text = text.lstrip("0")
    if standard == "ISO4406" and re.fullmatch(r"\d{1,2}\s*/\s*\d{1,2}", text):
        return "-/" + re.sub(r"\s", "", text), None
    if standard == "AS4059" and _AS_PER_SIZE.match(text):
        parts = [re.sub(r"\s", "", p) for p in text.split("/")]
        order = {"000": -2, "00": -1}

        def rank(p: str) -> int:
            number = p[:-1]
            return order.get(number, int(number) if number.isdigit() else 99)

        worst = max(parts, key=lambda p: (rank(p), p[-1]))
        return worst, text
    return text, None


def _quoted(error: Mapping[str, Any], unrecognised: Sequence[str]) -> str:
    """A schema error on a CSV row, quoting the offending cell; when neither a
    class nor counts were found, naming the columns that were not recognised."""
    msg = str(error["msg"])
    if error.get("loc") and isinstance(error.get("input"), str):
        msg += f" (got {error['input']!r})"
    if "contamination_class" in msg and COUNT_FIELD in msg:
        msg += (
            f"; columns not recognised (kept as metadata): {list(unrecognised)}"
            if unrecognised
            else "; every column was recognised"
        )
    return msg


def parse_lab_csv(
    body: bytes | IO[bytes], settings: LabSettings, max_samples: int
) -> LabFile:
    """Parse and validate a lab CSV file (422 listing every bad cell), read as a
    stream: the header is checked before any row is read, and row
    ``max_samples + 1`` is a 413 at once (:class:`batch_stream.CsvRows`)."""
    zone = settings.zone()
    stream = io.BytesIO(body) if isinstance(body, bytes | bytearray) else body
    rows = CsvRows(stream, max_samples)
    header, delimiter = rows.header, rows.delimiter
    decimal_comma = delimiter in (";", "\t")
    columns, metadata_columns = _map_header(header, settings)
    target = dict(enumerate(_targets(header, columns)))
    out = LabFile(
        rows=[],
        columns={v: header[k] for k, v in target.items() if v is not None},
        metadata_columns=metadata_columns,
        delimiter=delimiter,
        timezone=settings.timezone,
        date_order=settings.date_order,
    )
    errors: list[dict[str, Any]] = []
    for index, (line, cells) in enumerate(rows):
        row = LabRow(index, line, {}, {})
        out.rows.append(row)
        if len(cells) != len(header):
            errors.append(
                field_error(
                    [index], f"has {len(cells)} cells, the header has {len(header)}"
                )
            )
            continue
        counts: dict[str, Any] = {}
        bad: list[dict[str, Any]] = []
        standard_cell = None
        for i, cell in enumerate(cells):
            name = target[i]
            if name == "contamination_standard" and cell.strip():
                standard_cell = cell
        standard = None
        if standard_cell is not None:
            try:
                standard = read_standard(standard_cell)
            except ValueError as exc:
                bad.append(field_error([index, "contamination_standard"], str(exc)))
        for i, cell in enumerate(cells):
            name = target[i]
            if name is None:
                if cell != "":
                    row.metadata[header[i]] = cell
                continue
            if cell.strip() == "":
                continue
            try:
                if name.startswith(COUNT_PREFIX):
                    counts[name[len(COUNT_PREFIX) :]] = _number(
                        cell.strip(), decimal_comma
                    )
                elif name in ("flight_cycles", "aircraft_flight_cycles"):
                    c = cell.strip()
                    row.record[name] = int(c) if _INT_RE.match(c) else c
                elif name == "sampled_at":
                    row.record[name] = read_date(cell, settings, zone)
                elif name == "contamination_standard":
                    if standard is not None:
                        row.record[name] = standard
                elif name == "contamination_class":
                    text_class, reported = read_class(standard, cell)
                    row.record[name] = text_class
                    if reported is not None:
                        row.metadata[REPORTED_CLASS_KEY] = reported
                else:
                    row.record[name] = cell
            except ValueError as exc:
                bad.append(field_error([index, name], str(exc)))
        if counts:
            row.record[COUNT_FIELD] = counts
        if bad:
            errors.extend(bad)
            continue
        try:
            item = OilSampleBatchItem.model_validate(row.record)
        except ValidationError as exc:
            errors.extend(
                field_error([index, *e["loc"]], _quoted(e, metadata_columns))
                for e in exc.errors()
            )
            continue
        try:
            prepared = prepare_item(item, index)
        except UnprocessableInput as exc:
            errors.extend(exc.fields)
            continue
        prepared.lab_metadata = row.metadata or None
        out.items.append(prepared)
    if not out.rows:
        raise UnprocessableInput(
            "The CSV body has no samples.", [field_error(["body"], "no rows")]
        )
    if errors:
        fields = out.enrich(errors)
        raise UnprocessableInput(_detail(fields), fields)
    return out


def _detail(fields: Sequence[dict[str, Any]]) -> str:
    parts = []
    for f in fields[:5]:
        where = f"line {f['line']}" if "line" in f else "body"
        if f.get("sample_id"):
            where += f" (sample {f['sample_id']!r})"
        if f.get("column"):
            where += f", column {f['column']!r}"
        parts.append(f"{where}: {f['msg']}")
    if not parts:
        return validation_detail(fields)
    more = f" (and {len(fields) - 5} more)" if len(fields) > 5 else ""
    n = len(fields)
    return (
        f"{n} invalid input{'s' if n != 1 else ''} in the lab file: "
        + "; ".join(parts)
        + more
        + ". Nothing was stored."
    )


def _alias_table(settings: LabSettings) -> dict[str, str]:
    table: dict[str, str] = {}
    for f in FIELDS:
        table[column_key(f)] = f
    for alias, target in {**BUILTIN_ALIASES, **dict(settings.aliases)}.items():
        table[column_key(alias)] = target
    return table


def _field_of(name: str, table: Mapping[str, str]) -> str | None:
    stripped = name.strip().lstrip("\ufeff")
    if stripped.startswith(COUNT_PREFIX) and len(stripped) > len(COUNT_PREFIX):
        return stripped
    return table.get(column_key(stripped))


def _targets(header: Sequence[str], columns: Mapping[int, str]) -> list[str | None]:
    return [columns.get(i) for i in range(len(header))]


def _map_header(
    header: Sequence[str], settings: LabSettings
) -> tuple[dict[int, str], list[str]]:
    table = _alias_table(settings)
    columns: dict[int, str] = {}
    metadata: list[str] = []
    seen: dict[str, int] = {}
    problems: list[str] = []
    for i, name in enumerate(header):
        target = _field_of(name, table)
        if target is None:
            if name.strip() == "":
                problems.append(f"column {i + 1} has no name")
            elif name in metadata:
                problems.append(f"column {name!r} is repeated")
            else:
                metadata.append(name)
            continue
        if target in seen:
            problems.append(
                f"columns {header[seen[target]]!r} and {name!r} both give {target}"
            )
            continue
        seen[target] = i
        columns[i] = target
    required = REQUIRED
    if "aircraft_registration" in seen:  # valve and aircraft rows may mix
        required = ("sample_id", "sampled_at")
    missing = [f for f in required if f not in seen]
    if "contamination_standard" not in seen:
        missing.append("contamination_standard")
    if missing:
        problems.append(
            f"missing columns {missing} (columns kept as lab metadata: {metadata})"
        )
    if problems:
        msg = "; ".join(problems)
        raise UnprocessableInput(
            f"CSV header: {msg}. Columns are matched without regard to case, spaces, "
            "'-' and '_', through the built-in and configured aliases "
            "(VALVE_LIFE_LAB_COLUMN_ALIASES); see docs/service.md, 'Lab files'.",
            [field_error(["header"], msg) | {"line": 1}],
        )
    return columns, metadata
