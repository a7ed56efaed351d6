"""``valve-life db check``: stored identifiers that break the identifier rules.

Rows stored before the rules (:mod:`app.core.identifiers`) stay readable as they
are; this check lists each id that is not in its one spelling (not NFKC, or with
a control, zero-width or direction character, edge spaces, ``/``, ``.``/``..``)
and each group of ids that are one id in NFKC (look-alikes), with what to do.
"""

from __future__ import annotations

import unicodedata
from collections import defaultdict
from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.identifiers import identifier_problem
from app.models import (
    Aircraft,
    AircraftOilSample,
    FluidEvent,
    Measurement,
    OilSample,
    ShopVisit,
    Valve,
)

CHECKED = (
    ("valve", Valve.valve_id),
    ("aircraft", Aircraft.registration),
    ("oil sample", OilSample.sample_id),
    ("aircraft oil sample", AircraftOilSample.sample_id),
    ("measurement", Measurement.measurement_id),
    ("shop visit", ShopVisit.visit_id),
    ("fluid event", FluidEvent.event_id),
)
"""(what, id column) of every client-chosen id."""


@dataclass(frozen=True)
class Finding:
    """One stored id (or group of ids) that breaks the rules, and what to do."""

    what: str
    ids: tuple[str, ...]
    problem: str
    action: str

    def line(self) -> str:
        """The finding as one line of the check's report."""
        shown = ", ".join(ascii(i) for i in self.ids)
        return f"{self.what} {shown}: {self.problem}. {self.action}"


def check_identifiers(session: Session) -> list[Finding]:
    """Every stored id not in its one spelling, and every look-alike group."""
    findings: list[Finding] = []
    for what, column in CHECKED:
        ids = list(session.scalars(select(column)))
        groups: dict[str, list[str]] = defaultdict(list)
        for value in ids:
            normal = unicodedata.normalize("NFKC", value)
            groups[normal].append(value)
            problem = identifier_problem(normal)
            if problem is not None:
                findings.append(
                    Finding(
                        what,
                        (value,),
                        f"the id {problem}",
                        "It stays readable; new records cannot use it. Register "
                        "a correctly spelled one and move its records there, or "
                        "keep it as is.",
                    )
                )
            elif normal != value:
                findings.append(
                    Finding(
                        what,
                        (value,),
                        f"not in its one spelling (NFKC: {normal!r})",
                        f"New requests naming {normal!r} do not reach it; "
                        "re-register it under that spelling.",
                    )
                )
        for normal, same in sorted(groups.items()):
            if len(same) > 1:
                findings.append(
                    Finding(
                        what,
                        tuple(sorted(same)),
                        f"{len(same)} ids that are one id in NFKC ({normal!r})",
                        "They look alike to a reader: void the records of the "
                        "wrong one and keep one.",
                    )
                )
    return findings
