# mypy: disable-error-code="no-any-return,redundant-cast"
# (the functions are generic over float and ndarray; ** on floats types as Any)
"""Orifice and nozzle-flapper flow equations (eqs 5, 9, 21-23; model.md section 2).

Pure, vectorised functions: every argument may be a float or a NumPy array (only
arithmetic operators are used, so a float in gives a float out, which keeps the
right-hand side of :mod:`engine.dynamics` fast on scalars). Each flow function has
its partial derivative beside it, for the analytic Jacobian.

The signed square root is smoothed near zero so that the flows and their
derivatives stay finite when a pressure drop vanishes (a blocked nozzle, the
brake cavity reaching supply pressure):

.. math:: \\operatorname{ssqrt}(\\Delta p) = \\frac{\\Delta p}
   {(\\Delta p^2 + \\delta^2)^{1/4}},

which equals :math:`\\operatorname{sign}(\\Delta p)\\sqrt{|\\Delta p|}` to a relative
:math:`\\delta^2/(4 \\Delta p^2)` for :math:`|\\Delta p| \\gg \\delta`.

:mod:`engine.dynamics` inlines these same formulas in its compiled right-hand side
(a function call per flow would double its cost); a test checks that the two agree.

References
----------
.. [1] Paper: "Research on the Dynamic Erosion Wear Characteristics of a Nozzle
   Flapper Pressure Servo Valve Used in Aircraft Brake System", eqs 5, 9, 21-23.
.. [2] H. E. Merritt, *Hydraulic Control Systems*. New York: Wiley, 1967, ch. 5.
"""

from __future__ import annotations

import math
from typing import TypeVar, cast

import numpy as np
import numpy.typing as npt

__all__ = [
    "DEFAULT_SMOOTHING_PRESSURE",
    "conductance_ratio",
    "flow_gain",
    "flow_pressure_coefficient",
    "nozzle_flow",
    "nozzle_flow_derivatives",
    "orifice_flow",
    "orifice_flow_derivative",
    "pressure_gain",
    "signed_sqrt",
    "signed_sqrt_derivative",
]

FloatOrArray = TypeVar("FloatOrArray", float, npt.NDArray[np.float64])

DEFAULT_SMOOTHING_PRESSURE = 2.0e3
"""Smoothing pressure :math:`\\delta` of the signed square root (2 kPa). [Pa]"""


def signed_sqrt(
    pressure_drop: FloatOrArray, smoothing: float = DEFAULT_SMOOTHING_PRESSURE
) -> FloatOrArray:
    """Compute the smooth signed square root of a pressure drop.

    Parameters
    ----------
    pressure_drop : float or ndarray
        Pressure drop :math:`\\Delta p` across an orifice (upstream minus
        downstream). [Pa]
    smoothing : float, optional
        Smoothing pressure :math:`\\delta`; default 2 kPa. [Pa]

    Returns
    -------
    float or ndarray
        :math:`\\Delta p\\,(\\Delta p^2 + \\delta^2)^{-1/4}`. [Pa^0.5]

    Notes
    -----
    .. math:: \\operatorname{ssqrt}(\\Delta p) = \\frac{\\Delta p}
       {(\\Delta p^2 + \\delta^2)^{1/4}}

    Odd, smooth (infinitely differentiable) and monotone increasing; its slope at
    zero is :math:`\\delta^{-1/2}`, and it equals
    :math:`\\operatorname{sign}(\\Delta p)\\sqrt{|\\Delta p|}` to a relative
    :math:`\\delta^2/(4 \\Delta p^2)` for :math:`|\\Delta p| \\gg \\delta`. It
    replaces the square root of every orifice law (eqs 5, 9; model.md section 2).
    """
    root4 = (pressure_drop * pressure_drop + smoothing * smoothing) ** 0.25
    return cast(FloatOrArray, pressure_drop / root4)


def signed_sqrt_derivative(
    pressure_drop: FloatOrArray, smoothing: float = DEFAULT_SMOOTHING_PRESSURE
) -> FloatOrArray:
    """Compute the derivative of :func:`signed_sqrt` with respect to the drop.

    Parameters
    ----------
    pressure_drop : float or ndarray
        Pressure drop :math:`\\Delta p`. [Pa]
    smoothing : float, optional
        Smoothing pressure :math:`\\delta`. [Pa]

    Returns
    -------
    float or ndarray
        :math:`(\\Delta p^2/2 + \\delta^2)(\\Delta p^2 + \\delta^2)^{-5/4}`.
        [Pa^-0.5]

    Notes
    -----
    .. math:: \\frac{d}{d\\Delta p}\\operatorname{ssqrt}(\\Delta p) =
       \\frac{\\Delta p^2/2 + \\delta^2}{(\\Delta p^2 + \\delta^2)^{5/4}}

    Positive everywhere, :math:`\\delta^{-1/2}` at zero; the analytic Jacobian of
    :mod:`engine.dynamics` uses it for every orifice.
    """
    s = pressure_drop * pressure_drop + smoothing * smoothing
    return cast(
        FloatOrArray,
        (0.5 * pressure_drop * pressure_drop + smoothing * smoothing) / s**1.25,
    )


def orifice_flow(
    conductance: FloatOrArray,
    pressure_drop: FloatOrArray,
    density: float,
    smoothing: float = DEFAULT_SMOOTHING_PRESSURE,
) -> FloatOrArray:
    """Compute a turbulent orifice flow (fixed pilot orifices, eq 9 edges).

    Parameters
    ----------
    conductance : float or ndarray
        Discharge coefficient times flow area, :math:`C A` (for a metering edge
        :math:`C_v W \\max(x_v - x_0, 0)`). [m²]
    pressure_drop : float or ndarray
        Upstream minus downstream pressure. [Pa]
    density : float
        Oil density :math:`\\rho`. [kg m⁻³]
    smoothing : float, optional
        Smoothing pressure of the signed square root. [Pa]

    Returns
    -------
    float or ndarray
        Volume flow from upstream to downstream. [m³ s⁻¹]

    Notes
    -----
    .. math:: Q = C A \\sqrt{2/\\rho}\\,\\operatorname{ssqrt}(\\Delta p)

    The fixed inlet orifices :math:`Q_{j1,2} = C_j A_j \\sqrt{2/\\rho}\\,
    \\operatorname{ssqrt}(P_h - P_{1,2})` and the spool's metering edges (eq 9)
    :math:`Q_s = C_v W \\max(x_v - x_0, 0)\\sqrt{2/\\rho}\\,
    \\operatorname{ssqrt}(P_h - P_b)`, :math:`Q_r = C_v W \\max(-x_v - x_0, 0)
    \\sqrt{2/\\rho}\\,\\operatorname{ssqrt}(P_b - P_r)` are all this law [2]_.
    """
    return (
        conductance * math.sqrt(2.0 / density) * signed_sqrt(pressure_drop, smoothing)
    )


def orifice_flow_derivative(
    conductance: FloatOrArray,
    pressure_drop: FloatOrArray,
    density: float,
    smoothing: float = DEFAULT_SMOOTHING_PRESSURE,
) -> FloatOrArray:
    """Compute the derivative of :func:`orifice_flow` with respect to the drop.

    Parameters
    ----------
    conductance : float or ndarray
        :math:`C A`. [m²]
    pressure_drop : float or ndarray
        Pressure drop. [Pa]
    density : float
        Oil density. [kg m⁻³]
    smoothing : float, optional
        Smoothing pressure. [Pa]

    Returns
    -------
    float or ndarray
        :math:`\\partial Q/\\partial \\Delta p`. [m³ s⁻¹ Pa⁻¹]

    Notes
    -----
    .. math:: \\frac{\\partial Q}{\\partial \\Delta p} = C A \\sqrt{2/\\rho}\\,
       \\frac{\\Delta p^2/2 + \\delta^2}{(\\Delta p^2 + \\delta^2)^{5/4}}
    """
    return (
        conductance
        * math.sqrt(2.0 / density)
        * signed_sqrt_derivative(pressure_drop, smoothing)
    )


def nozzle_flow(
    gap: FloatOrArray,
    pressure_drop: FloatOrArray,
    nozzle_diameter: float,
    discharge_coefficient: float,
    density: float,
    smoothing: float = DEFAULT_SMOOTHING_PRESSURE,
) -> FloatOrArray:
    """Compute the flow through a nozzle-flapper curtain (model.md section 2).

    Parameters
    ----------
    gap : float or ndarray
        Nozzle-flapper distance :math:`L_d = x_{d0} \\mp x_d` (eq 20); a negative
        gap (flapper pressed into the nozzle) gives zero flow. [m]
    pressure_drop : float or ndarray
        Nozzle back pressure minus return pressure, :math:`P_{1,2} - P_r`. [Pa]
    nozzle_diameter : float
        Nozzle diameter :math:`d_N`. [m]
    discharge_coefficient : float
        Curtain flow coefficient :math:`C_p`. [1]
    density : float
        Oil density. [kg m⁻³]
    smoothing : float, optional
        Smoothing pressure. [Pa]

    Returns
    -------
    float or ndarray
        Flow out of the nozzle. [m³ s⁻¹]

    Notes
    -----
    .. math:: Q_n = C_p \\pi d_N \\max(L_d, 0) \\sqrt{2/\\rho}\\,
       \\operatorname{ssqrt}(P - P_r)

    The curtain area :math:`\\pi d_N L_d` with :math:`L_d = x_{d0} \\mp x_d`
    (eq 20); this nonlinear law replaces the paper's linearised eq 5, whose
    coefficients (eqs 21-22) are its slopes at the null.
    """
    area = discharge_coefficient * math.pi * nozzle_diameter * np.maximum(gap, 0.0)
    return orifice_flow(area, pressure_drop, density, smoothing)


def nozzle_flow_derivatives(
    gap: FloatOrArray,
    pressure_drop: FloatOrArray,
    nozzle_diameter: float,
    discharge_coefficient: float,
    density: float,
    smoothing: float = DEFAULT_SMOOTHING_PRESSURE,
) -> tuple[FloatOrArray, FloatOrArray]:
    """Compute the partial derivatives of :func:`nozzle_flow`.

    Parameters
    ----------
    gap : float or ndarray
        Nozzle-flapper distance. [m]
    pressure_drop : float or ndarray
        :math:`P - P_r`. [Pa]
    nozzle_diameter : float
        :math:`d_N`. [m]
    discharge_coefficient : float
        :math:`C_p`. [1]
    density : float
        Oil density. [kg m⁻³]
    smoothing : float, optional
        Smoothing pressure. [Pa]

    Returns
    -------
    d_gap : float or ndarray
        :math:`\\partial Q_n/\\partial L_d` (zero for a closed gap). [m² s⁻¹]
    d_pressure : float or ndarray
        :math:`\\partial Q_n/\\partial (P - P_r)`. [m³ s⁻¹ Pa⁻¹]

    Notes
    -----
    .. math:: \\frac{\\partial Q_n}{\\partial L_d} = C_p \\pi d_N \\sqrt{2/\\rho}\\,
       \\operatorname{ssqrt}(P - P_r)\\,[L_d > 0], \\qquad
       \\frac{\\partial Q_n}{\\partial (P - P_r)} = C_p \\pi d_N \\max(L_d, 0)
       \\sqrt{2/\\rho}\\,\\operatorname{ssqrt}'(P - P_r)
    """
    perimeter = discharge_coefficient * math.pi * nozzle_diameter
    root = math.sqrt(2.0 / density)
    open_ = np.greater(gap, 0.0)
    d_gap = perimeter * root * signed_sqrt(pressure_drop, smoothing) * open_
    d_pressure = (
        perimeter
        * np.maximum(gap, 0.0)
        * root
        * signed_sqrt_derivative(pressure_drop, smoothing)
    )
    return cast(FloatOrArray, d_gap), cast(FloatOrArray, d_pressure)


def conductance_ratio(
    clearance: FloatOrArray,
    nozzle_diameter: float,
    discharge_coefficient: float,
    fixed_orifice_conductance: float,
) -> FloatOrArray:
    """Compute the curtain-to-fixed-orifice conductance ratio (eq 23, corrected).

    Parameters
    ----------
    clearance : float or ndarray
        Zero-position clearance :math:`x_{d0}`. [m]
    nozzle_diameter : float
        :math:`d_N`. [m]
    discharge_coefficient : float
        :math:`C_p`. [1]
    fixed_orifice_conductance : float
        :math:`C_j A_j` of each fixed orifice. [m²]

    Returns
    -------
    float or ndarray
        :math:`a = C_p \\pi d_N x_{d0} / (C_j A_j)`. [1]

    Notes
    -----
    .. math:: a = \\frac{C_p \\pi d_N x_{d0}}{C_j A_j}

    The ratio of the curtain's conductance at the null to the fixed orifice's; at
    the null :math:`P_{1,2} = P_r + (P_h - P_r)/(1 + a^2)` (model.md section 2).
    """
    return (
        discharge_coefficient
        * math.pi
        * nozzle_diameter
        * clearance
        / fixed_orifice_conductance
    )


def flow_gain(
    clearance: FloatOrArray,
    nozzle_diameter: float,
    discharge_coefficient: float,
    fixed_orifice_conductance: float,
    pressure_drop: float,
    density: float,
) -> FloatOrArray:
    """Compute the flow gain :math:`k_{qp}` of the linearised pilot (eq 21).

    Parameters
    ----------
    clearance : float or ndarray
        :math:`x_{d0}`. [m]
    nozzle_diameter : float
        :math:`d_N`. [m]
    discharge_coefficient : float
        :math:`C_p`. [1]
    fixed_orifice_conductance : float
        :math:`C_j A_j`. [m²]
    pressure_drop : float
        :math:`P_h - P_r`. [Pa]
    density : float
        Oil density. [kg m⁻³]

    Returns
    -------
    float or ndarray
        :math:`k_{qp}`. [m³ s⁻¹ m⁻¹]

    Notes
    -----
    .. math:: k_{qp} = C_p \\pi d_N \\sqrt{\\frac{2 (P_h - P_r)}{\\rho (1 + a^2)}}

    The paper prints :math:`\\sqrt{P_s/(1+a^2)}`, which lacks :math:`2/\\rho`.
    """
    a = conductance_ratio(
        clearance, nozzle_diameter, discharge_coefficient, fixed_orifice_conductance
    )
    return (
        discharge_coefficient
        * math.pi
        * nozzle_diameter
        * (2.0 * pressure_drop / density / (1.0 + a * a)) ** 0.5
    )


def flow_pressure_coefficient(
    clearance: FloatOrArray,
    nozzle_diameter: float,
    discharge_coefficient: float,
    fixed_orifice_conductance: float,
    pressure_drop: float,
    density: float,
) -> FloatOrArray:
    """Compute the flow-pressure coefficient :math:`k_{cp}` (eq 22, corrected).

    Parameters
    ----------
    clearance : float or ndarray
        :math:`x_{d0}`. [m]
    nozzle_diameter : float
        :math:`d_N`. [m]
    discharge_coefficient : float
        :math:`C_p`. [1]
    fixed_orifice_conductance : float
        :math:`C_j A_j`. [m²]
    pressure_drop : float
        :math:`P_h - P_r`. [Pa]
    density : float
        Oil density. [kg m⁻³]

    Returns
    -------
    float or ndarray
        :math:`k_{cp}`. [m³ s⁻¹ Pa⁻¹]

    Notes
    -----
    .. math:: k_{cp} = \\frac{C_p \\pi d_N x_{d0} \\sqrt{2/\\rho}\\,(1 + a^2)^{3/2}}
       {4 a^2 \\sqrt{P_h - P_r}}

    The slope :math:`-\\partial Q_L/\\partial P_L` of eq 5 at the null, with
    :math:`a` of eq 23 (:func:`conductance_ratio`). The paper prints
    :math:`\\sqrt{P_s}`, which lacks :math:`2/\\rho`: as printed it is not a
    flow coefficient.
    """
    a = conductance_ratio(
        clearance, nozzle_diameter, discharge_coefficient, fixed_orifice_conductance
    )
    return (
        discharge_coefficient
        * math.pi
        * nozzle_diameter
        * clearance
        * math.sqrt(2.0 / density)
        * (1.0 + a * a) ** 1.5
        / (4.0 * a * a * math.sqrt(pressure_drop))
    )


def pressure_gain(
    clearance: FloatOrArray,
    nozzle_diameter: float,
    discharge_coefficient: float,
    fixed_orifice_conductance: float,
    pressure_drop: float,
) -> FloatOrArray:
    """Compute the blocked-load pressure gain :math:`K_p = k_{qp}/k_{cp}`.

    Parameters
    ----------
    clearance : float or ndarray
        :math:`x_{d0}`. [m]
    nozzle_diameter : float
        :math:`d_N`. [m]
    discharge_coefficient : float
        :math:`C_p`. [1]
    fixed_orifice_conductance : float
        :math:`C_j A_j`. [m²]
    pressure_drop : float
        :math:`P_h - P_r`. [Pa]

    Returns
    -------
    float or ndarray
        :math:`K_p = 4 a^2 (P_h - P_r)/(x_{d0}(1 + a^2)^2)`. [Pa m⁻¹]

    Notes
    -----
    .. math:: K_p = \\frac{k_{qp}}{k_{cp}} = \\frac{4 a^2 (P_h - P_r)}
       {x_{d0} (1 + a^2)^2}

    The ratio of eqs 21 and 22 (blocked load, :math:`Q_L = 0` in eq 5), at the
    null. At a fixed valve it peaks at :math:`a = 1/\\sqrt{3}` and falls as the
    clearance erodes beyond it (the paper's valve is new at :math:`a = 2.62`).
    """
    a = conductance_ratio(
        clearance, nozzle_diameter, discharge_coefficient, fixed_orifice_conductance
    )
    return 4.0 * a * a * pressure_drop / (clearance * (1.0 + a * a) ** 2)
