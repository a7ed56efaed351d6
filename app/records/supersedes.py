"""Whether a correction may supersede (and so void) the sample it names.

A correction voids the sample it names in ``supersedes``; that is a void by
another door, so it obeys the void rules (``POST /oil-samples/{id}/void``):

- the key that posted the named sample, or a key with a role that may void any
  sample (``shop``, ``admin``), or an open service;
- the same valve (a valve's sample), or the same aircraft system (an aircraft
  system's sample): a correction is of the same record's owner;
- never itself (a sample that supersedes itself would be stored voided).
"""

from __future__ import annotations

from typing import Any

from app.core.errors import Forbidden, UnprocessableInput, field_error

VOIDING_ROLE = "shop"
"""The role that may void (and so supersede) any key's sample ('admin' too)."""


def _owner(row: Any) -> tuple[str, ...]:
    valve_id = getattr(row, "valve_id", None)
    if valve_id is not None:
        return ("valve", valve_id)
    return ("aircraft", row.registration, row.system)


def _label(owner: tuple[str, ...]) -> str:
    if owner[0] == "valve":
        return f"valve {owner[1]!r}"
    return f"aircraft {owner[1]!r} system {owner[2]!r}"


def check_not_itself(sample_id: str, supersedes: str | None, loc: list[Any]) -> None:
    """422 when a sample names itself in ``supersedes``."""
    if supersedes is not None and supersedes == sample_id:
        raise UnprocessableInput(
            f"Sample {sample_id!r} names itself in supersedes; a correction names "
            "the wrong sample it replaces. Nothing was stored.",
            [field_error(loc, "a sample cannot supersede itself")],
        )


def check_supersedes(old: Any, new: Any, who: Any) -> None:
    """Raise unless ``new`` may supersede (void) ``old``.

    Parameters
    ----------
    old : OilSample or AircraftOilSample
        The sample named in ``supersedes``.
    new : OilSample or AircraftOilSample
        The correction (already in the transaction).
    who : Who or None
        The key that posts the correction (None: the service runs open).

    Raises
    ------
    UnprocessableInput
        The correction names itself.
    Forbidden
        The key may not void the named sample (403).
    UnprocessableInput
        The named sample belongs to another valve or aircraft system (422).
    """
    check_not_itself(new.sample_id, old.sample_id, ["supersedes"])
    if who is not None and not who.allows(VOIDING_ROLE) and old.created_by != who.name:
        raise Forbidden(
            f"Key {who.name!r} may supersede only the samples it posted; sample "
            f"{old.sample_id!r} was posted by another key, and voiding it needs "
            f"the '{VOIDING_ROLE}' role (or 'admin'). Nothing was stored.",
            [field_error(["supersedes"], "another key's sample")],
        )
    if _owner(old) != _owner(new):
        raise UnprocessableInput(
            f"Sample {new.sample_id!r} ({_label(_owner(new))}) supersedes "
            f"{old.sample_id!r}, a sample of {_label(_owner(old))}; a correction "
            "replaces a sample of the same valve or aircraft system. Nothing was "
            "stored.",
            [field_error(["supersedes"], "a sample of another valve or system")],
        )
