"""Frequency response of a valve now and new (first harmonic of a sine test)."""

from pydantic import BaseModel, Field

from app.schemas.life import ModelInfo


class BodeTrace(BaseModel):
    """Gain and phase of current -> brake pressure at one clearance."""

    clearance_um: float = Field(description="Mean nozzle gap. [µm]")
    clearance_by_nozzle_um: list[float] = Field(
        description="Gaps of nozzle 1 and nozzle 2. [µm]"
    )
    gain_db: list[float] = Field(
        description=(
            "First-harmonic gain at each frequency, relative to the new valve's gain "
            "at the lowest frequency. [dB]"
        )
    )
    phase_deg: list[float] = Field(
        description="Phase relative to the lowest frequency's. [deg]"
    )
    bandwidth_hz: float | None = Field(
        description="-3 dB frequency (null if not reached on the grid). [Hz]"
    )
    phase_90_hz: float | None = Field(
        description="Frequency of -90° phase (null if not reached). [Hz]"
    )


class AmplitudeFigures(BaseModel):
    """-3 dB and -90° frequencies at one tabulated sine amplitude."""

    amplitude_ma: float = Field(description="Sine amplitude about the bias. [mA]")
    bandwidth_hz: float | None = Field(description="-3 dB frequency now. [Hz]")
    bandwidth_new_hz: float | None = Field(
        description="-3 dB frequency at the installed clearance. [Hz]"
    )
    phase_90_hz: float | None = Field(description="-90° frequency now. [Hz]")
    phase_90_new_hz: float | None = Field(description="-90° frequency new. [Hz]")


class FrequencyResponsePublic(BaseModel):
    """The valve's frequency response at its clearance now beside new."""

    valve_id: str
    clearance_um: float = Field(description="Mean nozzle gap now. [µm]")
    clearance_by_nozzle_um: list[float] = Field(
        description="Gaps of nozzle 1 and nozzle 2 now. [µm]"
    )
    bandwidth_hz: float | None = Field(description="-3 dB frequency now. [Hz]")
    bandwidth_new_hz: float | None = Field(
        description="-3 dB frequency at the installed clearance. [Hz]"
    )
    phase_90_hz: float | None = Field(description="-90° frequency now. [Hz]")
    phase_90_new_hz: float | None = Field(description="-90° frequency new. [Hz]")
    bias_ma: float = Field(description="Bias current of the sine test. [mA]")
    amplitude_ma: float = Field(description="Amplitude of the sine test. [mA]")
    frequencies_hz: list[float] = Field(description="Frequency grid. [Hz]")
    by_amplitude: list[AmplitudeFigures] = Field(
        description=(
            "-3 dB and -90° frequencies now and new at each tabulated amplitude "
            "(1.5, 3, 6, 12 mA): the figures are harmonic, amplitude-dependent "
            "(the linearised current -> brake pressure response of the blind "
            "cavity is zero)."
        )
    )
    now: BodeTrace
    new: BodeTrace
    model: ModelInfo
