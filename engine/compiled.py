"""Compiled mirror of the valve model and its Rosenbrock integrator (eqs 1-10).

The same equations as the reference pure-Python path, compiled with numba [1]_
(machine code cached on disk, ``cache=True``):

- :func:`fold`: the constants of one coefficient set
  (:class:`engine.model._Coefficients`, packed by :func:`pack`) folded once;
- :func:`rhs`: the right-hand side, a line-by-line mirror of
  :func:`engine.model._compile_rhs`;
- :func:`jac`: the analytic Jacobian, a mirror of
  :func:`engine.jacobian._compile_jac`;
- :func:`integrate`: Shampine's L-stable Rosenbrock pair ode23s [2]_ on scaled
  states, the scheme of :func:`engine.integrators._integrate`, stepping exactly
  onto each breakpoint of the piecewise-linear current, with its cubic Hermite
  dense output evaluated on the output grid inside the step loop, and both
  nozzle gaps (one-sided erosion);
- :func:`integrate_batch`: many independent problems (coefficient sets, initial
  states) in one call, spread over the cores with ``prange``; each problem is
  integrated by the same sequential code whatever the thread count, so the
  answers do not depend on it.

Nothing here validates input: :func:`engine.dynamics.simulate` does, and
:func:`engine.integrators._integrate_compiled` turns a failure status into
:class:`~engine.exceptions.IntegrationError`. The tests compare :func:`rhs` and
:func:`jac` with the reference at random states for every preset, so a change of
the reference equations that is not mirrored here fails them.

References
----------
.. [1] S. K. Lam, A. Pitrou and S. Seibert, "Numba: a LLVM-based Python JIT
   compiler," *Proc. LLVM-HPC 2015*, :doi:`10.1145/2833157.2833162`.
.. [2] L. F. Shampine and M. W. Reichelt, "The MATLAB ODE suite," *SIAM J. Sci.
   Comput.*, vol. 18, no. 1, pp. 1-22, 1997, :doi:`10.1137/S1064827594276424`.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable, Sequence
from typing import Any, TypeVar, cast

import numba
import numpy as np
import numpy.typing as npt

from engine.contact import CONTACT_RAMP
from engine.model import _Coefficients

__all__ = ["pack", "segments_array", "warm_up"]

FloatArray = npt.NDArray[np.float64]

OK = 0
"""Status: integration finished."""
TOO_MANY_STEPS = 1
"""Status: the step budget was exceeded."""
STEP_UNDERFLOW = 2
"""Status: the step size fell below 1e-14 of the time."""
SINGULAR = 3
"""Status: singular iteration matrix."""
NOT_FINITE = 4
"""Status: a non-finite state."""

_FIELDS = (
    "inertia",
    "torque_constant",
    "net_stiffness",
    "armature_damping",
    "flapper_length",
    "nozzle_area",
    "clearance",
    "clearance_2",
    "perimeter",
    "fixed",
    "root",
    "bulk",
    "chamber",
    "control_area",
    "feedback_area",
    "mass",
    "spool_damping",
    "spring",
    "preload",
    "friction",
    "friction_velocity",
    "overlap",
    "stop_pos",
    "stop_neg",
    "stop_k",
    "stop_c",
    "edge",
    "brake_volume",
    "supply",
    "ret",
    "contact_k",
    "contact_c",
    "delta",
    "linear",
    "kqp",
    "kcp",
    "spool_feedback",
)
"""Coefficients packed by :func:`pack`, in order (then the contact ramp)."""

N_COEFFICIENTS = len(_FIELDS) + 1

_PACKED = operator.attrgetter(*_FIELDS)

_F = TypeVar("_F", bound=Callable[..., Any])


def _jit(fn: _F) -> _F:
    """Compile ``fn`` in nopython mode, machine code cached on disk."""
    return cast(_F, numba.njit(cache=True, nogil=True)(fn))


def _pjit(fn: _F) -> _F:
    """Compile ``fn`` as :func:`_jit`, its ``prange`` loops run in parallel."""
    return cast(_F, numba.njit(cache=True, nogil=True, parallel=True)(fn))


def pack(m: _Coefficients) -> FloatArray:
    """Pack one coefficient set into the vector :func:`fold` reads.

    Parameters
    ----------
    m : _Coefficients
        Coefficients of one valve, gap pair and model variant.

    Returns
    -------
    ndarray, shape (N_COEFFICIENTS,)
        The fields of :data:`_FIELDS` (``linear`` as 0 or 1), then the contact
        ramp :data:`engine.contact.CONTACT_RAMP`. [SI]
    """
    return np.array((*_PACKED(m), CONTACT_RAMP), dtype=np.float64)


def segments_array(pieces: Sequence[tuple[float, float, float, float]]) -> FloatArray:
    """Linear pieces of the current as an array, one row ``(a, b, i_a, slope)``.

    Parameters
    ----------
    pieces : sequence of tuple
        :meth:`engine.commands.CurrentCommand.segments`. [s, s, A, A s⁻¹]

    Returns
    -------
    ndarray, shape (n, 4)
        The pieces. [s, s, A, A s⁻¹]
    """
    return np.array(pieces, dtype=float).reshape(-1, 4)


# folded constants: indices into the array returned by fold
_KT, _KN, _BA, _RAP, _R, _RJ, _X0, _X02, _CK, _CC = range(10)
_CJ, _CN, _BULK, _CHAMBER, _AV, _D2, _PH, _PR, _IM, _AVM = range(10, 20)
_AFM, _F0, _KM, _BVM, _FR, _FV, _OV, _SP, _SN, _SK = range(20, 30)
_SC, _QE, _LINEAR, _LQ, _LC, _LA, _RAMP, _KNJ, _BAJ, _RRJ = range(30, 40)
_KMM, _FRIC, _TQ, _AF, _KW = range(40, 45)
_N_FOLDED = 45


@_jit
def fold(c: FloatArray) -> FloatArray:  # pragma: no cover - compiled
    """Fold the packed coefficients into the constants of :func:`rhs` and :func:`jac`.

    Parameters
    ----------
    c : ndarray, shape (N_COEFFICIENTS,)
        Packed coefficients (:func:`pack`).

    Returns
    -------
    ndarray, shape (45,)
        Folded constants, as :func:`engine.model._compile_rhs` and
        :func:`engine.jacobian._compile_jac` fold them. [SI]
    """
    k = np.empty(_N_FOLDED)
    inertia, tq, net, damping, r, area = c[0], c[1], c[2], c[3], c[4], c[5]
    bulk, chamber, av, afb, mass = c[11], c[12], c[13], c[14], c[15]
    inv_j = 1.0 / inertia
    im = 1.0 / mass
    root = c[10]
    k[_KT] = tq * inv_j
    k[_KN] = net * inv_j
    k[_BA] = damping * inv_j
    k[_RAP] = r * area * inv_j
    k[_R] = r
    k[_RJ] = r * inv_j
    k[_X0] = c[6]
    k[_X02] = c[7]
    k[_CK] = c[30]
    k[_CC] = c[31]
    k[_CJ] = c[9] * root
    k[_CN] = c[8] * root
    k[_BULK] = bulk
    k[_CHAMBER] = chamber
    k[_AV] = av
    k[_D2] = c[32] * c[32]
    k[_PH] = c[28]
    k[_PR] = c[29]
    k[_IM] = im
    k[_AVM] = av * im
    k[_AFM] = afb * im
    k[_F0] = c[18] * im
    k[_KM] = c[17] * im
    k[_BVM] = c[16] * im
    k[_FR] = c[19] * im
    k[_FV] = c[20]
    k[_OV] = c[21]
    k[_SP] = c[22]
    k[_SN] = c[23]
    k[_SK] = c[24]
    k[_SC] = c[25]
    k[_QE] = c[26] * root * bulk / c[27]
    k[_LINEAR] = c[33]
    k[_LQ] = 2.0 * bulk / chamber * c[34] * r
    k[_LC] = 2.0 * bulk / chamber * c[35]
    k[_LA] = 2.0 * bulk / chamber * av
    k[_RAMP] = c[37]
    k[_KNJ] = net * inv_j
    k[_BAJ] = damping * inv_j
    k[_RRJ] = r * r * inv_j
    k[_KMM] = c[17] * im
    k[_FRIC] = c[19]
    k[_TQ] = tq * inv_j
    k[_AF] = afb
    k[_KW] = c[36] * inv_j  # spool feedback spring: armature torque per travel
    return k


@_jit
def rhs(
    y: FloatArray,
    t: float,
    i0: float,
    slope: float,
    t0: float,
    k: FloatArray,
    out: FloatArray,
) -> None:  # pragma: no cover - compiled
    """Right-hand side at ``t`` with current ``i0 + slope (t - t0)`` into ``out``.

    Parameters
    ----------
    y : ndarray, shape (7,)
        State (:data:`engine.model.STATE_NAMES`). [rad, rad s⁻¹, Pa, Pa, m, m s⁻¹, Pa]
    t, i0, slope, t0 : float
        Time, current at ``t0`` and its slope. [s, A, A s⁻¹, s]
    k : ndarray
        Folded constants (:func:`fold`).
    out : ndarray, shape (7,)
        Receives :math:`\\dot y` (eqs 1-10, as :func:`engine.model.rhs`).
    """
    th, om, p1, p2, xv, vv, pb = y[0], y[1], y[2], y[3], y[4], y[5], y[6]
    r = k[_R]
    ramp = k[_RAMP]
    x0 = k[_X0]
    x02 = k[_X02]
    xd = r * th
    pp = p1 - p2
    dom = k[_KT] * (i0 + slope * (t - t0)) - k[_KN] * th - k[_BA] * om - k[_RAP] * pp
    dom -= k[_KW] * xv
    # flapper-nozzle contact: penalty on the tip, continuous at first touch
    pen = xd - x0
    if pen > 0.0:
        w = pen / ramp if pen < ramp else 1.0
        dom -= k[_RJ] * (k[_CK] * pen + k[_CC] * r * om * w)
    else:
        pen = -xd - x02
        if pen > 0.0:
            w = pen / ramp if pen < ramp else 1.0
            dom += k[_RJ] * (k[_CK] * pen - k[_CC] * r * om * w)
    d2 = k[_D2]
    ph = k[_PH]
    pr = k[_PR]
    if k[_LINEAR] != 0.0:
        dpp = k[_LQ] * th - k[_LC] * pp - k[_LA] * vv
        dp1 = 0.5 * dpp
        dp2 = -0.5 * dpp
    else:
        cj = k[_CJ]
        cn = k[_CN]
        a = ph - p1
        q1 = cj * a / math.sqrt(math.sqrt(a * a + d2))
        a = ph - p2
        q2 = cj * a / math.sqrt(math.sqrt(a * a + d2))
        g = x0 - xd
        if g > 0.0:
            a = p1 - pr
            q1 -= cn * g * a / math.sqrt(math.sqrt(a * a + d2))
        g = x02 + xd
        if g > 0.0:
            a = p2 - pr
            q2 -= cn * g * a / math.sqrt(math.sqrt(a * a + d2))
        av = k[_AV]
        avv = av * vv
        avx = av * xv
        dp1 = k[_BULK] / (k[_CHAMBER] + avx) * (q1 - avv)
        dp2 = k[_BULK] / (k[_CHAMBER] - avx) * (q2 + avv)
    dvv = k[_AVM] * pp - k[_AFM] * (pb - pr) - k[_F0] - k[_KM] * xv - k[_BVM] * vv
    if k[_FR] != 0.0:
        dvv -= k[_FR] * math.tanh(vv / k[_FV])
    # stroke stops
    im = k[_IM]
    sk = k[_SK]
    sc = k[_SC]
    pen = xv - k[_SP]
    if pen > 0.0:
        w = pen / ramp if pen < ramp else 1.0
        dvv -= im * (sk * pen + sc * vv * w)
    else:
        pen = -xv - k[_SN]
        if pen > 0.0:
            w = pen / ramp if pen < ramp else 1.0
            dvv += im * (sk * pen - sc * vv * w)
    # metering edges with overlap (eq 9) into the blind cavity (eq 10)
    q = 0.0
    a = xv - k[_OV]
    if a > 0.0:
        b = ph - pb
        q = k[_QE] * a * b / math.sqrt(math.sqrt(b * b + d2))
    else:
        a = -xv - k[_OV]
        if a > 0.0:
            b = pb - pr
            q = -k[_QE] * a * b / math.sqrt(math.sqrt(b * b + d2))
    out[0] = om
    out[1] = dom
    out[2] = dp1
    out[3] = dp2
    out[4] = vv
    out[5] = dvv
    out[6] = q


@_jit
def jac(y: FloatArray, k: FloatArray, out: FloatArray) -> None:  # pragma: no cover
    """Analytic Jacobian :math:`\\partial f/\\partial y` of :func:`rhs` into ``out``.

    Parameters
    ----------
    y : ndarray, shape (7,)
        State. [rad, rad s⁻¹, Pa, Pa, m, m s⁻¹, Pa]
    k : ndarray
        Folded constants (:func:`fold`).
    out : ndarray, shape (7, 7)
        Receives ``J[i, j] = d f_i / d y_j`` (all 49 entries written), as
        :func:`engine.jacobian.jacobian`.
    """
    out[:, :] = 0.0
    r = k[_R]
    ramp = k[_RAMP]
    x0 = k[_X0]
    x02 = k[_X02]
    ck = k[_CK]
    cc = k[_CC]
    knj = k[_KNJ]
    baj = k[_BAJ]
    rrj = k[_RRJ]
    av = k[_AV]
    im = k[_IM]
    bulk = k[_BULK]
    chamber = k[_CHAMBER]
    d2 = k[_D2]
    ph = k[_PH]
    pr = k[_PR]
    th, om, p1, p2, xv, vv, pb = y[0], y[1], y[2], y[3], y[4], y[5], y[6]
    out[0, 1] = 1.0
    out[1, 2] = -k[_RAP]
    out[1, 3] = k[_RAP]
    out[1, 4] = -k[_KW]
    out[4, 5] = 1.0
    out[5, 2] = av * im
    out[5, 3] = -av * im
    out[5, 6] = -k[_AF] * im
    linear = k[_LINEAR] != 0.0
    if linear:
        c = 0.5 * k[_LQ] / r  # E/V_p k_qp
        cp = 0.5 * k[_LC]  # E/V_p k_cp
        ca = 0.5 * k[_LA]  # E/V_p A_v
        out[2, 0] = c * r
        out[2, 2] = -cp
        out[2, 3] = cp
        out[2, 5] = -ca
        out[3, 0] = -c * r
        out[3, 2] = cp
        out[3, 3] = -cp
        out[3, 5] = ca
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
            out[1, 0] = -knj - rrj * (ck + cc * rate / ramp)
            out[1, 1] = -baj - rrj * cc * pen / ramp
        else:
            out[1, 0] = -knj - rrj * ck
            out[1, 1] = -baj - rrj * cc
    else:
        out[1, 0] = -knj
        out[1, 1] = -baj
    if not linear:
        cj = k[_CJ]
        cn = k[_CN]
        g1 = x0 - xd
        g2 = x02 + xd
        da = ph - p1
        sa = da * da + d2
        ra = math.sqrt(math.sqrt(sa))
        db = ph - p2
        sb = db * db + d2
        rb = math.sqrt(math.sqrt(sb))
        d1 = p1 - pr
        s1 = d1 * d1 + d2
        r1 = math.sqrt(math.sqrt(s1))
        e2 = p2 - pr
        s2 = e2 * e2 + d2
        r2 = math.sqrt(math.sqrt(s2))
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
            out[2, 0] = c1 * cn * d1 / r1 * r
            out[2, 2] = -c1 * (dsa + cn * g1 * (0.5 * d1 * d1 + d2) / (s1 * r1))
        else:
            out[2, 0] = 0.0
            out[2, 2] = -c1 * dsa
        if g2 > 0.0:
            n2 -= cn * g2 * e2 / r2
            out[3, 0] = -c2 * cn * e2 / r2 * r
            out[3, 3] = -c2 * (dsb + cn * g2 * (0.5 * e2 * e2 + d2) / (s2 * r2))
        else:
            out[3, 0] = 0.0
            out[3, 3] = -c2 * dsb
        out[2, 4] = -c1 * n1 * av / v1
        out[2, 5] = -c1 * av
        out[3, 4] = c2 * n2 * av / v2
        out[3, 5] = c2 * av
    # stroke stops
    pen = xv - k[_SP]
    if pen > 0.0:
        rate = vv
    else:
        pen = -xv - k[_SN]
        rate = -vv
    dvv = -k[_BVM]
    fr = k[_FRIC]
    if fr != 0.0:
        # d tanh(u)/du = sech^2 u = 4 e^{-2|u|} / (1 + e^{-2|u|})^2: no overflow
        fv = k[_FV]
        e = math.exp(-2.0 * abs(vv / fv))
        dvv -= fr * im / fv * (4.0 * e / ((1.0 + e) * (1.0 + e)))
    kmm = k[_KMM]
    sk = k[_SK]
    sc = k[_SC]
    if pen > 0.0:
        if pen < ramp:
            out[5, 4] = -kmm - im * (sk + sc * rate / ramp)
            out[5, 5] = dvv - im * sc * pen / ramp
        else:
            out[5, 4] = -kmm - im * sk
            out[5, 5] = dvv - im * sc
    else:
        out[5, 4] = -kmm
        out[5, 5] = dvv
    # metering edges (eq 9) into the blind cavity (eq 10)
    so = xv - k[_OV]
    if so > 0.0:
        b = ph - pb
    else:
        so = -xv - k[_OV]
        b = pb - pr
    if so > 0.0:
        sd = b * b + d2
        rd = math.sqrt(math.sqrt(sd))
        out[6, 4] = k[_QE] * b / rd
        out[6, 6] = -k[_QE] * so * (0.5 * b * b + d2) / (sd * rd)
    else:
        out[6, 4] = 0.0
        out[6, 6] = 0.0


# packed coefficients (pack) read by rest_angle
_C_R, _C_AREA, _C_X1, _C_X2, _C_PER, _C_FIX, _C_NET, _C_AV = (
    _FIELDS.index(f)
    for f in (
        "flapper_length",
        "nozzle_area",
        "clearance",
        "clearance_2",
        "perimeter",
        "fixed",
        "net_stiffness",
        "control_area",
    )
)
_C_SPRING, _C_PRELOAD, _C_SP, _C_SN, _C_SK, _C_PH, _C_PR = (
    _FIELDS.index(f)
    for f in ("spring", "preload", "stop_pos", "stop_neg", "stop_k", "supply", "ret")
)
_C_CK, _C_LINEAR, _C_KQP, _C_KCP, _C_KW, _C_KT, _C_AF = (
    _FIELDS.index(f)
    for f in (
        "contact_k",
        "linear",
        "kqp",
        "kcp",
        "spool_feedback",
        "torque_constant",
        "feedback_area",
    )
)


@_jit
def _blocked_difference(theta: float, c: FloatArray) -> float:  # pragma: no cover
    """Blocked-load :math:`P_1 - P_2` at flapper angle ``theta`` (eq 20), the
    mirror of :func:`engine.model._blocked_difference`."""
    if c[_C_LINEAR] != 0.0:
        return float(c[_C_KQP] / c[_C_KCP] * c[_C_R] * theta)
    xd = c[_C_R] * theta
    cj2 = c[_C_FIX] * c[_C_FIX]
    c1 = (c[_C_PER] * max(c[_C_X1] - xd, 0.0)) ** 2
    c2 = (c[_C_PER] * max(c[_C_X2] + xd, 0.0)) ** 2
    return float((c[_C_PH] - c[_C_PR]) * (cj2 / (cj2 + c1) - cj2 / (cj2 + c2)))


@_jit
def _armature_rest(xv: float, c: FloatArray) -> float:  # pragma: no cover
    """Flapper angle balancing the armature at zero current and spool ``xv``."""
    r = c[_C_R]
    lim = 4.0 * max(c[_C_X1], c[_C_X2]) / r
    lo, hi = -lim, lim
    for _ in range(60):
        th = 0.5 * (lo + hi)
        tq = -c[_C_KW] * xv - c[_C_NET] * th
        tq -= r * c[_C_AREA] * _blocked_difference(th, c)
        xd = r * th
        tq -= r * c[_C_CK] * (max(xd - c[_C_X1], 0.0))
        tq += r * c[_C_CK] * (max(-xd - c[_C_X2], 0.0))
        if tq > 0.0:
            lo = th
        else:
            hi = th
    return float(0.5 * (lo + hi))


@_jit
def rest_angle(c: FloatArray) -> tuple[float, float]:  # pragma: no cover - compiled
    """Flapper angle and spool position at rest with a spool feedback spring.

    The nested bisection of :func:`engine.model._wired_rest_angle` (the
    reference), the same operations in the same order.

    Parameters
    ----------
    c : ndarray, shape (N_COEFFICIENTS,)
        Packed coefficients (:func:`pack`).

    Returns
    -------
    tuple of float
        Flapper angle [rad] and spool position [m].
    """
    sn, sp, sk, k = c[_C_SN], c[_C_SP], c[_C_SK], c[_C_SPRING]
    lo, hi = -sn - 1e-5, sp + 1e-5
    for _ in range(60):
        xv = 0.5 * (lo + hi)
        net = c[_C_AV] * _blocked_difference(_armature_rest(xv, c), c) - c[_C_PRELOAD]
        rest = net / k
        if rest < -sn:
            rest = (net - sk * sn) / (k + sk)
        elif rest > sp:
            rest = (net + sk * sp) / (k + sk)
        if rest > xv:
            lo = xv
        else:
            hi = xv
    xv = 0.5 * (lo + hi)
    return _armature_rest(xv, c), xv


@_jit
def _armature_torque(
    th: float, drive: float, c: FloatArray
) -> tuple[float, float]:  # pragma: no cover - compiled
    """Armature torque at rest at angle ``th`` and its slope d/d theta."""
    r = c[_C_R]
    ck = c[_C_CK]
    x1 = c[_C_X1]
    x2 = c[_C_X2]
    ra = r * c[_C_AREA]
    xd = r * th
    contact = -ck * max(xd - x1, 0.0)
    contact += ck * max(-xd - x2, 0.0)
    slope = -c[_C_NET]
    if xd - x1 > 0.0:
        slope -= r * r * ck
    if -xd - x2 > 0.0:
        slope -= r * r * ck
    if c[_C_LINEAR] != 0.0:
        slope -= ra * (c[_C_KQP] / c[_C_KCP] * r)
    else:
        cj2 = c[_C_FIX] * c[_C_FIX]
        per2 = c[_C_PER] * c[_C_PER]
        g1 = max(x1 - xd, 0.0)
        g2 = max(x2 + xd, 0.0)
        d1 = cj2 + per2 * g1 * g1
        d2 = cj2 + per2 * g2 * g2
        dpp = (c[_C_PH] - c[_C_PR]) * cj2 * 2.0 * per2 * r
        slope -= ra * dpp * (g1 / (d1 * d1) + g2 / (d2 * d2))
    tq = drive - c[_C_NET] * th - ra * _blocked_difference(th, c) + r * contact
    return tq, slope


@_jit
def _torque_root(
    drive: float, c: FloatArray, start: float, limit: float
) -> float:  # pragma: no cover - compiled
    """Root of :func:`_armature_torque` in ``[-limit, limit]`` from ``start``.

    Newton steps on the analytic slope kept inside the bracket that the signs
    seen shrink (a halving where a step would leave it), until a step moves the
    angle by no more than its last bits; after 30 steps, halvings to the
    bracket's resolution.
    """
    tiny = 1e-18 * limit  # the 60-halving resolution, 2 limit / 2**60
    lo, hi = -limit, limit
    th = start
    for _ in range(30):
        tq, slope = _armature_torque(th, drive, c)
        if tq > 0.0:
            lo = th
        elif tq < 0.0:
            hi = th
        else:
            return th
        new = th - tq / slope if slope < 0.0 else 0.5 * (lo + hi)
        if not lo < new < hi:
            new = 0.5 * (lo + hi)
        done = abs(new - th) <= 4e-16 * abs(new) + tiny
        th = new
        if done or hi - lo <= tiny:
            return th
    for _ in range(60):
        th = 0.5 * (lo + hi)
        if _armature_torque(th, drive, c)[0] > 0.0:
            lo = th
        else:
            hi = th
    return 0.5 * (lo + hi)


@_jit
def equilibrium_angle(
    currents: FloatArray, c: FloatArray
) -> FloatArray:  # pragma: no cover - compiled
    """Flapper angle where the armature torques balance at each current.

    The root of :func:`engine.quasi_static._equilibrium_angle_reference` (the
    reference, a 60-step bisection on ``[-limit, limit]``) on
    :math:`K_t i - K_{net}\\theta - r A_p P_p(\\theta) + T_c(\\theta) = 0`
    (eqs 1-4, :math:`\\omega = 0`, no spool feedback torque), per current, by
    safeguarded Newton steps (:func:`_torque_root`) from the previous current's
    angle (a sweep's neighbours are close: two or three steps) or, for the
    first, from the reference's first midpoint; equal to the reference to
    round-off.

    Parameters
    ----------
    currents : ndarray
        Coil currents. [A]
    c : ndarray, shape (N_COEFFICIENTS,)
        Packed coefficients (:func:`pack`).

    Returns
    -------
    ndarray
        Flapper angles, the shape of ``currents``. [rad]
    """
    limit = 4.0 * max(c[_C_X1], c[_C_X2]) / c[_C_R]
    out = np.empty_like(currents)
    th = 0.0
    for j in range(currents.shape[0]):
        th = _torque_root(c[_C_KT] * currents[j], c, th, limit)
        out[j] = th
    return out


@_jit
def _interp(x: float, xp: FloatArray, fp: FloatArray) -> float:  # pragma: no cover
    """``numpy.interp(x, xp, fp)`` for one ``x``: numpy's formula and ends."""
    n = xp.shape[0]
    if x < xp[0]:
        return float(fp[0])
    if x >= xp[n - 1]:
        return float(fp[n - 1])
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    if xp[lo] == x:
        return float(fp[lo])
    slope = (fp[lo + 1] - fp[lo]) / (xp[lo + 1] - xp[lo])
    out = slope * (x - xp[lo]) + fp[lo]
    if math.isnan(out):
        out = slope * (x - xp[lo + 1]) + fp[lo + 1]
        if math.isnan(out) and fp[lo] == fp[lo + 1]:
            out = fp[lo]
    return float(out)


@_jit
def wired_branch(
    order: npt.NDArray[np.int64],
    start: float,
    cur: FloatArray,
    w: float,
    up_edge: FloatArray,
    down_edge: FloatArray,
    table_i: FloatArray,
    table_d: FloatArray,
    c: FloatArray,
) -> tuple[FloatArray, FloatArray]:  # pragma: no cover - compiled
    """One branch of the quasi-static sweep with a spool feedback spring.

    The mirror of :func:`engine.quasi_static._wired_branch_reference` (the
    reference; same operations in the same order, ``numpy.interp``'s formula):
    the cavity pressure held between the edges along ``order``, then at each
    current the spool balance by 50 halvings on the drive table.

    Parameters
    ----------
    order : ndarray of int64
        Indices of ``cur`` in sweep order.
    start : float
        Cavity pressure before the first current. [Pa]
    cur : ndarray
        Coil currents. [A]
    w : float
        Spring torque per spool travel over the torque constant. [A m⁻¹]
    up_edge, down_edge : ndarray
        Cavity pressures at which the supply and return edges close, per
        current. [Pa]
    table_i, table_d : ndarray
        Effective currents and the spool drive there (increasing currents).
        [A, N]
    c : ndarray, shape (N_COEFFICIENTS,)
        Packed coefficients (:func:`pack`).

    Returns
    -------
    tuple of ndarray
        Cavity pressure [Pa] and spool position [m] per current.
    """
    n = cur.shape[0]
    supply, ret = c[_C_PH], c[_C_PR]
    sn, sp, sk, k, af = c[_C_SN], c[_C_SP], c[_C_SK], c[_C_SPRING], c[_C_AF]
    pbs = np.empty(n)
    pb = start
    for q in range(order.shape[0]):
        j = order[q]
        if pb < up_edge[j]:
            pb = min(up_edge[j], supply)
        elif pb > down_edge[j]:
            pb = max(down_edge[j], ret)
        pbs[j] = pb
    xvs = np.empty(n)
    for j in range(n):
        lo = -sn - 1e-5
        hi = sp + 1e-5
        load = af * (pbs[j] - ret)
        for _ in range(50):
            xv = 0.5 * (lo + hi)
            net = _interp(cur[j] - w * xv, table_i, table_d) - load
            bal = net / k
            if bal > sp:
                bal = (net + sk * sp) / (k + sk)
            if bal < -sn:
                bal = (net - sk * sn) / (k + sk)
            if bal > xv:
                lo = xv
            else:
                hi = xv
        xvs[j] = 0.5 * (lo + hi)
    return pbs, xvs


@_jit
def _lu(a: FloatArray, piv: npt.NDArray[np.int64]) -> bool:  # pragma: no cover
    """LU factorisation with partial pivoting in place; False if singular."""
    n = a.shape[0]
    for j in range(n):
        p = j
        big = abs(a[j, j])
        for i in range(j + 1, n):
            v = abs(a[i, j])
            if v > big:
                big = v
                p = i
        piv[j] = p
        if not big > 0.0:
            return False
        if p != j:
            for c in range(n):
                tmp = a[j, c]
                a[j, c] = a[p, c]
                a[p, c] = tmp
        inv = 1.0 / a[j, j]
        for i in range(j + 1, n):
            a[i, j] *= inv
            f = a[i, j]
            if f != 0.0:
                for c in range(j + 1, n):
                    a[i, c] -= f * a[j, c]
    return True


@_jit
def _solve(
    a: FloatArray, piv: npt.NDArray[np.int64], b: FloatArray
) -> None:  # pragma: no cover - compiled
    """Solve ``A x = b`` in place from :func:`_lu`'s factors."""
    n = a.shape[0]
    for j in range(n):
        p = piv[j]
        if p != j:
            tmp = b[j]
            b[j] = b[p]
            b[p] = tmp
    for i in range(n):
        s = b[i]
        for c in range(i):
            s -= a[i, c] * b[c]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for c in range(i + 1, n):
            s -= a[i, c] * b[c]
        b[i] = s / a[i, i]


@_jit
def _report(
    counts: npt.NDArray[np.int64],
    steps: int,
    rejected: int,
    nfe: int,
    nje: int,
    status: int,
) -> None:  # pragma: no cover - compiled
    """Write the counts and the status of :func:`integrate`."""
    counts[0] = steps
    counts[1] = rejected
    counts[2] = nfe
    counts[3] = nje
    counts[4] = status


_D = 1.0 / (2.0 + math.sqrt(2.0))
_E32 = 6.0 + math.sqrt(2.0)


@_jit
def integrate(
    c: FloatArray,
    seg: FloatArray,
    y0: FloatArray,
    scale: FloatArray,
    rtol: float,
    atol: float,
    max_steps: int,
    t_out: FloatArray,
    out: FloatArray,
    counts: npt.NDArray[np.int64],
) -> float:  # pragma: no cover - compiled
    """Integrate one problem with the ode23s pair, dense output on ``t_out``.

    Parameters
    ----------
    c : ndarray
        Packed coefficients (:func:`pack`).
    seg : ndarray, shape (n, 4)
        Linear pieces of the current (:func:`segments_array`), contiguous from 0.
    y0 : ndarray, shape (7,)
        Initial state. [SI]
    scale : ndarray, shape (7,)
        State scales (:data:`engine.integrators._SCALE`). [SI]
    rtol, atol : float
        Local error test on the scaled states,
        :math:`|e_k| \\le \\mathrm{atol} + \\mathrm{rtol} \\max(|z_k|, |z_k'|)`
        (RMS norm).
    max_steps : int
        Budget of attempted steps between two output times (as ODEPACK's
        ``mxstep``).
    t_out : ndarray
        Increasing output times within the pieces. [s]
    out : ndarray, shape (len(t_out), 7)
        Receives the cubic Hermite interpolant of the accepted steps. [SI]
    counts : ndarray of int64, shape (5,)
        Receives accepted steps, rejected steps, right-hand-side and Jacobian
        evaluations, and the status (:data:`OK`, :data:`TOO_MANY_STEPS`,
        :data:`STEP_UNDERFLOW`, :data:`SINGULAR`, :data:`NOT_FINITE`).

    Returns
    -------
    float
        Time reached (the end on success, the failure time otherwise). [s]
    """
    k = fold(c)
    n = 7
    inv = 1.0 / scale
    z = np.empty(n)
    for i in range(n):
        z[i] = y0[i] * inv[i]
    y = np.empty(n)
    fz = np.empty(n)
    f1 = np.empty(n)
    f2 = np.empty(n)
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    zn = np.empty(n)
    tdz = np.zeros(n)
    jm = np.empty((n, n))
    w = np.empty((n, n))
    jscale = np.empty((n, n))  # scaled Jacobian: Jz = D^-1 J D
    for i in range(n):
        for j in range(n):
            jscale[i, j] = inv[i] * scale[j]
    piv = np.empty(n, dtype=np.int64)
    steps = 0
    rejected = 0
    attempts = 0  # since the last output time
    nfe = 0
    nje = 0
    h = 1e-6
    j_out = 0
    n_out = t_out.shape[0]
    t = 0.0
    status = OK
    for s in range(seg.shape[0]):
        a = seg[s, 0]
        b = seg[s, 1]
        ia = seg[s, 2]
        slope = seg[s, 3]
        t = float(a)
        for i in range(n):
            y[i] = z[i] * scale[i]
        rhs(y, a, ia, slope, a, k, fz)
        nfe += 1
        for i in range(n):
            fz[i] *= inv[i]
        tdz[1] = k[_TQ] * slope * inv[1]
        h = min(max(h, 1e-7), b - a)
        while t < b:
            if attempts > max_steps:
                _report(counts, steps, rejected, nfe, nje, TOO_MANY_STEPS)
                return t
            attempts += 1
            last = False
            if t + h >= b - 1e-12 * max(1.0, abs(b)):
                h = b - t
                last = True
            for i in range(n):
                y[i] = z[i] * scale[i]
            jac(y, k, jm)
            nje += 1
            hd = h * _D
            for i in range(n):
                for j in range(n):
                    w[i, j] = -hd * jm[i, j] * jscale[i, j]
                w[i, i] += 1.0
            if not _lu(w, piv):
                _report(counts, steps, rejected, nfe, nje, SINGULAR)
                return t
            for i in range(n):
                k1[i] = fz[i] + hd * tdz[i]
            _solve(w, piv, k1)
            for i in range(n):
                y[i] = (z[i] + 0.5 * h * k1[i]) * scale[i]
            rhs(y, t + 0.5 * h, ia, slope, a, k, f1)
            for i in range(n):
                f1[i] *= inv[i]
                k2[i] = f1[i] - k1[i]
            _solve(w, piv, k2)
            for i in range(n):
                k2[i] += k1[i]
                zn[i] = z[i] + h * k2[i]
                y[i] = zn[i] * scale[i]
            rhs(y, t + h, ia, slope, a, k, f2)
            nfe += 2
            for i in range(n):
                f2[i] *= inv[i]
                k3[i] = (
                    f2[i] - _E32 * (k2[i] - f1[i]) - 2.0 * (k1[i] - fz[i]) + hd * tdz[i]
                )
            _solve(w, piv, k3)
            acc = 0.0
            for i in range(n):
                e = (h / 6.0) * (k1[i] - 2.0 * k2[i] + k3[i])
                tol = atol + rtol * max(abs(z[i]), abs(zn[i]))
                acc += (e / tol) ** 2
            err = math.sqrt(acc / n)
            if not math.isfinite(err):
                err = 1e10
            if err <= 1.0:
                t_new = b if last else t + h
                # dense output: cubic Hermite on [t, t_new] (scaled states)
                while j_out < n_out and (
                    t_out[j_out] <= t_new or (last and s == seg.shape[0] - 1)
                ):
                    if t_new > t:
                        u = (t_out[j_out] - t) / (t_new - t)
                    else:
                        u = 1.0
                    hh = t_new - t
                    h00 = 2.0 * u**3 - 3.0 * u**2 + 1.0
                    h10 = u**3 - 2.0 * u**2 + u
                    h01 = -2.0 * u**3 + 3.0 * u**2
                    h11 = u**3 - u**2
                    for i in range(n):
                        out[j_out, i] = (
                            h00 * z[i]
                            + h10 * hh * fz[i]
                            + h01 * zn[i]
                            + h11 * hh * f2[i]
                        ) * scale[i]
                    j_out += 1
                    attempts = 0
                t = t_new
                for i in range(n):
                    z[i] = zn[i]
                    fz[i] = f2[i]
                steps += 1
                fac = 5.0 if err == 0.0 else min(5.0, 0.9 * err ** (-1.0 / 3.0))
                h = h * max(fac, 0.2)
            else:
                rejected += 1
                h = h * max(0.2, 0.9 * err ** (-1.0 / 3.0))
                if h < 1e-14 * max(1.0, abs(t)):
                    status = STEP_UNDERFLOW
                    break
        if status != OK:
            break
    if status == OK:
        for j in range(n_out):
            for i in range(n):
                if not math.isfinite(out[j, i]):
                    status = NOT_FINITE
        for i in range(n):
            if not math.isfinite(z[i]):
                status = NOT_FINITE
    _report(counts, steps, rejected, nfe, nje, status)
    return t


@_jit
def current(
    times: FloatArray, currents: FloatArray, t: FloatArray, out: FloatArray
) -> None:  # pragma: no cover - compiled
    """Piecewise-linear current at increasing times ``t`` into ``out``.

    Parameters
    ----------
    times, currents : ndarray
        Breakpoints of :class:`engine.commands.CurrentCommand`. [s, A]
    t : ndarray
        Increasing times. [s]
    out : ndarray
        Receives the current, right-continuous at a jump, the formula of
        :meth:`engine.commands.CurrentCommand.current`. [A]
    """
    n = times.shape[0]
    k = 0  # times[k-1] <= t < times[k]
    for j in range(t.shape[0]):
        tt = t[j]
        while k < n and times[k] <= tt:
            k += 1
        if k == 0:
            out[j] = currents[0]
            continue
        k0 = k - 1
        k1 = k if k < n else n - 1
        t0 = times[k0]
        dt = times[k1] - t0
        frac = (tt - t0) / dt if dt > 0.0 else 0.0
        frac = min(max(frac, 0.0), 1.0)
        out[j] = currents[k0] + frac * (currents[k1] - currents[k0])


@_pjit
def integrate_batch(
    c: FloatArray,
    seg: FloatArray,
    y0: FloatArray,
    scale: FloatArray,
    rtol: float,
    atol: float,
    max_steps: int,
    t_out: FloatArray,
    out: FloatArray,
    counts: npt.NDArray[np.int64],
    reached: FloatArray,
) -> None:  # pragma: no cover - compiled
    """Integrate independent problems in parallel (:func:`integrate` for each).

    Parameters
    ----------
    c : ndarray, shape (p, N_COEFFICIENTS)
        Packed coefficients of each problem.
    seg : ndarray, shape (n, 4)
        Linear pieces of the current, shared.
    y0 : ndarray, shape (p, 7)
        Initial states. [SI]
    scale : ndarray, shape (7,)
        State scales. [SI]
    rtol, atol : float
        Local error test (:func:`integrate`).
    max_steps : int
        Budget of attempted steps between two output times.
    t_out : ndarray
        Output times, shared. [s]
    out : ndarray, shape (p, len(t_out), 7)
        Receives each problem's dense output. [SI]
    counts : ndarray of int64, shape (p, 5)
        Receives each problem's counts and status.
    reached : ndarray, shape (p,)
        Receives each problem's time reached. [s]
    """
    for p in numba.prange(c.shape[0]):
        reached[p] = integrate(
            c[p], seg, y0[p], scale, rtol, atol, max_steps, t_out, out[p], counts[p]
        )


def warm_up() -> float:
    """Load (or compile once and cache on disk) every compiled function.

    Run at service start and by the test session before its workers start, so
    that no request or test compiles; a fresh process with the on-disk cache in
    place loads the machine code in a fraction of a second.

    Returns
    -------
    float
        Time it took. [s]
    """
    import time

    from engine import conditioned
    from engine.integrators import _SCALE
    from engine.model import _coefficients, _initial
    from engine.parameters import PAPER_VALVE

    t0 = time.perf_counter()
    x = PAPER_VALVE.pilot.initial_clearance
    m = _coefficients(PAPER_VALVE, (x, x), "nonlinear")
    c = pack(m)
    y0 = np.array(_initial(m))
    seg = np.array([[0.0, 1e-4, 0.06, 0.0]])
    t_out = np.linspace(0.0, 1e-4, 3)
    out = np.empty((1, 3, 7))
    counts = np.zeros((1, 5), dtype=np.int64)
    integrate(c, seg, y0, _SCALE, 1e-3, 1e-3, 1000, t_out, out[0], counts[0])
    integrate_batch(
        c[None, :],
        seg,
        y0[None, :],
        _SCALE,
        1e-3,
        1e-3,
        1000,
        t_out,
        out,
        counts,
        np.empty(1),
    )
    current(np.array([0.0, 0.0]), np.array([0.0, 0.06]), t_out, np.empty(3))
    k = fold(c)
    rhs(y0, 0.0, 0.06, 0.0, 0.0, k, np.empty(7))
    jac(y0, k, np.empty((7, 7)))
    rest_angle(c)
    cur = np.array([0.0, 0.06])
    equilibrium_angle(cur, c)
    wired_branch(np.arange(2), 0.0, cur, 0.1, cur, cur, cur, cur, c)
    conditioned.warm_up()
    return time.perf_counter() - t0
