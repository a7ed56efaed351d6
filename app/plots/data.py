"""Plot inputs: plain frozen dataclasses of sequences in API units.

The field names carry their unit, as the API's do (``clearance_um``,
``brake_pressure_mpa``, ``flight_cycles``). Nothing here knows the engine or the
database; :mod:`app.pages.valve_plots` fills them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True, slots=True)
class StepTrace:
    """One simulated pulse response.

    Attributes
    ----------
    label : str
        Legend text (e.g. ``"now, 53.9 µm"``).
    clearance_um : float
        Nozzle-flapper clearance simulated. [µm]
    t_s : sequence of float
        Time. [s]
    brake_pressure_mpa : sequence of float
        Brake pressure. [MPa]
    flapper_offset_um : sequence of float
        Flapper offset. [µm]
    final_pressure_mpa : float or None
        Pressure at the end of the pulse. [MPa]
    """

    label: str
    clearance_um: float
    t_s: Sequence[float]
    brake_pressure_mpa: Sequence[float]
    flapper_offset_um: Sequence[float]
    final_pressure_mpa: float | None = None


@dataclass(frozen=True, slots=True)
class StepResponsePlot:
    """The valve's pulse response now against the new valve's.

    Attributes
    ----------
    subject : str
        What the plot is of (``"valve BV-0001 (nfpsv-paper)"``).
    now : StepTrace or None
        The valve at its estimated clearance; None when there is no estimate.
    new : StepTrace
        The same valve type at its initial clearance.
    desired_pressure_mpa : float
        Desired (rated) brake pressure. [MPa]
    error_band_pct : float
        Steady-state error limit of the failure criterion (eq 24). [%]
    pulse_width_s : float
        Length of the current pulse. [s]
    current_ma : float
        Pulse current. [mA]
    note : str or None
        A line under the title (e.g. why ``now`` is missing).
    """

    subject: str
    now: StepTrace | None
    new: StepTrace
    desired_pressure_mpa: float
    error_band_pct: float
    pulse_width_s: float
    current_ma: float
    note: str | None = None


@dataclass(frozen=True, slots=True)
class PressureCurve:
    """A quasi-static pressure-current characteristic.

    Attributes
    ----------
    label : str
        Legend text.
    clearance_um : float
        Clearance. [µm]
    current_ma : sequence of float
        Current of the sweep. [mA]
    rising_mpa, falling_mpa : sequence of float
        Brake pressure on the rising and falling branch. [MPa]
    dead_zone_ma : float or None
        Dead zone (current where the pressure first leaves the return pressure by
        1 % of span). [mA]
    hysteresis_pct : float or None
        Hysteresis. [%]
    """

    label: str
    clearance_um: float
    current_ma: Sequence[float]
    rising_mpa: Sequence[float]
    falling_mpa: Sequence[float]
    dead_zone_ma: float | None
    hysteresis_pct: float | None


@dataclass(frozen=True, slots=True)
class PressureCurrentPlot:
    """The pressure-current curve of the valve (and the new valve's, dotted).

    Attributes
    ----------
    subject : str
        What the plot is of.
    curve : PressureCurve or None
        The valve at its estimated clearance; None when there is no estimate.
    reference : PressureCurve
        The new valve.
    note : str or None
        A line under the title.
    """

    subject: str
    curve: PressureCurve | None
    reference: PressureCurve
    note: str | None = None


@dataclass(frozen=True, slots=True, eq=False)
class SampleSeries:
    """The oil samples on the clearance history, as arrays (one entry each).

    Attributes
    ----------
    flight_cycles : ndarray
        Count at sampling. [flight cycles]
    clearance_um : ndarray
        Estimated clearance at that count. [µm]
    level : ndarray
        Erosion-law contamination level (GJB420B). [1]
    """

    flight_cycles: NDArray[np.float64]
    clearance_um: NDArray[np.float64]
    level: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.flight_cycles.size)


@dataclass(frozen=True, slots=True)
class ClearancePlot:
    """A valve's clearance history to its as-of count, with the threshold.

    Attributes
    ----------
    subject : str
        What the plot is of.
    flight_cycles : sequence of float or ndarray
        Counts of the clearance curve, non-decreasing (drawn thinned to a
        min/max envelope per pixel column when long). [flight cycles]
    clearance_um : sequence of float or ndarray
        Clearance at those counts. [µm]
    samples : SampleSeries or sequence
        The oil samples (empty: the plot says there are none).
    threshold_clearance_um : float
        Failure threshold (eq 24). [µm]
    initial_clearance_um : float
        Clearance at install. [µm]
    as_of_flight_cycles : float or None
        Count of the estimate. [flight cycles]
    clearance_p05_um, clearance_p95_um : float or None
        Uncertainty of the present clearance. [µm]
    gap_1_um, gap_2_um : sequence of float or ndarray or None
        Per-nozzle erosion: the gaps of nozzle 1 (the side a positive current
        approaches) and nozzle 2 at ``flight_cycles``, whose mean is
        ``clearance_um``; None for symmetric erosion. [µm]
    measurements : sequence of MeasurementPoint
        The valve's measurements mapped to clearance, with their intervals.
    posterior : PosteriorBand or None
        The clearance band given the measurements (None without any).
    """

    subject: str
    flight_cycles: Sequence[float] | NDArray[np.float64]
    clearance_um: Sequence[float] | NDArray[np.float64]
    samples: SampleSeries | Sequence[object]
    threshold_clearance_um: float
    initial_clearance_um: float
    as_of_flight_cycles: float | None = None
    clearance_p05_um: float | None = None
    clearance_p95_um: float | None = None
    gap_1_um: Sequence[float] | NDArray[np.float64] | None = None
    gap_2_um: Sequence[float] | NDArray[np.float64] | None = None
    measurements: Sequence[MeasurementPoint] = ()
    posterior: PosteriorBand | None = None


@dataclass(frozen=True, slots=True)
class ForecastPath:
    """A forecast clearance path from the as-of count to the threshold.

    Attributes
    ----------
    flight_cycles : sequence of float
        Counts. [flight cycles]
    clearance_um : sequence of float
        Clearance. [µm]
    """

    flight_cycles: Sequence[float]
    clearance_um: Sequence[float]


@dataclass(frozen=True, slots=True)
class RemainingLifePlot:
    """The remaining-life forecast fan.

    Attributes
    ----------
    subject : str
        What the plot is of.
    scenario : str
        Forecast scenario (``hold``, ``schedule``).
    history : ForecastPath or None
        The clearance so far (install to as-of); None without samples.
    median : ForecastPath or None
        Path reaching the threshold at the median remaining life.
    early, late : ForecastPath or None
        Paths reaching it at the p05 and p95 remaining life (the band's edges).
    threshold_clearance_um : float
        Failure threshold. [µm]
    as_of_flight_cycles : float or None
        Count the forecast starts from. [flight cycles]
    remaining_flight_cycles : int or None
        Deterministic remaining life. [flight cycles]
    remaining_p05, remaining_p50, remaining_p95 : float or None
        Quantiles of the remaining life. [flight cycles]
    failed : bool
        The threshold is already passed.
    message : str or None
        Set when there is nothing to forecast (no samples): the figure says it.
    before : FanBefore or None
        The oil-only fan (before the measurements), drawn beside this one when
        the answer uses measurements or the fleet prior.
    failure_cdf : FailureCdf or None
        The probability of failure against the count.
    clearance_band : (ForecastPath, ForecastPath) or None
        The clearance forecast's p05 and p95 edges from the as-of count (there
        they are the answer's clearance p05 and p95).
    threshold_band_um : (float, float) or None
        The threshold distribution's p05 and p95. [µm]
    today_flight_cycles : float or None
        The count today at the utilisation (None: not known). [flight cycles]
    calendar : Calendar or None
        Dates of the counts, where the utilisation is known.
    """

    subject: str
    scenario: str
    history: ForecastPath | None
    median: ForecastPath | None
    early: ForecastPath | None
    late: ForecastPath | None
    threshold_clearance_um: float
    as_of_flight_cycles: float | None = None
    remaining_flight_cycles: int | None = None
    remaining_p05: float | None = None
    remaining_p50: float | None = None
    remaining_p95: float | None = None
    failed: bool = False
    message: str | None = None
    before: FanBefore | None = None
    failure_cdf: FailureCdf | None = None
    clearance_band: tuple[ForecastPath, ForecastPath] | None = None
    threshold_band_um: tuple[float, float] | None = None
    today_flight_cycles: float | None = None
    calendar: Calendar | None = None


@dataclass(frozen=True, slots=True)
class FailureCdf:
    """The probability of failure by a count: the answer's distribution of
    the remaining life, from the as-of count.

    Attributes
    ----------
    remaining_flight_cycles : sequence of float
        Remaining cycles, increasing. [flight cycles]
    probability : sequence of float
        P(remaining <= each), non-decreasing. [1]
    source : str
        ``posterior grid`` (the answer's quantile grid) or ``quantiles`` (a
        line through the answer's probability already failed, p05, p50, p95).
    """

    remaining_flight_cycles: Sequence[float]
    probability: Sequence[float]
    source: str


@dataclass(frozen=True, slots=True)
class Calendar:
    """Dates of the valve's counts at its aircraft's utilisation.

    Attributes
    ----------
    anchor_ordinal : float
        The anchor reading's date as a proleptic Gregorian ordinal. [days]
    anchor_flight_cycles : float
        The valve's count at the anchor. [flight cycles]
    cycles_per_day : float
        [flight cycles / day]
    """

    anchor_ordinal: float
    anchor_flight_cycles: float
    cycles_per_day: float


@dataclass(frozen=True, slots=True)
class ErosionRatePlot:
    """Erosion rate against nozzle-flapper distance (Fig 11's counterpart).

    Attributes
    ----------
    subject : str
        What the plot is of (the valve type).
    distance_um : sequence of float
        Nozzle-flapper distance. [µm]
    rates_by_level : dict
        Contamination level to erosion rate at each distance. [kg/(m²·s)]
    initial_clearance_um : float
        The type's initial clearance. [µm]
    threshold_clearance_um : float or None
        The type's failure threshold. [µm]
    anchors_um : sequence of float
        Distances of the curve's anchors (marked). [µm]
    """

    subject: str
    distance_um: Sequence[float]
    rates_by_level: dict[float, Sequence[float]]
    initial_clearance_um: float
    threshold_clearance_um: float | None = None
    anchors_um: Sequence[float] = field(default_factory=tuple)


@dataclass(frozen=True, slots=True)
class ServiceLifeLevel:
    """One row of the paper's Table 4.

    Attributes
    ----------
    level : float
        Contamination level. [1]
    flight_cycles : float
        Flight cycles spent at this level. [flight cycles]
    erosion_um : float
        Erosion at this level. [µm]
    single_level_life_flight_cycles : float
        Life if this level held from new. [flight cycles]
    """

    level: float
    flight_cycles: float
    erosion_um: float
    single_level_life_flight_cycles: float


@dataclass(frozen=True, slots=True)
class ServiceLifePlot:
    """The paper's Table 4 as a stepped clearance-vs-cycles chart.

    Attributes
    ----------
    subject : str
        What the plot is of (the valve type and calculator inputs).
    initial_clearance_um : float
        Clearance when new. [µm]
    erosion_allowance_um : float
        Erosion allowed before failure. [µm]
    levels : sequence of ServiceLifeLevel
        The levels in order.
    service_life_flight_cycles : int
        The answer. [flight cycles]
    flights_per_maintenance : float
        Flights between maintenances (M). [flight cycles]
    threshold_clearance_um : float or None
        The type's failure threshold (eq 24), drawn beside the allowance. [µm]
    """

    subject: str
    initial_clearance_um: float
    erosion_allowance_um: float
    levels: Sequence[ServiceLifeLevel]
    service_life_flight_cycles: int
    flights_per_maintenance: float
    threshold_clearance_um: float | None = None


@dataclass(frozen=True, slots=True)
class BodeCurve:
    """Gain and phase of one frequency response.

    Attributes
    ----------
    label : str
        Legend text.
    clearance_um : float
        Mean nozzle gap. [µm]
    gain_db : sequence of float
        Gain relative to the new valve's at the lowest frequency. [dB]
    phase_deg : sequence of float
        Phase. [deg]
    bandwidth_hz : float or None
        -3 dB frequency. [Hz]
    phase_90_hz : float or None
        -90° frequency. [Hz]
    """

    label: str
    clearance_um: float
    gain_db: Sequence[float]
    phase_deg: Sequence[float]
    bandwidth_hz: float | None
    phase_90_hz: float | None


@dataclass(frozen=True, slots=True)
class FrequencyResponsePlot:
    """Bode plot of current -> brake pressure: the valve now beside new.

    Attributes
    ----------
    subject : str
        What the plot is of.
    frequencies_hz : sequence of float
        Frequency grid. [Hz]
    now : BodeCurve or None
        The valve at its estimated clearance; None without samples.
    new : BodeCurve
        The valve at its installed clearance.
    bias_ma, amplitude_ma : float
        The sine test. [mA]
    note : str or None
        A line under the title.
    """

    subject: str
    frequencies_hz: Sequence[float]
    now: BodeCurve | None
    new: BodeCurve
    bias_ma: float
    amplitude_ma: float
    note: str | None = None


@dataclass(frozen=True, slots=True)
class MeasurementPoint:
    """One measurement of a valve on the clearance picture.

    Attributes
    ----------
    measurement_id : str
        Its id.
    kind : str
        Its kind (``clearance_um``, ``dead_zone_ma``, ...).
    flight_cycles : float
        Count measured at. [flight cycles]
    clearance_um : float
        The clearance it indicates (a teardown: its value; a bench reading: the
        nominal type's clearance that gives it). [µm]
    clearance_p05_um, clearance_p95_um : float
        The 90 % interval of that clearance (the reading's sigma and the model's
        unit-to-unit error). [µm]
    inconsistent : bool
        Flagged by the leave-one-out check.
    """

    measurement_id: str
    kind: str
    flight_cycles: float
    clearance_um: float
    clearance_p05_um: float
    clearance_p95_um: float
    inconsistent: bool = False


@dataclass(frozen=True, slots=True)
class PosteriorBand:
    """The clearance history given the measurements.

    Attributes
    ----------
    flight_cycles : sequence of float
        Counts. [flight cycles]
    p05_um, p50_um, p95_um : sequence of float
        The band's edges and median at those counts. [µm]
    prior : str
        The factor prior (``"fleet"`` or ``"default"``).
    """

    flight_cycles: Sequence[float]
    p05_um: Sequence[float]
    p50_um: Sequence[float]
    p95_um: Sequence[float]
    prior: str = "default"


@dataclass(frozen=True, slots=True)
class FanBefore:
    """The oil-only forecast fan, for the before/after picture.

    Attributes
    ----------
    median, early, late : ForecastPath
        Paths reaching the threshold at its p50, p05 and p95 remaining life.
    remaining_p05, remaining_p50, remaining_p95 : float
        Its quantiles. [flight cycles]
    """

    median: ForecastPath
    early: ForecastPath
    late: ForecastPath
    remaining_p05: float
    remaining_p50: float
    remaining_p95: float


@dataclass(frozen=True, slots=True)
class ErosionFactorPlot:
    """A valve type's erosion-factor population.

    Attributes
    ----------
    subject : str
        What the plot is of.
    median, log_sigma : float
        The fitted population (lognormal). [1]
    median_p05, median_p95 : float
        90 % interval of its median. [1]
    default_median, default_log_sigma : float
        The model's default prior. [1]
    valve_means, valve_sds : sequence of float
        Each informing valve's evidence: mean and sd of its log factor. [1]
    valves, measurements : int
        Counts behind the fit.
    enabled : bool
        Whether it is the prior of the type's valves now.
    """

    subject: str
    median: float
    log_sigma: float
    median_p05: float
    median_p95: float
    default_median: float
    default_log_sigma: float
    valve_means: Sequence[float]
    valve_sds: Sequence[float]
    valves: int
    measurements: int
    enabled: bool
