"""Analytic Jacobian of the valve model's right-hand side (eqs 1-10).

:func:`jacobian` is :math:`\\partial f/\\partial y` of :func:`engine.model.rhs`;
the integrators (:mod:`engine.integrators`) use the compiled form, one
preallocated 7x7 array per coefficient set filled in place.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from math import sqrt
from typing import cast

import numpy as np
import numpy.typing as npt

from engine.commands import CurrentCommand, _finite
from engine.contact import CONTACT_RAMP
from engine.model import (
    ModelName,
    _check_model,
    _check_state,
    _Coefficients,
    _coefficients,
    check_gaps,
)
from engine.parameters import ValveType

__all__ = ["jacobian"]

FloatArray = npt.NDArray[np.float64]

JacFunction = Callable[[FloatArray, float, float, float, float], FloatArray]


@functools.lru_cache(maxsize=128)
def _compile_jac(m: _Coefficients) -> JacFunction:
    r"""Build the analytic Jacobian of :func:`_compile_rhs`'s function.

    The returned ``jac(y, t, i0, slope, t0)`` fills and returns one preallocated
    7x7 array (``J[i, j] = d f_i / d y_j``), the same object at every call: the
    entries that do not depend on the state (the kinematic ones, the armature's
    pressure torque, the spool's pressure forces) are written once here, and a
    call writes only the 14 entries that move with the state (through a
    memoryview: half the cost of ndarray item assignment). Callers that keep
    the matrix must copy it (:func:`_jac_t` does); ODEPACK copies it into its
    own work array.
    """
    inv_j = 1.0 / m.inertia
    r = m.flapper_length
    x0 = m.clearance
    x02 = m.clearance_2
    ck, cc = m.contact_k, m.contact_c
    knj = m.net_stiffness * inv_j
    baj = m.armature_damping * inv_j
    rrj = r * r * inv_j
    cj = m.fixed * m.root
    cn = m.perimeter * m.root
    bulk, chamber, av = m.bulk, m.chamber, m.control_area
    d2 = m.delta * m.delta
    ph, pr = m.supply, m.ret
    im = 1.0 / m.mass
    kmm = m.spring * im
    bvm = m.spool_damping * im
    fr = m.friction
    fv = m.friction_velocity
    ov = m.overlap
    sp, sn = m.stop_pos, m.stop_neg
    sk, sc = m.stop_k, m.stop_c
    qe = m.edge * m.root * m.bulk / m.brake_volume
    linear = m.linear
    ramp = CONTACT_RAMP
    jac = np.zeros((7, 7))
    jac[0, 1] = 1.0
    jac[1, 2] = -r * m.nozzle_area * inv_j
    jac[1, 3] = r * m.nozzle_area * inv_j
    jac[1, 4] = -m.spool_feedback * inv_j
    jac[4, 5] = 1.0
    jac[5, 2] = av * im
    jac[5, 3] = -av * im
    jac[5, 6] = -m.feedback_area * im
    if linear:
        c = bulk / chamber  # 0.5 * 2 E / V_p
        jac[2, 0] = c * m.kqp * r
        jac[2, 2] = -c * m.kcp
        jac[2, 3] = c * m.kcp
        jac[2, 5] = -c * av
        jac[3, 0] = -c * m.kqp * r
        jac[3, 2] = c * m.kcp
        jac[3, 3] = -c * m.kcp
        jac[3, 5] = c * av
    # item assignment through a memoryview costs half of ndarray.__setitem__
    jm = cast("memoryview[float]", jac.data)

    def jf(y: FloatArray, t: float, i0: float, slope: float, t0: float) -> FloatArray:
        th, om, p1, p2, xv, vv, pb = y.tolist()
        xd = r * th
        # flapper-nozzle contact: d force / d x_d and d force / d v_d
        pen = xd - x0
        if pen > 0.0:
            rate = r * om
        else:
            pen = -xd - x02
            rate = -r * om
        if pen > 0.0:
            if pen < ramp:
                jm[1, 0] = -knj - rrj * (ck + cc * rate / ramp)
                jm[1, 1] = -baj - rrj * cc * pen / ramp
            else:
                jm[1, 0] = -knj - rrj * ck
                jm[1, 1] = -baj - rrj * cc
        else:
            jm[1, 0] = -knj
            jm[1, 1] = -baj
        if not linear:
            g1 = x0 - xd
            g2 = x02 + xd
            da = ph - p1
            sa = da * da + d2
            ra = sqrt(sqrt(sa))
            db = ph - p2
            sb = db * db + d2
            rb = sqrt(sqrt(sb))
            d1 = p1 - pr
            s1 = d1 * d1 + d2
            r1 = sqrt(sqrt(s1))
            e2 = p2 - pr
            s2 = e2 * e2 + d2
            r2 = sqrt(sqrt(s2))
            n1 = cj * da / ra - av * vv
            n2 = cj * db / rb + av * vv
            dsa = cj * (0.5 * da * da + d2) / (sa * ra)
            dsb = cj * (0.5 * db * db + d2) / (sb * rb)
            v1 = chamber + av * xv
            v2 = chamber - av * xv
            c1 = bulk / v1
            c2 = bulk / v2
            if g1 > 0.0:
                n1 -= cn * g1 * d1 / r1
                jm[2, 0] = c1 * cn * d1 / r1 * r
                jm[2, 2] = -c1 * (dsa + cn * g1 * (0.5 * d1 * d1 + d2) / (s1 * r1))
            else:
                jm[2, 0] = 0.0
                jm[2, 2] = -c1 * dsa
            if g2 > 0.0:
                n2 -= cn * g2 * e2 / r2
                jm[3, 0] = -c2 * cn * e2 / r2 * r
                jm[3, 3] = -c2 * (dsb + cn * g2 * (0.5 * e2 * e2 + d2) / (s2 * r2))
            else:
                jm[3, 0] = 0.0
                jm[3, 3] = -c2 * dsb
            jm[2, 4] = -c1 * n1 * av / v1
            jm[2, 5] = -c1 * av
            jm[3, 4] = c2 * n2 * av / v2
            jm[3, 5] = c2 * av
        # stroke stops
        pen = xv - sp
        if pen > 0.0:
            rate = vv
        else:
            pen = -xv - sn
            rate = -vv
        dvv = -bvm
        if fr:
            # d tanh(u)/du = sech^2 u = 4 e^{-2|u|} / (1 + e^{-2|u|})^2: no overflow
            # (cosh overflows beyond |u| = 710, a spool at 7 cm/s with v_0 = 0.1 mm/s)
            e = math.exp(-2.0 * abs(vv / fv))
            dvv -= fr * im / fv * (4.0 * e / ((1.0 + e) * (1.0 + e)))
        if pen > 0.0:
            if pen < ramp:
                jm[5, 4] = -kmm - im * (sk + sc * rate / ramp)
                jm[5, 5] = dvv - im * sc * pen / ramp
            else:
                jm[5, 4] = -kmm - im * sk
                jm[5, 5] = dvv - im * sc
        else:
            jm[5, 4] = -kmm
            jm[5, 5] = dvv
        # metering edges (eq 9) into the blind cavity (eq 10)
        so = xv - ov
        if so > 0.0:
            b = ph - pb
        else:
            so = -xv - ov
            b = pb - pr
        if so > 0.0:
            sd = b * b + d2
            rd = sqrt(sqrt(sd))
            jm[6, 4] = qe * b / rd
            jm[6, 6] = -qe * so * (0.5 * b * b + d2) / (sd * rd)
        else:
            jm[6, 4] = 0.0
            jm[6, 6] = 0.0
        return jac

    return jf


def _jac_t(
    y: npt.ArrayLike,
    t: float,
    i0: float,
    slope: float,
    t0: float,
    m: _Coefficients,
) -> FloatArray:
    """Analytic Jacobian of :func:`_rhs_t` (same argument order), a new array."""
    return _compile_jac(m)(np.asarray(y, dtype=float), t, i0, slope, t0).copy()


def _jac_array(y: Sequence[float], i: float, m: _Coefficients) -> FloatArray:
    return _jac_t(y, 0.0, i, 0.0, 0.0, m)


def jacobian(
    t: float,
    y: npt.ArrayLike,
    valve: ValveType,
    clearance: float | tuple[float, float] | None,
    command: CurrentCommand,
    *,
    model: ModelName = "nonlinear",
) -> FloatArray:
    """Evaluate the analytic Jacobian :math:`\\partial f/\\partial y` of :func:`rhs`.

    Parameters
    ----------
    t : float
        Time. [s]
    y : array_like, shape (7,)
        State, ordered as :data:`STATE_NAMES`. [rad, rad s⁻¹, Pa, Pa, m, m s⁻¹, Pa]
    valve : ValveType
        Valve parameters.
    clearance : float, pair of float, or None
        Zero-position clearance, or the two nozzle gaps
        (:func:`engine.model.check_gaps`); ``None``: the initial one. [m]
    command : CurrentCommand
        Coil current.
    model : {"nonlinear", "linearised"}, optional
        Model variant.

    Returns
    -------
    ndarray, shape (7, 7)
        ``J[i, j] = d f_i / d y_j``, a new array. [SI: unit of f_i per unit of y_j]

    Raises
    ------
    InputRangeError
        On a bad clearance, state, time or model name.

    Notes
    -----
    Sparse: 21 of the 49 entries can be non-zero, and 7 of those are constant for
    a valve and clearance (:math:`\\partial\\dot\\theta/\\partial\\omega =
    \\partial\\dot x_v/\\partial v_v = 1`, :math:`\\mp r A_p/J_a`,
    :math:`\\pm A_v/m_v`, :math:`-A_f/m_v`). The state-dependent ones differentiate
    eqs 1-10 through :func:`engine.orifice.signed_sqrt_derivative`, e.g.

    .. math:: \\frac{\\partial \\dot P_1}{\\partial P_1} = -\\frac{E_y}{V_p + A_v x_v}
       \\sqrt{2/\\rho}\\,\\bigl(C_j A_j\\,\\operatorname{ssqrt}'(P_h - P_1)
       + C_p \\pi d_N \\max(x_{d0} - x_d, 0)\\,\\operatorname{ssqrt}'(P_1 - P_r)\\bigr),

    the penalties with their one-sided slopes (:math:`-k` and the damping ramp).
    The tests check every entry against central differences, in contact and on
    both stops.
    """
    x = check_gaps(valve, clearance)
    tt = _finite("t", t, "a finite time [s]")
    m = _coefficients(valve, x, _check_model(model))
    return _jac_array(_check_state(y), command.current(tt), m)
