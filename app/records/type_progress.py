"""Progress of a valve type's background computation, kept on its row.

The computing replica reports each step of a new type's tables (the engine's
acceptance screening and threshold draws,
:data:`engine.threshold_distribution.Progress`, then the measurement tables);
:class:`ProgressWriter` stores the latest report on the type's row (at most one
write a second, and one at each change of stage) while the type is
``computing``, so ``GET /valve-types/{type_id}`` on any replica shows it. A
computation taken over after its replica died starts again from ``starting``
(the claim clears the row's progress).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from datetime import datetime
from typing import Any

from sqlalchemy import update
from sqlalchemy.exc import SQLAlchemyError

from app.core.db import Database
from app.models import ValveType as ValveTypeRow
from app.models.base import utcnow

logger = logging.getLogger("valve_life")

STARTING = "starting"
"""Stage of a computing type that has reported nothing yet (just created, or
taken over after its replica died)."""
MEASUREMENT_TABLES = "measurement_tables"
"""Stage after the threshold draws: the type's measurement models."""
STAGES = (STARTING, "acceptance_screening", "threshold_draws", MEASUREMENT_TABLES)
"""The stages in the order a computation passes them (a type without an
acceptance test skips the screening)."""
WRITE_INTERVAL_S = 1.0
"""Least time between two stored reports of one stage. [s]"""

Report = Callable[[str, int | None, int | None], None]
"""A progress report: ``(stage, done, total)``, counts null where not counted."""


class ProgressWriter:
    """Stores a computing type's progress reports on its row, throttled.

    Parameters
    ----------
    db : Database
        Where the type's row is.
    type_id : str
        The type being computed.
    interval_s : float, optional
        Least time between two writes of one stage (a new stage is written at
        once). [s]
    clock : callable, optional
        Monotonic seconds (``time.monotonic``).
    """

    def __init__(
        self,
        db: Database,
        type_id: str,
        interval_s: float = WRITE_INTERVAL_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.db = db
        self.type_id = type_id
        self.interval_s = interval_s
        self.clock = clock
        self.writes = 0
        self._stage: str | None = None
        self._last = -float("inf")

    def __call__(self, stage: str, done: int | None, total: int | None) -> None:
        """Report ``done`` of ``total`` in ``stage``; stored unless the last
        write of the same stage is less than ``interval_s`` old."""
        now = self.clock()
        if stage == self._stage and now - self._last < self.interval_s:
            return
        self._stage, self._last = stage, now
        report = {
            "stage": stage,
            "done": done,
            "total": total,
            "updated_at": utcnow().isoformat(),
        }
        try:
            with self.db.write() as session, session.begin():
                session.execute(
                    update(ValveTypeRow)
                    .where(
                        ValveTypeRow.type_id == self.type_id,
                        ValveTypeRow.status == "computing",
                    )
                    .values(progress=report)
                )
            self.writes += 1
        except SQLAlchemyError as exc:  # a report missed: the next one follows
            logger.warning("could not store the progress of %s: %s", self.type_id, exc)


def public(row: ValveTypeRow) -> dict[str, Any] | None:
    """The API view of a type's progress: null unless it is computing; ``starting``
    when its lease ran out (the replica that reported it stopped: the computation
    is taken over and starts again)."""
    if row.status != "computing":
        return None
    lapsed = row.lease_until is None or row.lease_until < utcnow()
    stored = {} if lapsed or row.progress is None else row.progress
    done, total = stored.get("done"), stored.get("total")
    updated = stored.get("updated_at")
    return {
        "stage": stored.get("stage", STARTING),
        "done": done,
        "total": total,
        "fraction": done / total if done is not None and total else None,
        "updated_at": None if updated is None else datetime.fromisoformat(updated),
    }
