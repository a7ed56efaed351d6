"""A valve type's erosion-factor population (fleet learning)."""

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool


class ErosionFactorPublic(BaseModel):
    """The population of the erosion-rate factor of a type's valves.

    ``ln f ~ N(ln median, log_sigma²)``, fitted from every valve of the type with
    consistent measurements (valves removed for cause left out, confirmed failures
    counted as failure-time data), shrunk to the model's default (median 1,
    log-sigma 0.35) when few valves inform it.
    """

    type_id: str
    median: float = Field(description="Population median of the factor. [1]")
    log_sigma: float = Field(description="Population log-standard deviation. [1]")
    median_p05: float = Field(description="90 % interval of the median, low. [1]")
    median_p95: float = Field(description="90 % interval of the median, high. [1]")
    log_sigma_p05: float = Field(description="90 % interval of log_sigma, low. [1]")
    log_sigma_p95: float = Field(description="90 % interval of log_sigma, high. [1]")
    factor_p05: float = Field(
        description="5 % quantile of a valve's factor under the population. [1]"
    )
    factor_p95: float = Field(
        description="95 % quantile of a valve's factor under the population. [1]"
    )
    valves: int = Field(description="Valves that inform the fit. [1]")
    measurements: int = Field(
        description="Their measurements used (inconsistent ones left out). [1]"
    )
    excluded_valves: int = Field(
        description="Valves with evidence left out (removed for cause). [1]"
    )
    updated_at: datetime | None = Field(
        description="When the population was last refitted (null: never)."
    )
    enabled: bool = Field(
        description="Whether it is the prior of every valve of the type now."
    )
    switch: Literal["default", "on", "off"] = Field(
        description="'default': on once min_valves valves inform it; 'on'/'off': "
        "set by an admin (PATCH)."
    )
    prior: Literal["fleet", "default"] = Field(
        description="The prior the type's valves use now (their basis.prior)."
    )
    min_valves: int = Field(description="Valves from which the default is on. [1]")
    default_median: float = Field(description="The model's default median. [1]")
    default_log_sigma: float = Field(description="The model's default. [1]")
    revision: int = Field(
        description="Grows with every refit and every switch change (answers "
        "memoised for an older revision are recomputed)."
    )


class ErosionFactorSwitch(BaseModel):
    """Turn a type's fleet prior on or off, or back to the default."""

    model_config = ConfigDict(extra="forbid")

    enabled: StrictBool | None = Field(
        description="true: on; false: off (the model's default prior); null: the "
        "default (on once min_valves valves inform it)."
    )
