"""Batch bodies read as streams: the header first, then row by row up to a limit.

A batch body (a lab CSV file, a JSON ``{"samples": [...]}``) may be 16 MiB. Read
whole, it becomes a 16 MiB string and then a list of millions of rows before a
bad header or a row count over the limit is noticed. Here

- a CSV body is decoded as it is read (UTF-8, a byte-order mark dropped); its
  header row comes first, and the caller checks it before any data row is read;
  data rows come one at a time, blank rows skipped, and the row after the limit
  is a 413 at once (:class:`CsvRows`);
- a JSON body must be one object holding one list under its key; the opening is
  checked first, then each item is cut out of the stream as its own JSON text
  and handed over, and the item after the limit is a 413 at once
  (:func:`json_items`).

Memory: one read block, one row or item, and what the caller keeps per row.
"""

from __future__ import annotations

import codecs
import csv
import io
import json
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import IO, Any, TypeVar

from pydantic import ValidationError

from app.core.errors import (
    PayloadTooLarge,
    UnprocessableInput,
    field_error,
    validation_detail,
    validation_fields,
)

READ_BYTES = 64 * 1024
"""Bytes read from the body at a time."""
MAX_LINE_CHARS = 1024 * 1024
"""Longest header line (a longer one is not a lab file's header)."""
MAX_ITEM_CHARS = 256 * 1024
"""Longest JSON item of a batch (one sample is well under a kilobyte)."""


def too_many(n_max: int, what: str) -> PayloadTooLarge:
    """The 413 of a batch with more than ``n_max`` rows or items."""
    return PayloadTooLarge(
        f"The batch has more than {n_max} {what}; at most {n_max} are accepted in "
        "one request. Split it."
    )


def _not_utf8() -> UnprocessableInput:
    return UnprocessableInput(
        "The CSV body is not UTF-8 (save the lab file as UTF-8).",
        [field_error(["body"], "not UTF-8")],
    )


def sniff_delimiter(header_line: str) -> str:
    """``,`` ``;`` or a tab: whichever the header line holds most of."""
    counts = {d: header_line.count(d) for d in (",", ";", "\t")}
    best = max(counts, key=lambda d: counts[d])
    return best if counts[best] > 0 else ","


@dataclass
class CsvRows:
    """A CSV body: its header row, then its data rows as they are read.

    Parameters
    ----------
    body : binary file
        The body, at its start.
    max_rows : int
        Most data rows; the next one is a :class:`PayloadTooLarge`.
    what : str
        What a row is, for the messages ("samples", "readings").
    lf_only : bool
        Rows end at a line feed (or CR LF) only: a bare carriage return outside
        quotes is then a malformed row (a 422 naming its line), not a row end.

    Attributes
    ----------
    header : list of str
        The first non-blank row.
    header_line : int
        Its line (from 1).
    delimiter : str
        The sniffed delimiter.
    """

    body: IO[bytes]
    max_rows: int
    what: str = "samples"
    lf_only: bool = False
    header: list[str] = field(init=False)
    header_line: int = field(init=False)
    delimiter: str = field(init=False)

    def __post_init__(self) -> None:
        text = io.TextIOWrapper(
            _Utf8SigReader(self.body),
            encoding="utf-8",
            newline="\n" if self.lf_only else "",
            errors="strict",
        )
        try:
            first = text.readline(MAX_LINE_CHARS)
        except UnicodeDecodeError:
            raise _not_utf8() from None
        if len(first) >= MAX_LINE_CHARS and not first.endswith(("\n", "\r")):
            raise UnprocessableInput(
                f"The CSV header line is longer than {MAX_LINE_CHARS} characters; "
                "the first line must name the columns.",
                [field_error(["header"], "header line too long") | {"line": 1}],
            )
        self.delimiter = sniff_delimiter(first)
        self._text = text
        self._reader = csv.reader(
            _chain(first, text), delimiter=self.delimiter, strict=True
        )
        self._line = 1
        header = self._next()
        if header is None:
            raise UnprocessableInput(
                "The CSV body has no header row.", [field_error(["body"], "empty")]
            )
        self.header_line, self.header = header

    def _next(self) -> tuple[int, list[str]] | None:
        """The next non-blank row and its line, or None at the end."""
        while True:
            try:
                cells = next(self._reader)
            except StopIteration:
                return None
            except UnicodeDecodeError:
                raise _not_utf8() from None
            except csv.Error as exc:
                raise UnprocessableInput(
                    f"The CSV body is malformed near line {self._reader.line_num}: "
                    f"{exc}.",
                    [field_error(["body"], str(exc)) | {"line": self._reader.line_num}],
                ) from None
            line = self._line
            self._line = self._reader.line_num + 1
            if cells and any(c.strip() != "" for c in cells):
                return line, cells

    def __iter__(self) -> Iterator[tuple[int, list[str]]]:
        """``(line, cells)`` of each data row; a 413 at row ``max_rows + 1``."""
        n = 0
        while True:
            row = self._next()
            if row is None:
                return
            n += 1
            if n > self.max_rows:
                raise too_many(self.max_rows, self.what)
            yield row


def _chain(first: str, rest: IO[str]) -> Iterator[str]:
    if first:
        yield first
    while True:
        line = rest.readline(MAX_LINE_CHARS)
        if not line:
            return
        yield line


class _Utf8SigReader(io.RawIOBase):
    """The body with a leading UTF-8 byte-order mark dropped."""

    def __init__(self, body: IO[bytes]) -> None:
        self._body = body
        self._started = False

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: memoryview) -> int:  # type: ignore[override]
        data = self._body.read(len(buffer))
        if not self._started:
            self._started = True
            while len(data) < 3 and data:
                more = self._body.read(3 - len(data))
                if not more:
                    break
                data += more
            if data.startswith(codecs.BOM_UTF8):
                data = data[3:]
                if not data:
                    data = self._body.read(len(buffer))
        buffer[: len(data)] = data
        return len(data)


_WHITESPACE = " \t\n\r"


def _json_error(msg: str, loc: list[str | int]) -> UnprocessableInput:
    return UnprocessableInput(
        f"The JSON body is not a batch: {msg}.", [field_error(loc, msg)]
    )


class _JsonCursor:
    """A window on the decoded body: what is not yet consumed, refilled on demand."""

    def __init__(self, body: IO[bytes]) -> None:
        self._decoder = codecs.getincrementaldecoder("utf-8")("strict")
        self._body = body
        self.buf = ""
        self.pos = 0
        self.eof = False

    def more(self) -> bool:
        """Read one more block; False at the end of the body."""
        if self.eof:
            return False
        chunk = self._body.read(READ_BYTES)
        try:
            text = self._decoder.decode(chunk, final=not chunk)
        except UnicodeDecodeError:
            raise _json_error("the body is not UTF-8", ["body"]) from None
        if not chunk:
            self.eof = True
        if self.pos > READ_BYTES:
            self.buf = self.buf[self.pos :]
            self.pos = 0
        self.buf += text
        return True

    def peek(self) -> str:
        """The next character after white space ('' at the end)."""
        while True:
            while self.pos < len(self.buf) and self.buf[self.pos] in _WHITESPACE:
                self.pos += 1
            if self.pos < len(self.buf):
                return self.buf[self.pos]
            if not self.more():
                return ""

    def expect(self, char: str, what: str, loc: list[str | int]) -> None:
        found = self.peek()
        if found != char:
            shown = repr(found) if found else "the end of the body"
            raise _json_error(f"expected {what}, found {shown}", loc)
        self.pos += 1

    def value(self, loc: list[str | int]) -> tuple[object, str]:
        """The next JSON value and its text."""
        self.peek()
        decoder = json.JSONDecoder()
        while True:
            try:
                value, end = decoder.raw_decode(self.buf, self.pos)
            except json.JSONDecodeError as exc:
                incomplete = exc.pos >= len(self.buf) - 1 or not self.eof
                if incomplete and len(self.buf) - self.pos <= MAX_ITEM_CHARS:
                    if self.more():
                        continue
                if len(self.buf) - self.pos > MAX_ITEM_CHARS:
                    raise _json_error(
                        f"an item is longer than {MAX_ITEM_CHARS} characters", loc
                    ) from None
                raise _json_error(f"invalid JSON ({exc.msg})", loc) from None
            if end >= len(self.buf) and not self.eof:
                # a number may go on in the next block
                if self.more():
                    continue
            text = self.buf[self.pos : end]
            self.pos = end
            return value, text


def json_items(
    body: IO[bytes], key: str, max_items: int, what: str = "samples"
) -> Iterator[tuple[int, str]]:
    """The items of a JSON ``{key: [item, ...]}`` body, as ``(index, JSON text)``.

    The opening (an object whose one member is ``key``, a list) is checked
    before any item is read; item ``max_items + 1`` is a :class:`PayloadTooLarge`
    at once. The caller validates each item's text with its schema.

    Parameters
    ----------
    body : binary file
        The body, at its start.
    key : str
        The member holding the list (``"samples"``).
    max_items : int
        Most items.
    what : str
        What an item is, for the messages.
    """
    cur = _JsonCursor(body)
    cur.expect("{", "a JSON object", ["body"])
    name, _ = cur.value(["body"])
    if name != key:
        raise _json_error(
            f"the object must hold {key!r} (a list) and no other member, found "
            f"{name!r}",
            [name] if isinstance(name, str) else ["body"],
        )
    cur.expect(":", "':'", ["body", key])
    cur.expect("[", f"a list of {what}", ["body", key])
    index = 0
    if cur.peek() == "]":
        cur.pos += 1
    else:
        while True:
            if index >= max_items:
                raise too_many(max_items, what)
            _, text = cur.value(["body", key, index])
            yield index, text
            index += 1
            following = cur.peek()
            cur.pos += 1
            if following == "]":
                break
            if following != ",":
                shown = repr(following) if following else "the end of the body"
                raise _json_error(
                    f"expected ',' or ']' after item {index - 1}, found {shown}",
                    ["body", key],
                )
    following = cur.peek()
    if following == ",":
        cur.pos += 1
        extra, _ = cur.value(["body"])
        raise _json_error(
            f"the object holds a member besides {key!r}: {extra!r}",
            [extra] if isinstance(extra, str) else ["body"],
        )
    cur.expect("}", "'}'", ["body"])
    if cur.peek() != "":
        raise _json_error("text after the JSON object", ["body"])


V = TypeVar("V")
P = TypeVar("P")


def validated_items(
    items: Iterable[tuple[int, Any]],
    key: str,
    validate: Callable[[Any], V],
    prepare: Callable[[V, int], P],
) -> list[P]:
    """Validate a batch's items one by one as they are read, all or nothing.

    Parameters
    ----------
    items : iterable of (int, object)
        ``(index, item)`` as the stream gives them (:func:`json_items`, or CSV
        rows as dicts).
    key : str
        The batch's list key (``samples``, ``measurements``, ``readings``): the
        errors' ``loc`` is ``body.<key>.<index>.<field>``.
    validate : callable
        One item's validation (a pydantic ``TypeAdapter`` method).
    prepare : callable
        ``prepare(valid_item, index)``: what the caller keeps of a valid item;
        not called once an error is seen (the batch is refused anyway).

    Returns
    -------
    list
        The prepared items, in order.

    Raises
    ------
    UnprocessableInput
        Naming every invalid item's fields (422), or an empty batch.
    """
    errors: list[dict[str, Any]] = []
    out: list[P] = []
    for index, item in items:
        try:
            valid = validate(item)
        except ValidationError as exc:
            errors.extend(
                {**e, "loc": ("body", key, index, *e["loc"])} for e in exc.errors()
            )
            continue
        if not errors:
            out.append(prepare(valid, index))
    if errors:
        fields = validation_fields(errors)
        raise UnprocessableInput(validation_detail(fields), fields) from None
    if not out:
        fields = [field_error(["body", key], "List should have at least 1 item")]
        raise UnprocessableInput(validation_detail(fields), fields)
    return out
