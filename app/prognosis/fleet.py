"""Fleet learning on write: a valve's factor evidence, then its type's refit.

When a measurement of a valve is written or voided, or a removal is recorded as
a confirmed failure, :func:`refresh` recomputes that valve's evidence about its
log erosion-rate factor and refits its type's population in the same write
transaction (:mod:`app.records.population`), so the fit is never stale and a
read never refits.

A valve's evidence is computed per wear stretch (install or the last restart to
the next; a measurement at a restart's count is the as-found reading of the
stretch it ends) with :func:`engine.assimilation.assimilate` under the wide
reference prior (:data:`engine.assimilation.REFERENCE_PRIOR_SIGMA_LN`) and
``with_evidence=True``: its consistent measurements only (the engine leaves
the flagged ones out). The stretches' likelihoods multiply: the factor is taken
as the valve's own and survives an overhaul or a new pilot stage (the
exposure-scale errors it stands for, oil duty, ``T_0``, eroded density, belong to
the valve's installation and type more than to its nozzle). A confirmed-failure
removal adds a bench verdict :data:`engine.assimilation.FAILURE_KIND` (value 1)
at the removal count: failure-time data.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.errors import AppError
from app.models import Installation, Valve
from app.prognosis import inputs, measurement_posterior, measurement_table, wear
from app.records import measurement_rows, population
from app.records.state import ServiceState
from engine.assimilation import (
    FAILURE_KIND,
    LOG_FACTOR_GRID,
    REFERENCE_PRIOR_SIGMA_LN,
    FactorEvidence,
    Prior,
    assimilate,
)
from engine.assimilation import Measurement as EngineMeasurement
from engine.exceptions import InputRangeError
from engine.units import MICROMETRE

REFERENCE_PRIOR = Prior(erosion_sigma_ln=REFERENCE_PRIOR_SIGMA_LN)
"""The evidence's prior: the default median, log-sigma 1 (the draws cover the
likelihood's tails)."""

_INST = Installation.__table__


def combine(parts: Iterable[FactorEvidence]) -> FactorEvidence | None:
    """The product of several likelihoods of one log factor (None for none).

    Parameters
    ----------
    parts : iterable of FactorEvidence
        Evidence of one valve from separate stretches.

    Returns
    -------
    FactorEvidence or None
        Summed log-likelihoods (maximum 0), their mean and sd on the grid, and the
        measurements of all parts.
    """
    items = list(parts)
    if not items:
        return None
    if len(items) == 1:
        return items[0]
    ll = np.sum([np.asarray(p.log_likelihood) for p in items], axis=0)
    ll = ll - ll.max()
    w = np.exp(ll)
    w = w / w.sum()
    mean = float(np.sum(w * LOG_FACTOR_GRID))
    sd = float(math.sqrt(max(np.sum(w * (LOG_FACTOR_GRID - mean) ** 2), 1e-12)))
    return FactorEvidence(
        tuple(ll.tolist()), mean, sd, sum(p.measurements for p in items)
    )


def _engine_measurement(r: Any) -> EngineMeasurement:
    return EngineMeasurement(
        kind=r.kind,
        value=float(r.value),
        flight_cycles=float(r.flight_cycles),
        sigma=float(r.sigma),
        current_ma=r.current_ma,
        supply_pressure_mpa=r.supply_pressure_mpa,
        measurement_id=r.measurement_id,
    )


def valve_evidence(
    state: ServiceState,
    session: Session,
    valve_id: str,
    extra: Sequence[measurement_rows.Stored] = (),
) -> tuple[FactorEvidence | None, bool, bool]:
    """A valve's evidence and whether it was removed for cause / confirmed failed.

    ``extra``: readings not stored yet (a batch's, before its write
    transaction), counted with the stored ones (a stored id wins).

    Returns
    -------
    tuple
        ``(evidence or None, removed_for_cause, confirmed_failure)``.
    """
    return _valve_evidence(state, session, valve_id, extra)[1:]


def _valve_evidence(
    state: ServiceState,
    session: Session,
    valve_id: str,
    extra: Sequence[measurement_rows.Stored] = (),
) -> tuple[int, FactorEvidence | None, bool, bool]:
    """:func:`valve_evidence` with the valve's revision it was computed at."""
    conn = session.connection()
    valve = inputs.read_valve(conn, valve_id)
    removals = conn.execute(
        select(
            _INST.c.flight_cycles_at_removal,
            _INST.c.removed_for_cause,
            _INST.c.confirmed_failure,
        ).where(
            _INST.c.valve_id == valve_id, _INST.c.flight_cycles_at_removal.is_not(None)
        )
    ).all()
    cause = any(bool(r.removed_for_cause) for r in removals)
    failed = any(bool(r.confirmed_failure) for r in removals)
    # its measurements and its shop visits' as-found clearances, none voided
    stored = measurement_rows.load(conn, valve_id, extra)
    readings = [_engine_measurement(r) for r in stored if r.in_model_range]
    readings += [
        EngineMeasurement(
            kind=FAILURE_KIND,
            value=1.0,
            flight_cycles=float(r.flight_cycles_at_removal),
            measurement_id=f"removal at {r.flight_cycles_at_removal}",
        )
        for r in removals
        if r.confirmed_failure
    ]
    revision = int(valve.revision)
    if not readings:
        return revision, None, cause, failed
    records = inputs._load_records(conn, valve)
    vt = state.types.resolve(session, valve.valve_type)
    type_initial = vt.pilot.initial_clearance / MICROMETRE
    table = measurement_table.table_of(state, valve.valve_type, vt)
    th = wear.threshold_m(state, valve.valve_type, vt)
    stretches: dict[int, tuple[Any, list[EngineMeasurement]]] = {}
    install = int(valve.flight_cycles_at_install)
    for m in readings:
        # a reading at a restart's count is the as-found of the stretch it ends
        at = max(int(m.flight_cycles) - 1, install)
        h = records.view(at, type_initial)
        stretches.setdefault(h.install_cycles, (h, []))[1].append(m)
    parts = []
    for h, ms in stretches.values():
        if not h.cycles:
            continue  # no oil known over the stretch: no exposure to scale
        k = wear.depth_per_cycle(state, valve.valve_type, vt, h.initial_clearance_um)
        last = max(float(h.cycles[-1]), *(m.flight_cycles for m in ms))
        # the path as the valve's posterior integrates it (level steps ramped)
        cycles, levels, ids = measurement_posterior._path_to(h, math.ceil(last))
        try:
            post = assimilate(
                vt,
                np.asarray(cycles, dtype=np.float64),
                np.asarray(levels, dtype=np.float64),
                ms,
                install_cycles=float(h.install_cycles),
                initial_clearance=h.initial_clearance_um * MICROMETRE,
                as_of_cycles=last,
                threshold=th,
                depth_per_cycle=k,
                table=table,
                prior=REFERENCE_PRIOR,
                sample_ids=ids,
                with_evidence=True,
            )
        except InputRangeError:
            continue  # a stretch the engine cannot take adds nothing
        if post.evidence is not None:
            parts.append(post.evidence)
    return revision, combine(parts), cause, failed


@dataclass(frozen=True, slots=True)
class Precomputed:
    """A valve's evidence computed before a write, from its stored state at
    ``revision`` and the write's new readings ``readings`` (ids)."""

    revision: int
    readings: frozenset[str]
    evidence: FactorEvidence | None
    removed_for_cause: bool
    confirmed_failure: bool


def precompute(
    state: ServiceState, new: dict[str, list[measurement_rows.Stored]]
) -> dict[str, Precomputed]:
    """The evidence each valve of a batch will have once the batch is stored,
    computed before its write transaction (no write lock held), one short
    read per valve.

    Parameters
    ----------
    state : ServiceState
        The service state.
    new : dict
        Per valve id, the batch's readings of that valve (stored ones among them
        count once).

    Returns
    -------
    dict
        Per valve id whose evidence could be computed: :class:`Precomputed`.
        :func:`refresh` uses it only if the valve's revision is still
        ``revision`` inside the write (else it recomputes there), so the stored
        evidence is always that of the committed measurements.
    """
    out: dict[str, Precomputed] = {}
    for vid in sorted(new):
        try:
            with state.db.read() as session:
                rev, ev, cause, failed = _valve_evidence(state, session, vid, new[vid])
        except AppError:
            continue  # unknown valve, type not ready...: the write decides
        ids = frozenset(r.measurement_id for r in new[vid])
        out[vid] = Precomputed(rev, ids, ev, cause, failed)
    return out


def refresh(
    state: ServiceState,
    session: Session,
    valve_ids: Iterable[str],
    ready: dict[str, Precomputed] | None = None,
) -> None:
    """Recompute the valves' evidence and refit their types (caller's transaction).

    Parameters
    ----------
    state : ServiceState
        The service state.
    session : Session
        The write session, in its transaction.
    valve_ids : iterable of str
        The valves whose measurements or removals changed.
    ready : dict, optional
        Evidence computed before the transaction (:func:`precompute`) that the
        caller checked against the locked rows (:func:`still_valid`): stored as
        it is; every other valve is computed here.
    """
    types: set[str] = set()
    ready = ready or {}
    for vid in sorted(set(valve_ids)):
        vtype = session.execute(
            select(Valve.__table__.c.valve_type).where(
                Valve.__table__.c.valve_id == vid
            )
        ).scalar_one_or_none()
        if vtype is None:
            continue
        pre = ready.get(vid)
        if pre is None:
            ev, cause, failed = valve_evidence(state, session, vid)
        else:
            ev, cause, failed = (
                pre.evidence,
                pre.removed_for_cause,
                pre.confirmed_failure,
            )
        population.store_evidence(
            session, vid, vtype, ev, removed_for_cause=cause, confirmed_failure=failed
        )
        types.add(vtype)
    for t in sorted(types):
        population.refit(session, t)


def still_valid(
    precomputed: dict[str, Precomputed],
    revisions: dict[str, int],
    readings: dict[str, frozenset[str]],
) -> dict[str, Precomputed]:
    """The precomputed evidence that stands inside the write: the valve's
    revision under the write lock (before the write raises it) is the one it was
    computed at, and the write's readings of the valve are the ones it counted.
    Any other change in between (a sample, a void, a concurrent batch) raised
    the revision, so that valve is recomputed under the lock."""
    return {
        vid: pre
        for vid, pre in precomputed.items()
        if revisions.get(vid) == pre.revision and readings.get(vid) == pre.readings
    }


def refresh_committed(state: ServiceState, valve_ids: Iterable[str]) -> None:
    """:func:`refresh` in a write transaction of its own, after a write that
    committed in another (a void, a shop visit, a removal)."""
    ids = sorted(set(valve_ids))
    if not ids:
        return
    with state.db.write() as session, session.begin():
        refresh(state, session, ids)


def refresh_after_void(state: ServiceState, session: Session, row: Any) -> None:
    """In a void's write transaction: the voided record's valve's evidence
    without it and its type's refit (a measurement, a shop visit: its as-found
    clearance and its restart of the wear), committed with the void, so no
    crash can leave the evidence counting a voided reading.

    Parameters
    ----------
    state : ServiceState
        The service state.
    session : Session
        The void's write session, the void flushed.
    row : object
        The voided record (it carries ``valve_id``).
    """
    refresh(state, session, [row.valve_id])
