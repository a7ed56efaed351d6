"""Start-up warm-up: per-type results of the presets, off the request path."""

from __future__ import annotations

import logging
import threading

from app.core.errors import AppError
from app.core.storage import describe
from app.prognosis import frequency, thresholds, wear
from app.records.state import ServiceState
from engine import compiled, parameters

logger = logging.getLogger("valve_life")


def warm_up(state: ServiceState, *, background: bool = True) -> threading.Thread | None:
    """Load (or compute once and persist) each preset's threshold, erosion rate,
    duty table and frequency table.

    First, before returning (so before the service takes a request), the
    engine's compiled model and integrator are loaded from numba's on-disk cache
    (compiled and cached on the very first start): no request compiles.
    """
    took = compiled.warm_up()
    logger.info("compiled dynamics loaded in %.2f s", took)

    def run() -> None:
        for type_id in parameters.PRESETS:
            try:
                vt = state.types.resolve(None, type_id)
                thresholds.threshold_of(state, type_id, vt)
                wear.dynamic_rate6(state, type_id, vt)
                # the type tables of per-nozzle erosion, the duty and the
                # frequency response (a few seconds once, then persisted)
                thresholds.duty_table(state, type_id, vt)
                frequency.table_of(state, type_id, vt)
            except (AppError, Exception) as exc:
                logger.warning("warm-up of %s failed: %s", type_id, describe(exc))
        logger.info("warm-up done")
        state.warm.set()

    if not background:
        run()
        return None
    thread = threading.Thread(target=run, name="valve-life-warm-up", daemon=True)
    thread.start()
    return thread
