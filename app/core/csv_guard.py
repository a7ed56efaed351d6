"""CSV cells a spreadsheet will not run as formulas (CSV injection).

A spreadsheet runs a cell as a formula when its text begins with ``=``, ``+``,
``-``, ``@`` (OWASP, "CSV Injection"), also after leading spaces, tabs or line
breaks, also in their full-width forms (``＝``), and in a spreadsheet set to split
on ``;`` (or a tab) every such piece is a cell of its own: ``x;=1+1`` holds the
formula ``=1+1``. :func:`guard_text` puts an apostrophe before each such piece,
which every spreadsheet shows as text and never runs.
"""

from __future__ import annotations

import re

FORMULA_LEADS = "=+-@\uff1d\uff0b\uff0d\uff20"
"""Characters that start a formula (ASCII and full-width)."""

_PIECE = re.compile(r"(^|[;\t\r\n])([\s]*)(?=[" + re.escape(FORMULA_LEADS) + r"])")


def needs_guard(text: str) -> bool:
    """Whether some piece of ``text`` would start a formula."""
    return _PIECE.search(text) is not None


def guard_text(text: str) -> str:
    """``text`` with an apostrophe before every piece that would start a formula.

    Examples
    --------
    >>> guard_text("=1+1"), guard_text(" =1+1"), guard_text("x;=1+1")
    ("'=1+1", "' =1+1", "x;'=1+1")
    """
    if text.startswith(("\t", "\r")):
        text = "'" + text
    return _PIECE.sub(lambda m: m.group(1) + "'" + m.group(2), text)
