"""Simulated responses."""

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from app.schemas.common import Identifier, WholeNumber

# At least 0.01 µm (MIN_CLEARANCE_UM): a denormal in µm is 0 m, a division by 0.
Clearance = Annotated[
    float, Field(strict=True, allow_inf_nan=False, ge=0.01, le=1000.0)
]
CurrentMa = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0.0, le=200.0)]
# At least 0.1 ms (app.prognosis.simulation.MIN_TIME_S): shorter ones divide by zero.
PulseWidth = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=1e-4, le=10.0)]
Duration = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=1e-4, le=10.0)]
Points = Annotated[int, Field(strict=True, ge=2, le=20_000), WholeNumber]


class StepResponseRequest(BaseModel):
    """A square-wave current command (the paper's 60 mA, 0.2 s pulse by default)."""

    model_config = ConfigDict(extra="forbid")

    valve_type: Identifier = Field(default="nfpsv-paper")
    clearance_um: Clearance = Field(
        default=50.0, description="Zero-position nozzle-flapper clearance. [µm]"
    )
    current_ma: CurrentMa = Field(default=60.0, description="Pulse amplitude. [mA]")
    initial_current_ma: CurrentMa = Field(
        default=0.0,
        description=(
            "Current held before the pulse (the valve settled at it from rest "
            "first) and after it; a current_ma below it is a down step, whose "
            "metrics are those of the mirrored response (its fall as rise_time_ms, "
            "its undershoot as overshoot_pct). [mA]"
        ),
    )
    pulse_width_s: PulseWidth = Field(default=0.2, description="Pulse width. [s]")
    duration_s: Duration = Field(default=0.4, description="Simulated time. [s]")
    points: Points = Field(default=401, description="Output samples (uniform in time).")


class ResponseMetrics(BaseModel):
    """Performance indices of the response (docs/model.md section 3)."""

    rise_time_ms: float | None = Field(description="10 %-90 % on the rising edge. [ms]")
    fall_time_ms: float | None = Field(
        description="90 %-10 % on the falling edge. [ms]"
    )
    overshoot_pct: float | None = Field(description="(max - final)/step. [%]")
    steady_state_error_pct: float | None = Field(
        description="(P_desired - P_b at the end of the pulse)/P_desired. [%]"
    )
    regulation_time_ms: float | None = Field(
        description="Last exit from a ±5 % band. [ms]"
    )
    final_pressure_mpa: float | None = Field(
        description="At the end of the pulse. [MPa]"
    )
    flapper_peak_um: float | None = Field(description="[µm]")
    flapper_steady_um: float | None = Field(description="[µm]")


class StepResponsePublic(BaseModel):
    """A simulated response."""

    valve_type: str
    clearance_um: float = Field(description="[µm]")
    clearance_by_nozzle_um: list[float] | None = Field(
        default=None,
        description=(
            "A per-nozzle valve's gaps of nozzle 1 and nozzle 2, simulated (their "
            "mean is clearance_um); null when one clearance was simulated. [µm]"
        ),
    )
    t_s: list[float] = Field(description="[s]")
    current_ma: list[float] = Field(description="[mA]")
    brake_pressure_mpa: list[float] = Field(description="[MPa]")
    flapper_offset_um: list[float] = Field(description="[µm]")
    spool_displacement_um: list[float] = Field(description="[µm]")
    metrics: ResponseMetrics


class PressureCurrentRequest(BaseModel):
    """The static pressure-current characteristic (rising and falling sweep)."""

    model_config = ConfigDict(extra="forbid")

    valve_type: Identifier = Field(default="nfpsv-paper")
    clearance_um: Clearance = Field(default=50.0, description="[µm]")
    max_current_ma: Annotated[
        float, Field(strict=True, allow_inf_nan=False, ge=1e-3, le=200.0)
    ] = Field(default=60.0, description="Top of the sweep (at least 0.001). [mA]")
    points: Annotated[int, Field(strict=True, ge=3, le=2001), WholeNumber] = Field(
        default=121, description="Currents per branch."
    )


class PressureCurrentPublic(BaseModel):
    """The static characteristic and its indices."""

    valve_type: str
    clearance_um: float = Field(description="[µm]")
    clearance_by_nozzle_um: list[float] | None = Field(
        default=None,
        description=(
            "A per-nozzle valve's gaps of nozzle 1 and nozzle 2, simulated (their "
            "mean is clearance_um); null when one clearance was simulated. [µm]"
        ),
    )
    current_ma: list[float] = Field(description="[mA]")
    brake_pressure_rising_mpa: list[float] = Field(description="[MPa]")
    brake_pressure_falling_mpa: list[float] = Field(description="[MPa]")
    dead_zone_ma: float | None = Field(description="[mA]")
    hysteresis_pct: float | None = Field(description="[%]")
    linearity_pct: float | None = Field(description="[%]")
