"""Clearance, remaining life, fleet ranking, service life and erosion rate."""

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.schemas.common import Identifier, WholeNumber

Scenario = Literal["hold", "schedule"]


class LedgerRow(BaseModel):
    """Erosion over one interval of the history (level linear in cycles)."""

    from_flight_cycles: float = Field(description="[flight cycles]")
    to_flight_cycles: float = Field(description="[flight cycles]")
    level_start: float = Field(description="Contamination level at the start. [1]")
    level_end: float = Field(description="Contamination level at the end. [1]")
    erosion_um: float = Field(description="Erosion over the interval. [µm]")


class Quantiles(BaseModel):
    """5th, 50th and 95th percentiles."""

    p05: float
    p50: float
    p95: float


class ClearanceOilOnly(BaseModel):
    """A measured valve's clearance from its oil history alone."""

    clearance_um: float = Field(description="[µm]")
    erosion_um: float = Field(description="[µm]")


class RemainingOilOnly(BaseModel):
    """A measured valve's deterministic answer from its oil history alone."""

    clearance_um: float = Field(description="[µm]")
    remaining_flight_cycles: int = Field(description="[flight cycles]")
    predicted_failure_flight_cycles: int = Field(description="[flight cycles]")


class MeasurementBasis(BaseModel):
    """What the valve's measurements contribute (present when they weigh the
    answer)."""

    measurements: int = Field(description="Measurements that weigh the answer.")
    erosion_factor: Quantiles = Field(
        description="Posterior of the valve's erosion-rate factor. [1]"
    )
    prior: str = Field(description="The factor's prior: default or fleet.")
    effective_sample_size: float = Field(
        description="Kish effective sample size of the posterior's weights. [1]"
    )
    probability_failed: float = Field(
        description="Posterior probability that the threshold is already reached."
    )
    measurements_out_of_model_range: list[str] = Field(
        description="Ids of readings outside the model's range (kept, not used)."
    )
    posterior_out_of_model_range: bool = Field(
        default=False,
        description=(
            "True when the posterior clearance (p05-p95) leaves the model's range "
            "(its measurement tables' clearances): an extrapolation, check the "
            "readings."
        ),
    )
    oil_only: ClearanceOilOnly = Field(
        description=(
            "The oil history's own clearance and erosion (the ledger's total), which "
            "the measurements correct: clearance_um is the posterior median."
        )
    )


INCONSISTENT_DOC = (
    "Present when measurements weigh the answer: true when a measurement's "
    "leave-one-out posterior-predictive tail probability is below 0.001 (it "
    "suggests another failure mode or a wrong sample)."
)


class ClearancePublic(BaseModel):
    """The nozzle-flapper clearance estimated from the oil-sample history."""

    valve_id: str
    as_of_flight_cycles: int = Field(description="[flight cycles]")
    initial_clearance_um: float = Field(description="[µm]")
    erosion_um: float = Field(description="Erosion since installation. [µm]")
    clearance_um: float = Field(
        description=(
            "Initial clearance plus erosion (the mean of the two gaps); with "
            "measurements, the posterior median. [µm]"
        )
    )
    clearance_by_nozzle_um: list[float] | None = Field(
        default=None,
        description=(
            "Per-nozzle erosion (wear.erosion = 'per_nozzle'): the gaps of nozzle 1 "
            "(the side a positive current approaches) and nozzle 2, whose mean is "
            "clearance_um; null for symmetric erosion. [µm]"
        ),
    )
    clearance_p05_um: float = Field(description="5th percentile (Monte Carlo). [µm]")
    clearance_p50_um: float = Field(description="Median (Monte Carlo). [µm]")
    clearance_p95_um: float = Field(description="95th percentile (Monte Carlo). [µm]")
    threshold_clearance_um: float = Field(description="Failure threshold (eq 24). [µm]")
    health: float = Field(
        description="1 new, 0 at the threshold (clipped to [0, 1]). [1]"
    )
    samples: int = Field(description="Samples used.")
    ledger: list[LedgerRow]
    basis: MeasurementBasis | None = Field(
        default=None,
        description=(
            "Present when measurements weigh the answer: the p05/p50/p95 are then "
            "the posterior's given them."
        ),
    )
    inconsistent_with_history: bool | None = Field(
        default=None, description=INCONSISTENT_DOC
    )
    inconsistent_measurements: list[str] | None = Field(
        default=None, description="Ids of the measurements flagged inconsistent."
    )


class Conditioning(BaseModel):
    """How the answer is conditioned on the valve's survival."""

    conditioning: str = Field(
        description=(
            "survival: conditioned on the threshold exceeding the clearance at "
            "survived_to_flight_cycles (in service, no failure report); "
            "failure_report: the valve has one (failed is true); none: not "
            "conditioned (the type does not see failures, or "
            "condition_on_survival=false)."
        )
    )
    failures_seen: bool = Field(
        description="The type's setting: an in-service failure would be seen."
    )
    survived_to_flight_cycles: int | None = Field(
        description="The count survived to (conditioning survival). [flight cycles]"
    )
    failure_report_flight_cycles: int | None = Field(
        description=(
            "The count of the valve's failure report at or before the as-of count "
            "(a removal with confirmed_failure). [flight cycles]"
        )
    )
    probability_failed: float = Field(
        description="Probability that the threshold is reached, as conditioned. [1]"
    )
    probability_failed_unconditioned: float = Field(
        description="The same without the survival condition. [1]"
    )


class Basis(BaseModel):
    """What the answer rests on."""

    samples: int
    last_sample_flight_cycles: int = Field(description="[flight cycles]")
    last_level: float = Field(description="[1]")
    measurements: int | None = Field(
        default=None,
        description=(
            "Measurements that weigh the answer (present only when some do: the "
            "p05/p50/p95 are then the posterior's)."
        ),
    )
    erosion_factor: Quantiles | None = Field(
        default=None, description="Posterior of the valve's erosion-rate factor. [1]"
    )
    prior: str | None = Field(
        default=None, description="The factor's prior: default or fleet."
    )
    effective_sample_size: float | None = Field(
        default=None, description="Kish effective sample size of the weights. [1]"
    )
    probability_failed: float | None = Field(
        default=None,
        description="Posterior probability that the threshold is already reached.",
    )
    measurements_out_of_model_range: list[str] | None = Field(
        default=None,
        description="Ids of readings outside the model's range (kept, not used).",
    )
    posterior_out_of_model_range: bool | None = Field(
        default=None,
        description=(
            "True when the posterior clearance (p05-p95) leaves the model's range "
            "(its measurement tables' clearances): an extrapolation, check the "
            "readings."
        ),
    )
    oil_only: RemainingOilOnly | None = Field(
        default=None,
        description=(
            "Present when measurements weigh the answer: the deterministic fields "
            "from the oil history alone, which the measurements correct."
        ),
    )
    conditioning: Conditioning | None = Field(
        default=None, description="The survival conditioning of the answer."
    )


class ModelInfo(BaseModel):
    """Which model answered."""

    valve_type: str
    version: str


class RemainingLifePublic(BaseModel):
    """Remaining flight cycles to the failure threshold."""

    valve_id: str
    as_of_flight_cycles: int = Field(description="[flight cycles]")
    clearance_um: float = Field(description="Mean nozzle gap. [µm]")
    clearance_by_nozzle_um: list[float] | None = Field(
        default=None,
        description=(
            "Per-nozzle erosion (wear.erosion = 'per_nozzle'): the gaps of nozzle 1 "
            "(the side a positive current approaches) and nozzle 2, whose mean is "
            "clearance_um; null for symmetric erosion. [µm]"
        ),
    )
    threshold_clearance_um: float = Field(description="[µm]")
    remaining_flight_cycles: int = Field(
        description=(
            "Deterministic answer, never negative: the point threshold and the "
            "erosion factor 1 (the type's fleet median when its fleet prior is on); "
            "with measurements, from the posterior median clearance at the "
            "posterior median factor (basis.oil_only: without them). [flight cycles]"
        )
    )
    predicted_failure_flight_cycles: int = Field(
        description="as_of_flight_cycles + remaining_flight_cycles. [flight cycles]"
    )
    remaining_flight_cycles_p05: int = Field(description="[flight cycles]")
    remaining_flight_cycles_p50: int = Field(description="[flight cycles]")
    remaining_flight_cycles_p95: int = Field(description="[flight cycles]")
    failed: bool = Field(
        description=(
            "Where the type sees failures and the answer is conditioned on "
            "survival (the default): true on a failure report only (a removal "
            "with confirmed_failure); otherwise true when the clearance is past "
            "the point threshold."
        )
    )
    health: float = Field(description="1 new, 0 at the threshold. [1]")
    scenario: Scenario
    basis: Basis
    model: ModelInfo
    inconsistent_with_history: bool | None = Field(
        default=None, description=INCONSISTENT_DOC
    )
    inconsistent_measurements: list[str] | None = Field(
        default=None, description="Ids of the measurements flagged inconsistent."
    )


class FleetEntry(BaseModel):
    """One valve of the fleet ranking."""

    valve_id: str
    valve_type: str
    aircraft_registration: str | None
    position: str | None
    as_of_flight_cycles: int = Field(description="[flight cycles]")
    clearance_um: float = Field(description="[µm]")
    threshold_clearance_um: float = Field(description="[µm]")
    remaining_flight_cycles: int = Field(description="[flight cycles]")
    predicted_failure_flight_cycles: int = Field(description="[flight cycles]")
    failed: bool
    remaining_flight_cycles_p05: int | None = Field(
        default=None,
        description=(
            "As GET /fleet/due gives it: the fleet Monte Carlo's, or for a valve "
            "with measurements its own posterior (its GET "
            "/valves/{valve_id}/remaining-life). [flight cycles]"
        ),
    )
    remaining_flight_cycles_p50: int | None = Field(
        default=None, description="As the p05. [flight cycles]"
    )
    remaining_flight_cycles_p95: int | None = Field(
        default=None, description="As the p05. [flight cycles]"
    )
    measurements: int = Field(
        default=0,
        description="Measurements weighing the p05/p50/p95 (0: oil only). [1]",
    )


class TypeNotEvaluated(BaseModel):
    """A valve type the fleet ranking had to leave out."""

    valve_type: str
    valves: int = Field(description="Valves of this type left out.")
    detail: str = Field(description="Why the model cannot evaluate the type.")


class FleetPublic(BaseModel):
    """Valves ranked by remaining flight cycles, fewest first (valves with samples)."""

    data: list[FleetEntry]
    count: int = Field(description="Valves listed.")
    valves_without_samples: int = Field(description="Valves left out: no oil samples.")
    types_not_evaluated: list[TypeNotEvaluated] = Field(
        default_factory=list,
        description="Valve types whose valves are left out: the model fails on them.",
    )
    scenario: Scenario


class ServiceLifeRequest(BaseModel):
    """The paper's service-life calculator (eqs 25-27); defaults are Table 4's case."""

    model_config = ConfigDict(extra="forbid")

    valve_type: Identifier = Field(default="nfpsv-paper")
    start_level: Annotated[int, Field(strict=True, ge=-2, le=12), WholeNumber] = Field(
        default=6, description="GJB420B level of the first period. [1]"
    )
    flights_per_maintenance: Annotated[
        int, Field(strict=True, ge=1, le=1_000_000), WholeNumber
    ] = Field(
        default=500, description="M: flights between maintenances. [flight cycles]"
    )
    maintenances_per_level: Annotated[
        int, Field(strict=True, ge=1, le=100_000), WholeNumber
    ] = Field(
        default=10,
        description="n_i: maintenances before the level worsens by one. [1]",
    )
    erosion_allowance_um: (
        Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0.0, le=1000.0)]
        | Literal["model"]
    ) = Field(
        default=11.0,
        description=(
            "Erosion the valve may take [µm]; 'model' uses the live threshold minus "
            "the type's initial clearance."
        ),
    )


class ServiceLifeLevel(BaseModel):
    """One row of Table 4."""

    level: int = Field(description="[1]")
    erosion_rate_kg_m2_s: float = Field(
        description="Dynamic erosion rate. [kg m⁻² s⁻¹]"
    )
    single_level_life_flight_cycles: int = Field(
        description="Life if this level held throughout (eq 25). [flight cycles]"
    )
    flight_cycles: float = Field(
        description="Cycles spent at this level. [flight cycles]"
    )
    erosion_um: float = Field(description="Erosion at this level. [µm]")


class ServiceLifePublic(BaseModel):
    """Service life by the paper's calculator."""

    valve_type: str
    service_life_flight_cycles: int = Field(description="[flight cycles]")
    erosion_allowance_um: float = Field(description="[µm]")
    levels: list[ServiceLifeLevel]


class ErosionRateRequest(BaseModel):
    """Erosion rate at a nozzle-flapper distance and contamination level."""

    model_config = ConfigDict(extra="forbid")

    valve_type: Identifier = Field(default="nfpsv-paper")
    distance_um: Annotated[
        float, Field(strict=True, allow_inf_nan=False, gt=0.0, le=1000.0)
    ] = Field(description="Nozzle-flapper distance. [µm]")
    level: Annotated[
        float, Field(strict=True, allow_inf_nan=False, ge=-2.0, le=12.0)
    ] = Field(default=6.0, description="GJB420B contamination level. [1]")


class ErosionRatePublic(BaseModel):
    """An erosion rate."""

    valve_type: str
    distance_um: float = Field(description="[µm]")
    level: float = Field(description="[1]")
    erosion_rate_kg_m2_s: float = Field(description="[kg m⁻² s⁻¹]")
