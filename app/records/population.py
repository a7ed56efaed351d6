"""Fleet learning: each valve type's erosion-factor population from stored evidence.

Every measured valve keeps what its consistent measurements say about its log
erosion-rate factor (:class:`engine.assimilation.FactorEvidence`, computed with
the wide reference prior :data:`engine.assimilation.REFERENCE_PRIOR_SIGMA_LN`
when one of its measurements is written or voided) in ``factor_evidence``. The
type's population (:func:`engine.population.fit_population`: hierarchical Bayes
at its posterior mode, shrunk to the model's default when few valves inform it)
is refitted from every valve of the type in the same write transaction and kept
in ``type_populations``; reads never refit. Valves removed for cause are left
out of the fit (their factor is biased high) unless the removal was a confirmed
failure, whose bench verdict (:data:`engine.assimilation.FAILURE_KIND`) is
failure-time data.

The fitted population is the factor prior (``basis.prior = "fleet"``) of every
valve of the type, with or without measurements, while the type's switch is on:
an admin's choice, or by default once :data:`engine.population.MIN_VALVES`
valves inform it. ``type_populations.revision`` grows with every refit and every
switch change; memoised answers key on it as well as on the valve's revision
(:data:`ANSWER_REVISION`, one read from the database), so a measurement on one
valve is seen at once by every valve of the type, on every replica.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any
from typing import cast as type_cast

import numpy as np
import numpy.typing as npt
from sqlalchemy import (
    BigInteger,
    Connection,
    bindparam,
    cast,
    delete,
    func,
    literal_column,
    select,
)
from sqlalchemy.orm import Session

from app.core.errors import ValveTypeNotFound
from app.models import FactorEvidenceRow, TypePopulation, Valve, ValveType
from app.models.base import utcnow
from app.records import audit
from engine.assimilation import LOG_FACTOR_GRID, FactorEvidence, Prior
from engine.population import MIN_VALVES, Population, fit_population

__all__ = [
    "ANSWER_REVISION",
    "DEFAULT_PRIOR",
    "POPULATION_REVISION",
    "apply_prior",
    "evidence_from_bytes",
    "evidence_to_bytes",
    "fit",
    "is_enabled",
    "population_public",
    "population_row",
    "refit",
    "set_enabled",
    "store_evidence",
]

FloatArray = npt.NDArray[np.float64]

DEFAULT_PRIOR = Prior()
"""The model's default factor prior (median 1, log-sigma 0.35): the centre the
fleet fit is shrunk to."""

_POP = TypePopulation.__table__
_EVIDENCE = FactorEvidenceRow.__table__
_VALVES = Valve.__table__

POPULATION_REVISION = (
    select(func.coalesce(_POP.c.revision, 0))
    .where(_POP.c.type_id == bindparam("type_id"))
    .scalar_subquery()
)

_REVISION_SHIFT = 2**31
ANSWER_REVISION = (
    select(
        cast(_VALVES.c.revision, BigInteger)
        * literal_column(str(_REVISION_SHIFT), BigInteger)
        + func.coalesce(_POP.c.revision, literal_column("0", BigInteger))
    )
    .select_from(_VALVES.outerjoin(_POP, _POP.c.type_id == _VALVES.c.valve_type))
    .where(_VALVES.c.valve_id == bindparam("valve_id"))
)
"""One integer per valve for memo keys: the valve's revision and its type's
population revision (``revision * 2**31 + population revision``), one indexed
read (:class:`app.core.db.ScalarRead`)."""


# ------------------------------------------------------------------ evidence
def evidence_to_bytes(ev: FactorEvidence) -> bytes:
    """The log-likelihood as float64 little-endian bytes (968 bytes)."""
    return np.asarray(ev.log_likelihood, dtype="<f8").tobytes()


def evidence_from_bytes(
    blob: bytes, mean: float, sd: float, measurements: int
) -> FactorEvidence:
    """The stored evidence back as the engine's :class:`FactorEvidence`."""
    ll = np.frombuffer(blob, dtype="<f8")
    if ll.size != LOG_FACTOR_GRID.size:
        raise ValueError(
            f"stored factor evidence has {ll.size} nodes, the grid "
            f"{LOG_FACTOR_GRID.size}"
        )
    return FactorEvidence(tuple(ll.tolist()), float(mean), float(sd), int(measurements))


def store_evidence(
    session: Session,
    valve_id: str,
    valve_type: str,
    evidence: FactorEvidence | None,
    *,
    removed_for_cause: bool = False,
    confirmed_failure: bool = False,
) -> None:
    """Replace a valve's stored evidence (None: it has none, the row goes)."""
    session.execute(delete(_EVIDENCE).where(_EVIDENCE.c.valve_id == valve_id))
    if evidence is None:
        return
    session.execute(
        _EVIDENCE.insert().values(
            valve_id=valve_id,
            valve_type=valve_type,
            log_likelihood=evidence_to_bytes(evidence),
            mean=evidence.mean,
            sd=evidence.sd,
            measurements=evidence.measurements,
            removed_for_cause=bool(removed_for_cause or confirmed_failure),
            confirmed_failure=bool(confirmed_failure),
            computed_at=utcnow(),
        )
    )


# ---------------------------------------------------------------------- fit
def fit(
    evidence: Sequence[FactorEvidence],
    removed_for_cause: Sequence[bool],
    confirmed_failure: Sequence[bool],
) -> Population:
    """The type's population from its valves' evidence (pure).

    Parameters
    ----------
    evidence : sequence of FactorEvidence
        One per valve with evidence.
    removed_for_cause, confirmed_failure : sequence of bool
        Per valve: removed for cause; the removal was a confirmed failure.

    Returns
    -------
    Population
        :func:`engine.population.fit_population` shrunk to the default prior,
        leaving out the valves removed for cause that are not confirmed failures.
    """
    cause = np.asarray(removed_for_cause, dtype=bool) & ~np.asarray(
        confirmed_failure, dtype=bool
    )
    return fit_population(
        evidence,
        removed_for_cause=cause,
        exclude_removed_for_cause=True,
        default_median=DEFAULT_PRIOR.erosion_factor_median,
        default_log_sigma=DEFAULT_PRIOR.erosion_sigma_ln,
    )


@dataclass(frozen=True, slots=True)
class _Stored:
    """A stored evidence row as :func:`engine.population.fit_population` reads it
    (``log_likelihood`` a read-only view of the row's bytes: unpacking 10,000
    rows into tuples of floats cost 0.2 s of CPU, the views 6 ms)."""

    log_likelihood: FloatArray
    mean: float
    sd: float
    measurements: int


def _load_evidence(
    session: Session, type_id: str
) -> tuple[list[FactorEvidence], list[bool], list[bool]]:
    rows = session.execute(
        select(
            _EVIDENCE.c.log_likelihood,
            _EVIDENCE.c.mean,
            _EVIDENCE.c.sd,
            _EVIDENCE.c.measurements,
            _EVIDENCE.c.removed_for_cause,
            _EVIDENCE.c.confirmed_failure,
        )
        .where(_EVIDENCE.c.valve_type == type_id)
        .order_by(_EVIDENCE.c.valve_id)
    ).all()
    nodes = LOG_FACTOR_GRID.size
    blob = b"".join(bytes(r[0]) for r in rows)
    matrix = np.frombuffer(blob, dtype="<f8").reshape(len(rows), nodes)
    ev = [
        _Stored(matrix[i], float(r[1]), float(r[2]), int(r[3]))
        for i, r in enumerate(rows)
    ]
    # duck-typed: the fit reads log_likelihood, mean and measurements only
    return (
        type_cast(list[FactorEvidence], ev),
        [bool(r[4]) for r in rows],
        [bool(r[5]) for r in rows],
    )


def population_row(session: Session | Connection, type_id: str) -> Any:
    """The type's stored population row, or None (no evidence, no switch yet)."""
    return session.execute(select(_POP).where(_POP.c.type_id == type_id)).first()


def refit(session: Session, type_id: str) -> Population:
    """Refit the type's population from its stored evidence and store it.

    Runs in the caller's write transaction (the one that changed a valve's
    evidence); the population row is locked first (``SELECT ... FOR UPDATE`` on
    PostgreSQL), so concurrent writers of one type refit one after the other and
    the revision grows by one per refit.
    """
    # Lock (or create) the row before reading the evidence: the fit then sees
    # every evidence row committed before ours.
    row = session.execute(
        select(_POP.c.revision, _POP.c.enabled)
        .where(_POP.c.type_id == type_id)
        .with_for_update()
    ).first()
    ev, cause, failure = _load_evidence(session, type_id)
    pop = fit(ev, cause, failure)
    values = {
        "median": pop.median,
        "log_sigma": pop.log_sigma,
        "median_p05": _finite(pop.median_p05, pop.median),
        "median_p95": _finite(pop.median_p95, pop.median),
        "log_sigma_p05": _finite(pop.log_sigma_p05, pop.log_sigma),
        "log_sigma_p95": _finite(pop.log_sigma_p95, pop.log_sigma),
        "valves": pop.valves,
        "measurements": pop.measurements,
        "excluded": pop.excluded,
        "updated_at": utcnow(),
    }
    if row is None:
        session.execute(
            _POP.insert().values(type_id=type_id, revision=1, enabled=None, **values)
        )
    else:
        session.execute(
            _POP.update()
            .where(_POP.c.type_id == type_id)
            .values(revision=_POP.c.revision + 1, **values)
        )
    return pop


def _finite(value: float, fallback: float) -> float:
    return float(value) if math.isfinite(value) else float(fallback)


# ------------------------------------------------------------------ the prior
def is_enabled(row: Any) -> bool:
    """Whether the type's fleet prior is on: the admin's switch, or by default
    once ``MIN_VALVES`` valves inform it."""
    if row is None:
        return False
    if row.enabled is not None:
        return bool(row.enabled)
    return int(row.valves) >= MIN_VALVES


def apply_prior(base: Prior, row: Any) -> Prior:
    """``base`` with the type's fleet factor prior when its switch is on.

    Parameters
    ----------
    base : Prior
        The valve's prior otherwise (the model's default, and the Monte Carlo
        settings, which are kept).
    row : row or None
        The type's population row (:func:`population_row`).

    Returns
    -------
    Prior
        ``source="fleet"`` with the population's median and log-sigma, or ``base``.
    """
    if not is_enabled(row):
        return base
    return dataclasses.replace(
        base,
        erosion_factor_median=float(row.median),
        erosion_sigma_ln=float(row.log_sigma),
        source="fleet",
    )


# ------------------------------------------------------------------ the API
def _type_exists(session: Session, type_id: str) -> None:
    found = session.execute(
        select(ValveType.__table__.c.type_id).where(
            ValveType.__table__.c.type_id == type_id
        )
    ).first()
    if found is None:
        raise ValveTypeNotFound(
            f"Valve type {type_id!r} does not exist; GET /valve-types lists them."
        )


_Z90 = 1.6448536269514722


def population_public(session: Session, type_id: str) -> dict[str, Any]:
    """``GET /valve-types/{type_id}/erosion-factor``."""
    _type_exists(session, type_id)
    row = population_row(session, type_id)
    d = DEFAULT_PRIOR
    if row is None:
        median, sigma = d.erosion_factor_median, d.erosion_sigma_ln
        out: dict[str, Any] = {
            "median": median,
            "log_sigma": sigma,
            "median_p05": median,
            "median_p95": median,
            "log_sigma_p05": sigma,
            "log_sigma_p95": sigma,
            "valves": 0,
            "measurements": 0,
            "excluded_valves": 0,
            "updated_at": None,
            "switch": "default",
            "revision": 0,
        }
    else:
        median, sigma = float(row.median), float(row.log_sigma)
        out = {
            "median": median,
            "log_sigma": sigma,
            "median_p05": float(row.median_p05),
            "median_p95": float(row.median_p95),
            "log_sigma_p05": float(row.log_sigma_p05),
            "log_sigma_p95": float(row.log_sigma_p95),
            "valves": int(row.valves),
            "measurements": int(row.measurements),
            "excluded_valves": int(row.excluded),
            "updated_at": row.updated_at,
            "switch": "default"
            if row.enabled is None
            else ("on" if row.enabled else "off"),
            "revision": int(row.revision),
        }
    enabled = is_enabled(row)
    z = _Z90
    return {
        "type_id": type_id,
        **out,
        # the population's own 90 % range of a valve's factor
        "factor_p05": median * math.exp(-z * sigma),
        "factor_p95": median * math.exp(z * sigma),
        "enabled": enabled,
        "prior": "fleet" if enabled else "default",
        "min_valves": MIN_VALVES,
        "default_median": d.erosion_factor_median,
        "default_log_sigma": d.erosion_sigma_ln,
    }


def set_enabled(
    session: Session, type_id: str, enabled: bool | None, who: audit.Who | None
) -> None:
    """Set the type's switch (True/False, or None for the default), audited.

    The population revision grows, so every memoised answer of the type's valves
    is recomputed with the prior now in force.
    """
    _type_exists(session, type_id)
    row = session.execute(
        select(_POP.c.enabled).where(_POP.c.type_id == type_id).with_for_update()
    ).first()
    before = None if row is None else row.enabled
    if row is None:
        d = DEFAULT_PRIOR
        m, s = d.erosion_factor_median, d.erosion_sigma_ln
        session.execute(
            _POP.insert().values(
                type_id=type_id,
                revision=1,
                median=m,
                log_sigma=s,
                median_p05=m,
                median_p95=m,
                log_sigma_p05=s,
                log_sigma_p95=s,
                valves=0,
                measurements=0,
                excluded=0,
                enabled=enabled,
                updated_at=utcnow(),
            )
        )
    else:
        session.execute(
            _POP.update()
            .where(_POP.c.type_id == type_id)
            .values(revision=_POP.c.revision + 1, enabled=enabled)
        )
    audit.record(
        session,
        who,
        "valve_type.erosion_factor_switch",
        "valve_type",
        type_id,
        changes={"enabled": {"from": before, "to": enabled}},
    )
