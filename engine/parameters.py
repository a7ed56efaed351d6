"""Parameters of a nozzle-flapper pressure servo valve, in SI.

Every parameter set is a tree of frozen, slotted dataclasses. They are never mutated:
a variant is made with :func:`dataclasses.replace` or :func:`with_overrides`, and
because they are hashable they key the per-valve-type caches of the engine
(threshold, erosion-rate table, dynamic erosion rate).

Each field states its unit and its *status*:

- **Table 1**: the paper's Table 1 value, unchanged.
- **unit-corrected**: a Table 1 value whose printed unit cannot be right.
- **derived**: computed from other values (the derivation is given).
- **calibrated**: not in the paper (or wrong there), fitted by
  :mod:`engine.calibration` to a named target of ``docs/model.md``.
- **assumed**: not in the paper, a typical value.

References
----------
.. [1] Paper: "Research on the Dynamic Erosion Wear Characteristics of a Nozzle Flapper
   Pressure Servo Valve Used in Aircraft Brake System", Table 1 and eqs 1-27.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from engine.exceptions import InputRangeError
from engine.units import MEGAPASCAL, MICROMETRE, MILLIAMPERE, MILLILITRE, MILLISECOND

__all__ = [
    "INFLUENTIAL_PARAMETERS",
    "NO_ACCEPTANCE_TEST",
    "PAPER_VALVE",
    "PARAMETER_RANGES",
    "PRESETS",
    "STEEL_VALVE",
    "AcceptanceTest",
    "BrakeCavity",
    "Oil",
    "ParameterRange",
    "PilotStage",
    "Spool",
    "Supply",
    "TorqueMotor",
    "UnitTolerances",
    "ValveType",
    "Wear",
    "check_parameters",
    "fixed_orifice_conductance_from_flow_gain",
    "get_preset",
    "override_names",
    "with_overrides",
]


@dataclass(frozen=True, slots=True)
class TorqueMotor:
    """Torque motor and armature-flapper assembly (eqs 1-3).

    Attributes
    ----------
    torque_constant : float
        Middle-position electromagnetic torque coefficient, paper :math:`K_t`.
        Calibrated (Table 1's 1.06 puts the flapper at 34 µm and saturates the output
        far below 60 mA); fitted so that the static characteristic gives 21 MPa at
        60 mA. [N m A⁻¹]
    magnetic_stiffness : float
        Electromagnetic spring stiffness, paper :math:`K_m`. Calibrated (Table 1: 11.4)
        together with ``flow_force_sign`` to the 61 µm failure threshold.
        [N m rad⁻¹]
    armature_inertia : float
        Moment of inertia of the armature assembly, paper :math:`J_a`. Table 1.
        [kg m²]
    armature_damping : float
        Viscous damping of the armature assembly, paper :math:`B_a`. Calibrated
        (Table 1's 7e-5 gives a damping ratio near 0.02); fitted to the flapper
        response of Fig 12. [N m s rad⁻¹]
    spring_tube_stiffness : float
        Stiffness of the spring tube, paper :math:`K_a`. Table 1. [N m rad⁻¹]
    flow_force_sign : float
        Sign :math:`s_f` of the flow-force stiffness term of eq 3,
        :math:`T_L = r A_p P_p - s_f K_f \\theta`: +1 reads eq 3 literally
        (de-centring), -1 is the centring reading. The paper is ambiguous. [1]
    spool_feedback_stiffness : float
        Torque on the armature per metre of spool travel, :math:`K_w`, of a
        feedback spring between flapper and spool: :math:`T_w = -K_w x_v`.
        Not in the paper (eqs 1-10 have no spool-position feedback; 0 keeps
        them). It closes the inner spool-position loop of two-stage servo
        valves, without which the spool integrates the pilot flow and the
        brake-pressure loop rings (docs/model.md, "Mid-range steps").
        [N m m⁻¹]
    """

    # Calibrated values below: output of `valve-life calibrate` (engine.calibration,
    # default targets = docs/calibration-targets.toml), run from the preset of the
    # time (itself fitted from the spec's second parameter set); `valve-life
    # calibrate` from these values returns them unchanged (tests/engine/
    # test_calibration.py). See docs/model.md section 5.
    torque_constant: float = 0.457982
    magnetic_stiffness: float = 0.100000
    armature_inertia: float = 1.2e-7
    armature_damping: float = 2.60000e-3
    spring_tube_stiffness: float = 20.85
    flow_force_sign: float = 1.0
    spool_feedback_stiffness: float = 0.0


@dataclass(frozen=True, slots=True)
class PilotStage:
    """Nozzle-flapper amplifier (eqs 4-6, 19-23).

    Attributes
    ----------
    flapper_length : float
        Distance from the flapper tip to its rotation centre, paper :math:`r`.
        Table 1. [m]
    nozzle_area : float
        Area of the nozzle hole, paper :math:`A_p`. Table 1. The nozzle diameter
        :math:`d_N = \\sqrt{4 A_p / \\pi}` (0.600 mm) is derived from it. [m²]
    nozzle_discharge_coefficient : float
        Flow coefficient of the nozzle-flapper curtain, paper :math:`C_p`. Table 1. [1]
    initial_clearance : float
        Zero-position nozzle-flapper clearance of a new valve, paper :math:`x'_{d0}`.
        Table 1. [m]
    flow_gain : float
        Flow gain of the linearised amplifier at the initial clearance, paper
        :math:`k_{qp}` (eq 5). Table 1. [m³ s⁻¹ m⁻¹]
    fixed_orifice_conductance : float
        Discharge coefficient times area of each fixed (inlet) orifice,
        :math:`C_j A_j`. Derived from ``flow_gain`` with the dimensionally correct
        eq 21 (:func:`fixed_orifice_conductance_from_flow_gain`): 2.51e-8 m², a
        0.20 mm orifice at :math:`C_j = 0.8`. It does not wear. [m²]
    end_chamber_volume : float
        Volume of one spool end chamber at the spool's zero position, paper
        :math:`V_p`. Table 1. [m³]
    contact_stiffness : float
        Stiffness of the penalty that stops the flapper when it touches a nozzle
        (``|x_d| > x_d0``). Assumed (stiff compared with the spring tube). [N m⁻¹]
    contact_damping : float
        Damping of the flapper-nozzle contact penalty. Assumed. [N s m⁻¹]
    """

    flapper_length: float = 0.017
    nozzle_area: float = 2.83e-7
    nozzle_discharge_coefficient: float = 0.7
    initial_clearance: float = 50.0 * MICROMETRE
    flow_gain: float = 9.2e-2
    fixed_orifice_conductance: float = 2.515e-8
    end_chamber_volume: float = 4.28e-8
    contact_stiffness: float = 1.0e7
    contact_damping: float = 50.0

    @property
    def nozzle_diameter(self) -> float:
        """Nozzle diameter :math:`d_N = \\sqrt{4 A_p/\\pi}`. Derived. [m]"""
        return math.sqrt(4.0 * self.nozzle_area / math.pi)


@dataclass(frozen=True, slots=True)
class Spool:
    """Pressure-control spool (second stage, eqs 6-9).

    Attributes
    ----------
    control_area : float
        Sectional area of each control (end) chamber, paper :math:`A_v`. Table 1. [m²]
    feedback_area : float
        Sectional area of the pressure-feedback chamber, paper :math:`A_f`. Table 1.
        [m²]
    mass : float
        Mass of the spool, paper :math:`m_v`. Table 1. [kg]
    damping : float
        Viscous damping of spool and load, paper :math:`B_v`. Table 1. [N s m⁻¹]
    spring_stiffness : float
        Return-spring stiffness, paper :math:`k_h`. Unit-corrected: Table 1 prints
        20.6 N/m; only 20.6 N/mm is physical. [N m⁻¹]
    flow_force_stiffness : float
        Steady flow-force stiffness, paper :math:`k_s`. Unit-corrected like
        ``spring_stiffness`` (2.58 N/mm). [N m⁻¹]
    friction_force : float
        Friction from contamination stagnation, paper :math:`F_f`. Table 1 (0). [N]
    friction_velocity : float
        Velocity scale :math:`v_0` of the smooth friction law
        :math:`F_f \\tanh(v/v_0)`. Assumed. [m s⁻¹]
    spring_preload : float
        Return-spring preload :math:`F_0`, closing the supply edge at zero current.
        Calibrated to the 3.2 mA dead zone (Table 2). [N]
    overlap : float
        Overlap :math:`x_0` of each metering edge (eq 9). Calibrated to the 2 %
        hysteresis (Table 2): :math:`2 k x_0 / A_f \\approx 2\\,\\%` of 21 MPa. [m]
    stroke_positive : float
        Stop on the supply-opening side, :math:`x_v^+`. Calibrated to the 44 ms rise
        time (Table 2). [m]
    stroke_negative : float
        Stop on the return-opening side, :math:`x_v^-` (a positive number).
        Calibrated to the 45 ms fall time (Table 2). [m]
    area_gradient : float
        Area gradient of the metering edges, paper :math:`W`. Table 1. [m]
    discharge_coefficient : float
        Flow coefficient of the metering edges, paper :math:`C_v`. Assumed (0.61, not
        in the paper). [1]
    stop_stiffness : float
        Stiffness of the stroke-stop penalty. Assumed. [N m⁻¹]
    stop_damping : float
        Damping of the stroke-stop penalty. Assumed. [N s m⁻¹]
    """

    control_area: float = 2.87e-5
    feedback_area: float = 3.74e-6
    mass: float = 0.004
    damping: float = 50.0
    spring_stiffness: float = 20.6e3
    flow_force_stiffness: float = 2.58e3
    friction_force: float = 0.0
    friction_velocity: float = 1.0e-4
    # Calibrated values: output of `valve-life calibrate` (see TorqueMotor).
    spring_preload: float = 2.51102
    overlap: float = 33.8724 * MICROMETRE
    stroke_positive: float = 114.138 * MICROMETRE
    stroke_negative: float = 112.330 * MICROMETRE
    area_gradient: float = 3.5e-3
    discharge_coefficient: float = 0.61
    stop_stiffness: float = 1.0e8
    stop_damping: float = 200.0


@dataclass(frozen=True, slots=True)
class BrakeCavity:
    """Blind brake cavity, the valve's load (eq 10).

    Attributes
    ----------
    volume : float
        Volume of the brake cavity and its line, paper :math:`V_t`. Table 1
        (400 mL). [m³]
    """

    volume: float = 400.0 * MILLILITRE


@dataclass(frozen=True, slots=True)
class Oil:
    """Hydraulic oil.

    Attributes
    ----------
    density : float
        Oil density, paper :math:`\\rho`. Table 1. [kg m⁻³]
    bulk_modulus : float
        Effective bulk modulus, paper :math:`E_y`. Table 1. [Pa]
    viscosity : float
        Dynamic viscosity, sec 4.1.2 (0.0123 Pa s). [Pa s]
    """

    density: float = 1070.0
    bulk_modulus: float = 7.0e9
    viscosity: float = 0.0123


@dataclass(frozen=True, slots=True)
class Supply:
    """Hydraulic supply and the valve's rating.

    Attributes
    ----------
    supply_pressure : float
        Supply pressure :math:`P_h` feeding the pilot stage and the spool's supply
        edge. Table 1 (21 MPa). [Pa]
    return_pressure : float
        Return pressure :math:`P_r`. Table 1 (0.5 MPa). [Pa]
    rated_current : float
        Rated coil current, the paper's 60 mA command. [A]
    rated_pressure : float
        Desired brake pressure at the rated current (21 MPa), the reference of the
        steady-state error and the percentages of the static curve. [Pa]
    """

    supply_pressure: float = 21.0 * MEGAPASCAL
    return_pressure: float = 0.5 * MEGAPASCAL
    rated_current: float = 60.0 * MILLIAMPERE
    rated_pressure: float = 21.0 * MEGAPASCAL


@dataclass(frozen=True, slots=True)
class Wear:
    """Erosion and service-life settings of a valve type (eqs 19, 25-27).

    Attributes
    ----------
    eroded_density : float
        Density :math:`\\rho_e` of the eroded flapper material, which converts a
        mass erosion rate into a depth rate. The paper used the oil's 1070 kg/m³
        (it reproduces Table 4); a steel flapper is 7850 kg/m³. [kg m⁻³]
    erosion_time_per_flight : float
        Erosion time :math:`T_0` of one flight cycle. The paper's Table 4 uses 120 s
        (its text says 20 min). [s]
    failure_threshold : float or None
        Fixed failure clearance. ``None`` (default): computed from the dynamics by
        eq 24 (:mod:`engine.threshold`). [m]
    erosion_curve_distances : tuple of float or None
        Nozzle-flapper distances of a user erosion-rate curve (CFD or test data),
        increasing. ``None``: the calibrated curve of :mod:`engine.erosion`. [m]
    erosion_curve_rates : tuple of float or None
        Erosion rates at ``erosion_curve_distances`` at contamination level 6.
        [kg m⁻² s⁻¹]
    erosion : {"symmetric", "per_nozzle"}
        ``"symmetric"`` (default, the paper): both nozzle gaps grow at the
        approached face's dynamic rate. ``"per_nozzle"``: each gap grows at its
        own face's dynamic rate under the duty (:mod:`engine.duty`), so a
        unipolar current wears one side faster.
    duty_names : tuple of str or None
        Names of the duty segments of one flight cycle (taxi, landing braking,
        ...). ``None`` (default): one segment, the rated current held for
        ``erosion_time_per_flight`` (the paper's duty).
    duty_currents : tuple of float or None
        Coil current of each duty segment, ``|i| <= 10 x rated``. [A]
    duty_times : tuple of float or None
        Pressurised time of each duty segment per flight cycle, > 0. [s]
    """

    eroded_density: float = 1070.0
    erosion_time_per_flight: float = 120.0
    failure_threshold: float | None = None
    erosion_curve_distances: tuple[float, ...] | None = None
    erosion_curve_rates: tuple[float, ...] | None = None
    erosion: str = "symmetric"
    duty_names: tuple[str, ...] | None = None
    duty_currents: tuple[float, ...] | None = None
    duty_times: tuple[float, ...] | None = None


INFLUENTIAL_PARAMETERS = (
    "torque_motor.torque_constant",
    "torque_motor.spring_tube_stiffness",
    "pilot.fixed_orifice_conductance",
    "pilot.nozzle_area",
    "pilot.nozzle_discharge_coefficient",
    "pilot.flapper_length",
    "spool.feedback_area",
    "spool.control_area",
    "spool.spring_stiffness",
)
"""The nine parameters whose ±5 % moves the eq 24 threshold of ``nfpsv-paper``.

Measured one at a time (model.md section 7): ``K_t`` 4.9 µm, ``A_f`` 4.7 µm,
``K_a`` 4.3 µm, ``C_jA_j`` 4.1 µm, ``A_p`` 3.5 µm, ``A_v`` 2.4 µm, ``r`` 1.4 µm,
``C_p`` 1.3 µm, ``k_h`` 0.16 µm; every other parameter moves it by less.
"""


@dataclass(frozen=True, slots=True)
class UnitTolerances:
    """Unit-to-unit manufacturing tolerances of a valve type (eq 24 spread).

    Each valve of a type is built within these tolerances; the threshold
    distribution (:mod:`engine.threshold_distribution`) draws one set per valve.

    Attributes
    ----------
    parameters : tuple of str
        Dotted parameter names (:func:`override_names`) that vary from unit to
        unit. Default: the nine that move the eq 24 threshold by more than 0.1 µm
        at ±5 % on ``nfpsv-paper`` (model.md section 7).
    relative : float
        Half-width of every tolerance as a fraction of the nominal value
        (default 0.05: ±5 %), 0 <= relative < 0.5. [1]
    shape : str
        ``"uniform"`` (default): each parameter uniform within
        ``nominal * (1 ± relative)``, the drawing tolerance read as hard limits
        with no process data; ``"normal"``: normal with standard deviation
        ``relative / 2`` (a ±2 sigma tolerance), truncated at ±3 sigma.

    Raises
    ------
    InputRangeError
        On an unknown parameter name, a relative tolerance out of range or an
        unknown shape.
    """

    parameters: tuple[str, ...] = INFLUENTIAL_PARAMETERS
    relative: float = 0.05
    shape: str = "uniform"

    def __post_init__(self) -> None:
        classes = {
            "torque_motor": TorqueMotor,
            "pilot": PilotStage,
            "spool": Spool,
            "brake": BrakeCavity,
            "oil": Oil,
            "supply": Supply,
        }
        names = {
            f"{c}.{f.name}" for c, k in classes.items() for f in dataclasses.fields(k)
        }
        for p in self.parameters:
            if p not in names or p.endswith("_sign"):
                raise InputRangeError(
                    "tolerances.parameters", p, "numeric parameter names"
                )
        r = self.relative
        if isinstance(r, bool) or not isinstance(r, int | float):
            raise InputRangeError("tolerances.relative", r, "0 <= relative < 0.5")
        if not (math.isfinite(r) and 0.0 <= r < 0.5):
            raise InputRangeError("tolerances.relative", r, "0 <= relative < 0.5")
        if self.shape not in ("uniform", "normal"):
            raise InputRangeError(
                "tolerances.shape", self.shape, "'uniform' or 'normal'"
            )


@dataclass(frozen=True, slots=True)
class AcceptanceTest:
    """The factory's acceptance test of a new unit, at the install clearance.

    A unit is built within the type's :class:`UnitTolerances`; it is fitted only
    if it passes this test, made at the type's initial clearance with its own
    parameters. The threshold distribution, the measurement tables and every
    Monte Carlo draw are of units that pass (:mod:`engine.acceptance`). A limit
    of ``None`` is not tested.

    Attributes
    ----------
    brake_pressure_fraction : float or None
        Least settled brake pressure at the rated current, as a fraction of the
        rated pressure (default 0.98: eq 24's 2 % steady-state error; Table 2
        gives 0 %). [1]
    rise_time_min, rise_time_max : float or None
        Window of the 10-90 % rise time of the rated-current step (default
        39.6-48.4 ms: Table 2's 44 ms within the paper's own 10 %). [s]
    regulation_time_max : float or None
        Longest regulation time (±5 % band) of the rated-current step (default
        None: Table 2 gives none). [s]
    dead_zone_max : float or None
        Largest dead zone of the rising pressure-current characteristic (default
        3.85 mA: Table 2's bench 3.5 mA plus 10 %). [A]
    quiescent_flow_relative : float or None
        Largest relative departure of the pilot's null-current flow from the
        nominal type's at the install clearance and rated supply (default 0.10,
        a stated choice: Table 2 gives no flow). [1]

    Raises
    ------
    InputRangeError
        On a limit that is not a finite positive number (or None), or a rise
        time window whose ends are reversed.
    """

    brake_pressure_fraction: float | None = 0.98
    rise_time_min: float | None = 39.6 * MILLISECOND
    rise_time_max: float | None = 48.4 * MILLISECOND
    regulation_time_max: float | None = None
    dead_zone_max: float | None = 3.85 * MILLIAMPERE
    quiescent_flow_relative: float | None = 0.10

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise InputRangeError(f"acceptance.{f.name}", v, "a number or None")
            if not (math.isfinite(v) and v > 0.0):
                raise InputRangeError(f"acceptance.{f.name}", v, "a number > 0 or None")
        lo, hi = self.rise_time_min, self.rise_time_max
        if lo is not None and hi is not None and lo >= hi:
            raise InputRangeError(
                "acceptance.rise_time_min", lo, f"below rise_time_max ({hi:g} s)"
            )
        if (
            self.brake_pressure_fraction is not None
            and self.brake_pressure_fraction > 1
        ):
            raise InputRangeError(
                "acceptance.brake_pressure_fraction",
                self.brake_pressure_fraction,
                "a fraction of the rated pressure <= 1",
            )

    @property
    def tested(self) -> bool:
        """Whether any limit is set."""
        return any(getattr(self, f.name) is not None for f in dataclasses.fields(self))


NO_ACCEPTANCE_TEST = AcceptanceTest(None, None, None, None, None, None)
"""An acceptance test that tests nothing (every unit within tolerance is fitted)."""


@dataclass(frozen=True, slots=True)
class ValveType:
    """A complete, immutable valve-type parameter set.

    Attributes
    ----------
    name : str
        Identifier of the type (``"nfpsv-paper"``).
    description : str
        One line for people.
    torque_motor : TorqueMotor
        Torque motor and armature-flapper assembly (eqs 1-3).
    pilot : PilotStage
        Nozzle-flapper amplifier (eqs 4-6, 19-23).
    spool : Spool
        Pressure-control spool (eqs 6-9).
    brake : BrakeCavity
        Brake cavity, the valve's load (eq 10).
    oil : Oil
        Hydraulic oil.
    supply : Supply
        Hydraulic supply and the valve's rating.
    wear : Wear
        Erosion and service-life settings (eqs 19, 25-27).
    tolerances : UnitTolerances
        Unit-to-unit tolerances of the type (the spread of eq 24's threshold).
    acceptance : AcceptanceTest
        The factory's acceptance test of a new unit (which units are fitted).
    """

    name: str
    description: str = ""
    torque_motor: TorqueMotor = field(default_factory=TorqueMotor)
    pilot: PilotStage = field(default_factory=PilotStage)
    spool: Spool = field(default_factory=Spool)
    brake: BrakeCavity = field(default_factory=BrakeCavity)
    oil: Oil = field(default_factory=Oil)
    supply: Supply = field(default_factory=Supply)
    wear: Wear = field(default_factory=Wear)
    tolerances: UnitTolerances = field(default_factory=UnitTolerances)
    acceptance: AcceptanceTest = field(default_factory=AcceptanceTest)


def fixed_orifice_conductance_from_flow_gain(
    flow_gain: float,
    nozzle_diameter: float,
    discharge_coefficient: float,
    clearance: float,
    pressure_drop: float,
    density: float,
) -> float:
    """Fixed-orifice conductance :math:`C_j A_j` implied by a flow gain (eqs 21, 23).

    Parameters
    ----------
    flow_gain : float
        Flow gain :math:`k_{qp}` of the amplifier at ``clearance``. [m³ s⁻¹ m⁻¹]
    nozzle_diameter : float
        Nozzle diameter :math:`d_N`. [m]
    discharge_coefficient : float
        Nozzle-flapper flow coefficient :math:`C_p`. [1]
    clearance : float
        Zero-position clearance :math:`x_{d0}` at which ``flow_gain`` holds. [m]
    pressure_drop : float
        Supply minus return pressure, :math:`P_h - P_r`. [Pa]
    density : float
        Oil density. [kg m⁻³]

    Returns
    -------
    float
        :math:`C_j A_j`. [m²]

    Raises
    ------
    InputRangeError
        If ``flow_gain`` is not below the gain of an infinitely stiff fixed orifice.

    Notes
    -----
    The dimensionally correct eq 21 is

    .. math:: k_{qp} = C_p \\pi d_N \\sqrt{\\frac{2 (P_h - P_r)}{\\rho (1 + a^2)}},
       \\qquad a = \\frac{C_p \\pi d_N x_{d0}}{C_j A_j} \\quad (23),

    so :math:`a = \\sqrt{(k_{qp,max}/k_{qp})^2 - 1}` and
    :math:`C_j A_j = C_p \\pi d_N x_{d0} / a`.
    """
    gain_max = discharge_coefficient * math.pi * nozzle_diameter
    gain_max *= math.sqrt(2.0 * pressure_drop / density)
    if not 0.0 < flow_gain < gain_max:
        raise InputRangeError("flow_gain", flow_gain, f"0 < flow_gain < {gain_max:.4g}")
    ratio = math.sqrt((gain_max / flow_gain) ** 2 - 1.0)
    return discharge_coefficient * math.pi * nozzle_diameter * clearance / ratio


PAPER_VALVE = ValveType(
    name="nfpsv-paper",
    description=(
        "The paper's valve (Table 1, unit-corrected and calibrated); wear settings "
        "reproduce Table 4 (eroded density 1070 kg/m3, 120 s of erosion per flight). "
        "It keeps what reproduces the paper: the magnetic stiffness on its 0.1 N m/rad "
        "lower bound, the armature damping on its cap, and eqs 1-10 as printed "
        "(no spool feedback), so its mid-range steps ring; start a fleet from "
        "nfpsv-steel."
    ),
)
"""The paper's valve: reproduces Table 2, the 61 µm threshold and Table 4."""

STEEL_DUTY_NAMES = (
    "pressurised idle",
    "taxi braking",
    "landing braking",
    "parking brake",
)
"""Segments of the ``nfpsv-steel`` duty (see :data:`STEEL_VALVE`)."""

STEEL_VALVE = dataclasses.replace(
    PAPER_VALVE,
    name="nfpsv-steel",
    description=(
        "Physically consistent preset: Table 1's magnetic stiffness (11.4 N m/rad) "
        "with the centring flow-force reading of eq 3, an underdamped armature "
        "(damping ratio about 0.5), a spool feedback spring (35 N m/m) so that "
        "mid-range steps settle without ringing, calibrated to Table 2 and 61 um; "
        "steel flapper "
        "(7850 kg/m3), 20 min pressurised per flight (the mission profile, Fig 18) "
        "split into a typical duty, and per-nozzle (one-sided) erosion."
    ),
    # Output of `valve-life calibrate` (engine.calibration) fitting STEEL_PARAMETERS
    # to the default targets from this preset: it returns them unchanged
    # (tests/engine/test_calibration.py). Not fitted: magnetic_stiffness (Table 1),
    # flow_force_sign (the reading under which Table 1's K_m meets Table 2 and
    # 61 um), armature_damping (assumed; the fit would drive it to any cap, see
    # docs/model.md section 5), spool_feedback_stiffness (assumed: the spring that
    # damps the mid-range steps, docs/model.md "Mid-range steps").
    torque_motor=TorqueMotor(
        torque_constant=0.418307,
        magnetic_stiffness=11.4,
        armature_damping=1.9e-3,
        flow_force_sign=-1.0,
        spool_feedback_stiffness=35.0,
    ),
    spool=dataclasses.replace(
        PAPER_VALVE.spool,
        spring_preload=2.76012,
        overlap=5.30111 * MICROMETRE,
        stroke_positive=85.6384 * MICROMETRE,
        stroke_negative=83.8477 * MICROMETRE,
    ),
    wear=Wear(
        eroded_density=7850.0,
        erosion_time_per_flight=1200.0,
        erosion="per_nozzle",
        duty_names=STEEL_DUTY_NAMES,
        duty_currents=(0.0, 15.0 * MILLIAMPERE, 30.0 * MILLIAMPERE, 60.0 * MILLIAMPERE),
        duty_times=(870.0, 150.0, 60.0, 120.0),
    ),
)
"""Physically consistent preset (model.md section 5).

Table 1's :math:`K_m` = 11.4 N m/rad with the centring reading of eq 3
(:math:`s_f = -1`), :math:`B_a` = 1.9e-3 N m s/rad (damping ratio about 0.5 with
the armature's 29 N m/rad: Fig 12's flapper fluctuates before it settles), a spool
feedback spring :math:`K_w` = 35 N m/m (not in the paper: without it the spool
integrates the pilot flow and mid-range steps ring, damping ratio 0.09), and
:math:`K_t, F_0, x_0, x_v^\\pm` fitted inside their physical ranges to Table 2
and the 61 µm threshold; steel flapper; per-nozzle erosion under a typical duty.

The duty of one flight cycle (20 min pressurised in all, the paper's Fig 18
mission profile; the segment split is valve-life's assumption, documented in
``docs/model.md``, "Duty profile"): pressurised idle at 0 mA for 870 s (system
pressurised, brakes released: before pushback, taxi without braking, after
landing), taxi braking at 15 mA (about 4 MPa, light snubs) for 150 s, landing
braking at 30 mA (about 10 MPa, a medium autobrake stop) for 60 s, parking brake
held through the servo valve at the rated 60 mA (21 MPa) for 120 s.
"""

PRESETS: Mapping[str, ValveType] = MappingProxyType(
    {v.name: v for v in (PAPER_VALVE, STEEL_VALVE)}
)
"""Read-only mapping of preset name to :class:`ValveType`."""

_COMPONENTS = ("torque_motor", "pilot", "spool", "brake", "oil", "supply", "wear")


def get_preset(name: str) -> ValveType:
    """Return the preset valve type called ``name``.

    Parameters
    ----------
    name : str
        Preset name, one of :data:`PRESETS`.

    Returns
    -------
    ValveType
        The preset.

    Raises
    ------
    InputRangeError
        If there is no such preset.
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise InputRangeError("name", name, f"one of {sorted(PRESETS)}") from None


def override_names() -> tuple[str, ...]:
    """List the dotted parameter names that :func:`with_overrides` accepts.

    Returns
    -------
    tuple of str
        Names such as ``"spool.overlap"``, in declaration order.
    """
    classes: dict[str, type] = {
        "torque_motor": TorqueMotor,
        "pilot": PilotStage,
        "spool": Spool,
        "brake": BrakeCavity,
        "oil": Oil,
        "supply": Supply,
        "wear": Wear,
    }
    names = []
    for component in _COMPONENTS:
        for f in dataclasses.fields(classes[component]):
            names.append(f"{component}.{f.name}")
    return tuple(names)


WEAR_SETTINGS = frozenset(
    {"wear.erosion", "wear.duty_names", "wear.duty_currents", "wear.duty_times"}
)
"""Wear fields that are settings of a type (text, or one value per duty segment),
not numbers: :func:`with_overrides` refuses them."""


def with_overrides(
    base: ValveType,
    overrides: Mapping[str, float | None],
    *,
    name: str | None = None,
    description: str | None = None,
) -> ValveType:
    """Make a new valve type from ``base`` with some parameters replaced.

    Parameters
    ----------
    base : ValveType
        The type to start from; it is not modified.
    overrides : mapping of str to float or None
        Dotted parameter names (see :func:`override_names`) to new SI values.
        ``None`` is allowed only for optional fields (``wear.failure_threshold``).
    name : str, optional
        Name of the new type (default: the base's name).
    description : str, optional
        Description of the new type (default: the base's).

    Returns
    -------
    ValveType
        The new parameter set.

    Raises
    ------
    InputRangeError
        If a name is unknown, a value is not a finite number or outside its
        physical range (:data:`PARAMETER_RANGES`), or a cross-check of
        :func:`check_parameters` fails; the error names the parameter, the range
        and its reason.

    Notes
    -----
    ``pilot.flow_gain`` (Table 1's :math:`k_{qp}`) is not used by the model
    directly: overriding it re-derives ``pilot.fixed_orifice_conductance``
    (:func:`fixed_orifice_conductance_from_flow_gain`, eq 21) at the new type's
    nozzle, initial clearance, pressure drop and density, so it takes effect.
    Overriding both is refused.
    """
    changes: dict[str, dict[str, object]] = {}
    allowed = override_names()
    for key, value in overrides.items():
        if key not in allowed:
            raise InputRangeError(
                "overrides", key, "a parameter name such as 'spool.overlap'"
            )
        component, attr = key.split(".", 1)
        if key in WEAR_SETTINGS:
            raise InputRangeError(
                key, value, "no number: the erosion mode and duty are set per type"
            )
        if value is None:
            if key != "wear.failure_threshold":
                raise InputRangeError(key, value, "a finite number")
        elif isinstance(value, bool) or not isinstance(value, int | float):
            raise InputRangeError(key, value, "a finite number")
        elif not math.isfinite(value):
            raise InputRangeError(key, value, "a finite number")
        changes.setdefault(component, {})[attr] = (
            float(value) if value is not None else None
        )
    if "pilot.flow_gain" in overrides:
        if "pilot.fixed_orifice_conductance" in overrides:
            raise InputRangeError(
                "pilot.flow_gain",
                overrides["pilot.flow_gain"],
                "either pilot.flow_gain or pilot.fixed_orifice_conductance, not "
                "both: the model uses C_jA_j, which the flow gain determines (eq 21)",
            )
    new = base
    for component, attrs in changes.items():
        new = dataclasses.replace(
            new, **{component: dataclasses.replace(getattr(new, component), **attrs)}
        )
    if "pilot.flow_gain" in overrides:
        # the model's pilot uses C_jA_j; a flow gain takes effect through eq 21 at the
        # type's (possibly overridden) nozzle, clearance, pressures and density
        gain = PARAMETER_RANGES["pilot.flow_gain"]
        value = new.pilot.flow_gain
        if not gain.contains(value):
            raise InputRangeError("pilot.flow_gain", value, gain.describe())
        dp = new.supply.supply_pressure - new.supply.return_pressure
        if dp > 0.0 and new.oil.density > 0.0:
            try:
                conductance = fixed_orifice_conductance_from_flow_gain(
                    value,
                    new.pilot.nozzle_diameter,
                    new.pilot.nozzle_discharge_coefficient,
                    new.pilot.initial_clearance,
                    dp,
                    new.oil.density,
                )
            except InputRangeError as exc:
                raise InputRangeError(
                    "pilot.flow_gain",
                    value,
                    f"{exc.allowed} (the gain of an infinitely stiff fixed orifice "
                    "at this nozzle, clearance and pressure drop, eq 21)",
                ) from None
            new = dataclasses.replace(
                new,
                pilot=dataclasses.replace(
                    new.pilot, fixed_orifice_conductance=conductance
                ),
            )
    check_parameters(new, blame=tuple(overrides))
    return dataclasses.replace(
        new,
        name=base.name if name is None else name,
        description=base.description if description is None else description,
    )


@dataclass(frozen=True, slots=True)
class ParameterRange:
    """Physical range of one parameter, with the reason for it.

    Attributes
    ----------
    low : float
        Smallest allowed value (SI). [unit of the parameter]
    high : float
        Largest allowed value (SI). [unit of the parameter]
    reason : str
        Why the range is what it is, in words.
    low_open : bool
        Whether ``low`` itself is excluded (a quantity that must be > 0).
    choices : tuple of float
        When not empty, the only allowed values (``low`` and ``high`` unused).
    """

    low: float
    high: float
    reason: str
    low_open: bool = False
    choices: tuple[float, ...] = ()

    def contains(self, value: float) -> bool:
        """Whether ``value`` is inside the range.

        Parameters
        ----------
        value : float
            Value (SI). [unit of the parameter]

        Returns
        -------
        bool
            ``True`` when allowed.
        """
        if not math.isfinite(value):
            return False
        if self.choices:
            return value in self.choices
        above = value > self.low if self.low_open else value >= self.low
        return above and value <= self.high

    def describe(self) -> str:
        """Describe the allowed values and the reason, for an error message.

        Returns
        -------
        str
            Such as ``"0 <= value <= 100 N (SI): reason"``.
        """
        if self.choices:
            text = " or ".join(f"{c:g}" for c in self.choices)
            return f"exactly {text} (SI): {self.reason}"
        op = "<" if self.low_open else "<="
        return f"{self.low:g} {op} value <= {self.high:g} (SI): {self.reason}"


def _r(low: float, high: float, reason: str, low_open: bool = False) -> ParameterRange:
    return ParameterRange(low, high, reason, low_open)


PARAMETER_RANGES: Mapping[str, ParameterRange] = MappingProxyType(
    {
        "torque_motor.torque_constant": _r(
            1e-3, 10.0, "torque motors of servo valves give 0.1-2 N m/A", True
        ),
        "torque_motor.magnetic_stiffness": _r(
            0.0, 100.0, "a negative magnetic spring is not a magnet; Table 1 has 11.4"
        ),
        "torque_motor.armature_inertia": _r(
            1e-10, 1e-4, "a flapper-armature assembly of grams, cm long", True
        ),
        "torque_motor.armature_damping": _r(
            0.0, 1.0, "viscous damping of the armature, positive", True
        ),
        "torque_motor.spring_tube_stiffness": _r(
            0.1, 1000.0, "spring tubes of servo valves are 5-100 N m/rad"
        ),
        "torque_motor.flow_force_sign": ParameterRange(
            -1.0,
            1.0,
            "the sign of eq 3's flow-force stiffness term (+1 literal, -1 centring)",
            choices=(-1.0, 1.0),
        ),
        "torque_motor.spool_feedback_stiffness": _r(
            0.0, 1000.0, "a feedback spring of 0-1000 N m per m of spool travel"
        ),
        "pilot.flapper_length": _r(1e-3, 0.1, "flapper of a servo valve, mm to cm"),
        "pilot.nozzle_area": _r(
            7.8e-9, 7.1e-6, "nozzle holes of 0.1-3 mm diameter", True
        ),
        "pilot.nozzle_discharge_coefficient": _r(
            0.05, 1.0, "a discharge coefficient is a fraction", True
        ),
        "pilot.initial_clearance": _r(
            5e-6, 500e-6, "nozzle-flapper clearances are 20-100 um when new"
        ),
        "pilot.flow_gain": _r(
            1e-4, 10.0, "a flow gain below the stiff-orifice limit (eq 21)", True
        ),
        "pilot.fixed_orifice_conductance": _r(
            1e-11, 1e-6, "an inlet orifice of 0.01-1.5 mm", True
        ),
        "pilot.end_chamber_volume": _r(
            1e-10, 1e-4, "a spool end chamber of 0.1 mm3 to 100 mL", True
        ),
        "pilot.contact_stiffness": _r(
            1e4, 1e10, "stiff against the spring tube, not so stiff it is a jump"
        ),
        "pilot.contact_damping": _r(0.0, 1e4, "damping of the contact penalty"),
        "spool.control_area": _r(1e-7, 1e-3, "spool ends of 0.4-35 mm diameter"),
        "spool.feedback_area": _r(1e-8, 1e-3, "a feedback piston of 0.1-35 mm"),
        "spool.mass": _r(1e-4, 1.0, "a spool of 0.1 g to 1 kg"),
        "spool.damping": _r(0.0, 1e5, "viscous damping, positive", True),
        "spool.spring_stiffness": _r(1.0, 1e7, "a return spring, positive"),
        "spool.flow_force_stiffness": _r(0.0, 1e7, "steady flow force, centring"),
        "spool.friction_force": _r(
            0.0, 200.0, "silting friction, below the spool's 600 N pressure force"
        ),
        "spool.friction_velocity": _r(
            1e-7, 0.1, "velocity scale of the smooth friction law", True
        ),
        "spool.spring_preload": _r(0.0, 100.0, "a preload of at most tens of N"),
        "spool.overlap": _r(0.0, 500e-6, "overlap of metering edges, 0-0.5 mm"),
        "spool.stroke_positive": _r(1e-6, 5e-3, "a spool stroke of up to 5 mm"),
        "spool.stroke_negative": _r(1e-6, 5e-3, "a spool stroke of up to 5 mm"),
        "spool.area_gradient": _r(1e-5, 0.1, "metering-edge width, positive"),
        "spool.discharge_coefficient": _r(
            0.05, 1.0, "a discharge coefficient is a fraction", True
        ),
        "spool.stop_stiffness": _r(1e5, 1e11, "stiff against the spool spring"),
        "spool.stop_damping": _r(0.0, 1e5, "damping of the stop penalty"),
        "brake.volume": _r(1e-7, 0.1, "a brake line and cavity of 0.1 mL to 100 L"),
        "oil.density": _r(600.0, 1500.0, "hydraulic fluids are 800-1100 kg/m3"),
        "oil.bulk_modulus": _r(
            1e7, 1e10, "effective bulk modulus, air-laden to steel-stiff"
        ),
        "oil.viscosity": _r(1e-4, 1.0, "hydraulic oils, hot to cold", True),
        "supply.supply_pressure": _r(1e5, 1e8, "aircraft hydraulics are 3-35 MPa"),
        "supply.return_pressure": _r(
            0.0, 1e8, "at least vacuum, below the supply pressure"
        ),
        "supply.rated_current": _r(1e-4, 10.0, "a servo-valve coil current", True),
        "supply.rated_pressure": _r(
            0.0, 1e8, "a desired pressure the supply can give", True
        ),
        "wear.eroded_density": _r(
            500.0,
            25000.0,
            "a solid (polymer to tungsten carbide; steel 7850, the paper's 1070)",
        ),
        "wear.erosion_time_per_flight": _r(
            0.0, 86400.0, "erosion time of one flight, at most a day", True
        ),
        "wear.failure_threshold": _r(
            0.0, 1e-3, "above the initial clearance, at most twice it", True
        ),
    }
)
"""Physical range of each overridable parameter (SI), by dotted name.

:func:`with_overrides` refuses a value outside it, naming the range and its reason;
:func:`check_parameters` checks a whole type. Cross-checks between parameters
(return pressure below supply, rated pressure at most supply, a fixed threshold
above the initial clearance and at most twice it) are in :func:`check_parameters`.
"""


def check_parameters(valve: ValveType, *, blame: tuple[str, ...] = ()) -> None:
    """Check every parameter of a valve type against its physical range.

    Parameters
    ----------
    valve : ValveType
        The type.
    blame : tuple of str, optional
        Dotted names just changed (overrides): a cross-check that fails names the
        first of its parameters found here.

    Raises
    ------
    InputRangeError
        Naming the first parameter outside :data:`PARAMETER_RANGES`, or failing a
        cross-check, with the allowed range and its reason.
    """
    for key, rng in PARAMETER_RANGES.items():
        component, attr = key.split(".", 1)
        value = getattr(getattr(valve, component), attr)
        if value is None and key == "wear.failure_threshold":
            continue
        if not rng.contains(float(value)):
            raise InputRangeError(key, value, rng.describe())
    su, x0 = valve.supply, valve.pilot.initial_clearance

    def pick(*names: str) -> str:
        return next((n for n in names if n in blame), names[0])

    if not su.return_pressure < su.supply_pressure:
        key = pick("supply.return_pressure", "supply.supply_pressure")
        value = (
            su.return_pressure
            if key.endswith("return_pressure")
            else (su.supply_pressure)
        )
        raise InputRangeError(
            key,
            value,
            f"return pressure below supply pressure (now return "
            f"{su.return_pressure:g} Pa, supply {su.supply_pressure:g} Pa): the "
            "pilot and the spool need a pressure drop",
        )
    if not su.rated_pressure <= su.supply_pressure:
        key = pick("supply.rated_pressure", "supply.supply_pressure")
        value = (
            su.rated_pressure
            if key.endswith("rated_pressure")
            else (su.supply_pressure)
        )
        raise InputRangeError(
            key,
            value,
            f"rated pressure at most the supply pressure (now rated "
            f"{su.rated_pressure:g} Pa, supply {su.supply_pressure:g} Pa): a "
            "pressure-reducing valve cannot exceed its supply",
        )
    fixed = valve.wear.failure_threshold
    if fixed is not None and not x0 < fixed <= 2.0 * x0 * (1 + 1e-12):
        key = pick("wear.failure_threshold", "pilot.initial_clearance")
        raise InputRangeError(
            key,
            fixed if key == "wear.failure_threshold" else x0,
            f"initial clearance {x0:g} m < failure threshold {fixed:g} m <= twice "
            "the initial clearance: a new valve must be healthy and the model holds "
            "up to twice its clearance",
        )
