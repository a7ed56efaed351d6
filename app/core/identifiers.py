"""Identifiers chosen by clients (valve ids, registrations, sample ids): one
spelling each.

Two ids that look the same must be the same id, or one of them must be refused:
``BV-0042`` written with full-width letters, with a trailing space, with a
zero-width space or a direction mark inside would otherwise be four more valves
that no maintenance engineer can tell apart on a screen. So an identifier is

- normalised to Unicode NFKC (full-width and compatibility forms become their
  plain letters: ``ＢＶ－００４２`` is ``BV-0042``);
- refused (a 422) when it then holds a control character (category ``Cc``), a
  format character (``Cf``: zero-width spaces and joiners, direction marks and
  overrides, the byte-order mark), a line or paragraph separator, leading or
  trailing white space, a ``/``, or is ``.`` or ``..`` (a path segment no URL
  reaches).
"""

from __future__ import annotations

import unicodedata

REFUSED_CATEGORIES = frozenset({"Cc", "Cf", "Zl", "Zp", "Cs", "Co", "Cn"})
"""Unicode general categories never allowed in an identifier."""


def identifier_problem(value: str) -> str | None:
    """Why the (already normalised) ``value`` is not an identifier, or None."""
    if value == "":
        return "must not be empty"
    if value != value.strip():
        return "must not begin or end with white space"
    if value in (".", ".."):
        return "must not be '.' or '..' (it would not survive a URL path)"
    if "/" in value:
        return "must not contain '/' (it would not survive a URL path)"
    for ch in value:
        category = unicodedata.category(ch)
        if category in REFUSED_CATEGORIES:
            name = unicodedata.name(ch, "unnamed")
            return (
                f"must not contain U+{ord(ch):04X} ({name}): control, zero-width "
                "and direction characters make ids that look alike"
            )
    return None


def normalise_identifier(value: str) -> str:
    """``value`` in NFKC, or ``ValueError`` saying what is wrong with it.

    Parameters
    ----------
    value : str
        The identifier as the client sent it.

    Returns
    -------
    str
        The one spelling stored and compared.
    """
    normal = unicodedata.normalize("NFKC", value)
    problem = identifier_problem(normal)
    if problem is not None:
        raise ValueError(problem)
    return normal


def is_canonical(value: str) -> bool:
    """Whether a stored ``value`` is already in the one spelling."""
    try:
        return normalise_identifier(value) == value
    except ValueError:
        return False
