"""The valve model's equations: coefficients and right-hand side (eqs 1-10, 21-23).

Two model variants share one state vector (:data:`STATE_NAMES`):

``"nonlinear"`` (default)
    Real orifice equations in the pilot stage (fixed inlet orifices and nozzle
    curtains, :mod:`engine.orifice`), spool with overlap, preload and stroke stops,
    blind brake cavity, flapper-nozzle contact.
``"linearised"``
    The paper's linearised pilot stage, eqs 5-6 with the dimensionally correct
    :math:`k_{qp}`, :math:`k_{cp}` of eqs 21-23 evaluated at the clearance; the
    nozzle pressures move symmetrically about their null value,
    :math:`P_{1,2} = P_0 \\pm P_p/2`.

The equations, in SI (paper symbols):

.. math::

   J_a \\dot\\omega &= K_t i - (K_a - K_m - s_f K_f)\\theta - B_a \\omega
       - r A_p (P_1 - P_2) - K_w x_v + T_c  \\qquad (1\\text{-}4),
       \\quad K_f = 8 \\pi r^2 C_p^2 (P_h - P_r) x_{d0}\\\\
   \\dot P_1 &= \\frac{E_y}{V_p + A_v x_v}(Q_{j1} - Q_{n1} - A_v v_v), \\quad
   \\dot P_2 = \\frac{E_y}{V_p - A_v x_v}(Q_{j2} - Q_{n2} + A_v v_v)\\\\
   m_v \\dot v_v &= A_v (P_1 - P_2) - A_f (P_b - P_r) - F_0 - (k_h + k_s) x_v
       - B_v v_v - F_f \\tanh(v_v / v_0) + F_{stop}  \\qquad (7)\\\\
   \\dot P_b &= \\frac{E_y}{V_t}(Q_s - Q_r)  \\qquad (9, 10)

with :math:`K_w x_v` the torque of a spool feedback spring (not in the paper;
:math:`K_w = 0` keeps eqs 1-4; ``TorqueMotor.spool_feedback_stiffness``),
:math:`Q_{n1} \\propto x_{d0} - x_d` (positive :math:`x_d = r\\theta` closes
nozzle 1), :math:`Q_s = C_v W \\max(x_v - x_0, 0)\\sqrt{2/\\rho}\\,
\\mathrm{ssqrt}(P_h - P_b)` and :math:`Q_r = C_v W \\max(-x_v - x_0, 0)
\\sqrt{2/\\rho}\\,\\mathrm{ssqrt}(P_b - P_r)`. Contact and stop forces are stiff
penalties (:mod:`engine.contact`), :math:`F = -k\\delta - c\\,\\dot\\delta\\,
\\min(\\delta/\\delta_c, 1)` for a penetration :math:`\\delta > 0` (continuous
force, :math:`\\delta_c` = 1 µm).

The coefficients of one valve and clearance are folded once into a named tuple
and the right-hand side is compiled per coefficient set (scalar math on closure
variables, the hot path of every integrator). The Jacobian is in
:mod:`engine.jacobian`, the integrators in :mod:`engine.integrators`, the
algebraic (quasi-static) limit in :mod:`engine.quasi_static`, and
:func:`engine.dynamics.simulate` is the front door.

References
----------
.. [1] Paper: "Research on the Dynamic Erosion Wear Characteristics of a Nozzle
   Flapper Pressure Servo Valve Used in Aircraft Brake System", eqs 1-10, 21-23.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from math import sqrt, tanh
from typing import Literal, NamedTuple

import numpy as np
import numpy.typing as npt

from engine.commands import CurrentCommand, _finite
from engine.contact import CONTACT_RAMP
from engine.exceptions import InputRangeError
from engine.orifice import DEFAULT_SMOOTHING_PRESSURE
from engine.parameters import ValveType

__all__ = [
    "MAX_CLEARANCE_FACTOR",
    "STATE_NAMES",
    "Gaps",
    "check_clearance",
    "check_gaps",
    "initial_state",
    "rhs",
]

FloatArray = npt.NDArray[np.float64]
ModelName = Literal["nonlinear", "linearised"]

STATE_NAMES = (
    "flapper_angle",
    "flapper_angular_velocity",
    "nozzle_pressure_1",
    "nozzle_pressure_2",
    "spool_position",
    "spool_velocity",
    "brake_pressure",
)
"""Names of the state vector's components, in order.

Units (SI): rad, rad s⁻¹, Pa, Pa, m, m s⁻¹, Pa.
"""

MAX_CLEARANCE_FACTOR = 2.0
"""Largest clearance the model accepts, as a multiple of the initial one. [1]

Beyond about twice the new clearance the nozzle curtain conductance
exceeds the fixed orifice's by a factor above 5, the pilot's pressure gain has
fallen below a third of its new value and the valve has long failed (eq 24); the
paper's erosion curve (Fig 11) also stops at 90 µm."""


class _Coefficients(NamedTuple):
    """Scalars of the right-hand side, precomputed for one valve and clearance."""

    inertia: float
    torque_constant: float
    net_stiffness: float
    armature_damping: float
    spool_feedback: float  # K_w, torque on the armature per spool travel [N m/m]
    flapper_length: float
    nozzle_area: float
    clearance: float  # gap of nozzle 1 [m]
    clearance_2: float  # gap of nozzle 2 [m] (equal to clearance when symmetric)
    perimeter: float  # C_p pi d_N [m]
    fixed: float  # C_j A_j [m^2]
    root: float  # sqrt(2/rho)
    bulk: float
    chamber: float
    control_area: float
    feedback_area: float
    mass: float
    spool_damping: float
    spring: float
    preload: float
    friction: float
    friction_velocity: float
    overlap: float
    stop_pos: float
    stop_neg: float
    stop_k: float
    stop_c: float
    edge: float  # C_v W [m]
    brake_volume: float
    supply: float
    ret: float
    contact_k: float
    contact_c: float
    delta: float
    linear: bool
    kqp: float
    kcp: float
    null_pressure: float


def check_clearance(valve: ValveType, clearance: float | None) -> float:
    """Validate a nozzle-flapper clearance and return it as a float.

    Parameters
    ----------
    valve : ValveType
        The valve; its ``pilot.initial_clearance`` is the default and sets the
        upper limit.
    clearance : float or None
        Zero-position clearance :math:`x_{d0}`; ``None`` means the initial one. [m]

    Returns
    -------
    float
        The clearance. [m]

    Raises
    ------
    InputRangeError
        If the clearance is not finite or outside
        ``0 < clearance <= MAX_CLEARANCE_FACTOR * initial_clearance``.
    """
    x0 = valve.pilot.initial_clearance
    upper = MAX_CLEARANCE_FACTOR * x0
    allowed = f"0 < clearance <= {upper:.4g} m ({MAX_CLEARANCE_FACTOR:g} x initial)"
    if clearance is None:
        return float(x0)
    c = _finite("clearance", clearance, allowed)
    if not 0.0 < c <= upper * (1 + 1e-12):
        raise InputRangeError("clearance", clearance, allowed)
    return c


Gaps = tuple[float, float]
"""Zero-position gaps of nozzle 1 and nozzle 2, :math:`(x_{d01}, x_{d02})`. [m]"""


def check_gaps(valve: ValveType, clearance: float | Gaps | None) -> Gaps:
    """Validate one clearance or a pair of nozzle gaps and return the pair.

    Parameters
    ----------
    valve : ValveType
        The valve; its ``pilot.initial_clearance`` is the default and sets the
        upper limit of each gap.
    clearance : float, pair of float, or None
        One zero-position clearance :math:`x_{d0}` for both nozzles, or the gaps
        :math:`(x_{d01}, x_{d02})` of nozzle 1 (the one a positive current
        approaches) and nozzle 2 after one-sided erosion; ``None``: the initial
        clearance for both. [m]

    Returns
    -------
    tuple of float
        :math:`(x_{d01}, x_{d02})`. [m]

    Raises
    ------
    InputRangeError
        If a gap is not finite or outside
        ``0 < gap <= MAX_CLEARANCE_FACTOR * initial_clearance``, or a sequence is
        not of length 2.
    """
    if clearance is None or isinstance(clearance, int | float | np.floating):
        x = check_clearance(valve, clearance)
        return (x, x)
    try:
        first, second = clearance
    except (TypeError, ValueError):
        raise InputRangeError(
            "clearance", clearance, "one clearance or a pair (gap 1, gap 2) [m]"
        ) from None
    return (check_clearance(valve, first), check_clearance(valve, second))


def _coefficients(
    valve: ValveType, clearance: float | Gaps, model: str
) -> _Coefficients:
    if isinstance(clearance, tuple):
        gap_1, gap_2 = float(clearance[0]), float(clearance[1])
        # flow force, linearised gains and null taken at the mean gap
        clearance = 0.5 * (gap_1 + gap_2)
    else:
        gap_1 = gap_2 = float(clearance)
    tm, pi_, sp, su = valve.torque_motor, valve.pilot, valve.spool, valve.supply
    oil = valve.oil
    dp = su.supply_pressure - su.return_pressure
    if not dp > 0.0:
        raise InputRangeError(
            "supply.return_pressure",
            su.return_pressure,
            f"a return pressure below the supply pressure {su.supply_pressure:g} Pa",
        )
    perimeter = pi_.nozzle_discharge_coefficient * math.pi * pi_.nozzle_diameter
    flow_force = (
        8.0
        * math.pi
        * pi_.flapper_length**2
        * pi_.nozzle_discharge_coefficient**2
        * dp
        * clearance
    )
    net = (
        tm.spring_tube_stiffness
        - tm.magnetic_stiffness
        - tm.flow_force_sign * flow_force
    )
    root = math.sqrt(2.0 / oil.density)
    a = perimeter * clearance / pi_.fixed_orifice_conductance
    kqp = perimeter * math.sqrt(2.0 * dp / (oil.density * (1.0 + a * a)))
    kcp = (
        perimeter
        * clearance
        * root
        * (1.0 + a * a) ** 1.5
        / (4 * a * a * math.sqrt(dp))
    )
    null = su.return_pressure + dp / (1.0 + a * a)
    return _Coefficients(
        inertia=tm.armature_inertia,
        torque_constant=tm.torque_constant,
        net_stiffness=net,
        armature_damping=tm.armature_damping,
        spool_feedback=tm.spool_feedback_stiffness,
        flapper_length=pi_.flapper_length,
        nozzle_area=pi_.nozzle_area,
        clearance=gap_1,
        clearance_2=gap_2,
        perimeter=perimeter,
        fixed=pi_.fixed_orifice_conductance,
        root=root,
        bulk=oil.bulk_modulus,
        chamber=pi_.end_chamber_volume,
        control_area=sp.control_area,
        feedback_area=sp.feedback_area,
        mass=sp.mass,
        spool_damping=sp.damping,
        spring=sp.spring_stiffness + sp.flow_force_stiffness,
        preload=sp.spring_preload,
        friction=sp.friction_force,
        friction_velocity=sp.friction_velocity,
        overlap=sp.overlap,
        stop_pos=sp.stroke_positive,
        stop_neg=sp.stroke_negative,
        stop_k=sp.stop_stiffness,
        stop_c=sp.stop_damping,
        edge=sp.discharge_coefficient * sp.area_gradient,
        brake_volume=valve.brake.volume,
        supply=su.supply_pressure,
        ret=su.return_pressure,
        contact_k=pi_.contact_stiffness,
        contact_c=pi_.contact_damping,
        delta=DEFAULT_SMOOTHING_PRESSURE,
        linear=model == "linearised",
        kqp=kqp,
        kcp=kcp,
        null_pressure=null,
    )


def _check_model(model: str) -> str:
    if model not in ("nonlinear", "linearised"):
        raise InputRangeError("model", model, "'nonlinear' or 'linearised'")
    return model


def _ss(d: float, delta: float) -> float:
    return d / math.sqrt(math.sqrt(d * d + delta * delta))


def _dss(d: float, delta: float) -> float:
    s = d * d + delta * delta
    return (0.5 * d * d + delta * delta) / (s * math.sqrt(math.sqrt(s)))


RhsFunction = Callable[[FloatArray, float, float, float, float], list[float]]


@functools.lru_cache(maxsize=128)
def _compile_rhs(m: _Coefficients) -> RhsFunction:
    r"""Build the right-hand side for one coefficient set (eqs 1-10).

    The returned ``f(y, t, i0, slope, t0)`` evaluates :math:`\dot y` at time ``t``
    with the coil current ``i0 + slope (t - t0)``. It is the hot path of every
    integrator, so the constants are folded once here and the body is scalar math
    on closure variables (about 1 µs a call); the argument order suits
    :func:`scipy.integrate.odeint`'s ``args``.
    """
    inv_j = 1.0 / m.inertia
    kt = m.torque_constant * inv_j
    kn = m.net_stiffness * inv_j
    ba = m.armature_damping * inv_j
    rap = m.flapper_length * m.nozzle_area * inv_j
    kw = m.spool_feedback * inv_j
    r = m.flapper_length
    rj = r * inv_j  # contact force on the tip -> angular acceleration
    x0 = m.clearance
    x02 = m.clearance_2
    ck, cc = m.contact_k, m.contact_c
    cj = m.fixed * m.root
    cn = m.perimeter * m.root
    bulk, chamber, av = m.bulk, m.chamber, m.control_area
    d2 = m.delta * m.delta
    ph, pr = m.supply, m.ret
    im = 1.0 / m.mass
    avm = av * im
    afm = m.feedback_area * im
    f0 = m.preload * im
    km = m.spring * im
    bvm = m.spool_damping * im
    fr = m.friction * im
    fv = m.friction_velocity
    ov = m.overlap
    sp, sn = m.stop_pos, m.stop_neg
    sk, sc = m.stop_k, m.stop_c
    qe = m.edge * m.root * m.bulk / m.brake_volume
    linear = m.linear
    lq = 2.0 * bulk / chamber * m.kqp * r  # linearised: dP_p/dt per unit theta
    lc = 2.0 * bulk / chamber * m.kcp
    la = 2.0 * bulk / chamber * av
    ramp = CONTACT_RAMP

    def f(y: FloatArray, t: float, i0: float, slope: float, t0: float) -> list[float]:
        # Python floats: arithmetic on NumPy scalars would be three times slower
        th, om, p1, p2, xv, vv, pb = y.tolist()
        xd = r * th
        pp = p1 - p2
        dom = kt * (i0 + slope * (t - t0)) - kn * th - ba * om - rap * pp - kw * xv
        # flapper-nozzle contact: penalty on the tip, continuous at first touch
        pen = xd - x0
        if pen > 0.0:
            w = pen / ramp if pen < ramp else 1.0
            dom -= rj * (ck * pen + cc * r * om * w)
        else:
            pen = -xd - x02
            if pen > 0.0:
                w = pen / ramp if pen < ramp else 1.0
                dom += rj * (ck * pen - cc * r * om * w)
        if linear:
            dpp = lq * th - lc * pp - la * vv
            dp1 = 0.5 * dpp
            dp2 = -0.5 * dpp
        else:
            a = ph - p1
            q1 = cj * a / sqrt(sqrt(a * a + d2))
            a = ph - p2
            q2 = cj * a / sqrt(sqrt(a * a + d2))
            g = x0 - xd
            if g > 0.0:
                a = p1 - pr
                q1 -= cn * g * a / sqrt(sqrt(a * a + d2))
            g = x02 + xd
            if g > 0.0:
                a = p2 - pr
                q2 -= cn * g * a / sqrt(sqrt(a * a + d2))
            avv = av * vv
            avx = av * xv
            dp1 = bulk / (chamber + avx) * (q1 - avv)
            dp2 = bulk / (chamber - avx) * (q2 + avv)
        dvv = avm * pp - afm * (pb - pr) - f0 - km * xv - bvm * vv
        if fr:
            dvv -= fr * tanh(vv / fv)
        # stroke stops
        pen = xv - sp
        if pen > 0.0:
            w = pen / ramp if pen < ramp else 1.0
            dvv -= im * (sk * pen + sc * vv * w)
        else:
            pen = -xv - sn
            if pen > 0.0:
                w = pen / ramp if pen < ramp else 1.0
                dvv += im * (sk * pen - sc * vv * w)
        # metering edges with overlap (eq 9) into the blind cavity (eq 10)
        q = 0.0
        a = xv - ov
        if a > 0.0:
            b = ph - pb
            q = qe * a * b / sqrt(sqrt(b * b + d2))
        else:
            a = -xv - ov
            if a > 0.0:
                b = pb - pr
                q = -qe * a * b / sqrt(sqrt(b * b + d2))
        return [om, dom, dp1, dp2, vv, dvv, q]

    return f


def _rhs_t(
    y: FloatArray,
    t: float,
    i0: float,
    slope: float,
    t0: float,
    m: _Coefficients,
) -> list[float]:
    """Right-hand side at ``t`` with current ``i0 + slope (t - t0)``."""
    return _compile_rhs(m)(y, t, i0, slope, t0)


def _rhs_list(y: npt.ArrayLike, i: float, m: _Coefficients) -> list[float]:
    return _compile_rhs(m)(np.asarray(y, dtype=float), 0.0, i, 0.0, 0.0)


def _check_state(y: npt.ArrayLike) -> list[float]:
    arr = np.asarray(y, dtype=float)
    if arr.shape != (7,) or not np.all(np.isfinite(arr)):
        raise InputRangeError(
            "y", y, f"a finite state vector of length 7 ordered as {STATE_NAMES}"
        )
    return [float(v) for v in arr]


def rhs(
    t: float,
    y: npt.ArrayLike,
    valve: ValveType,
    clearance: float | Gaps | None,
    command: CurrentCommand,
    *,
    model: ModelName = "nonlinear",
) -> FloatArray:
    """Evaluate the right-hand side :math:`\\dot y = f(t, y)` (eqs 1-10).

    Parameters
    ----------
    t : float
        Time. [s]
    y : array_like, shape (7,)
        State, ordered as :data:`STATE_NAMES`. [rad, rad s⁻¹, Pa, Pa, m, m s⁻¹, Pa]
    valve : ValveType
        Valve parameters.
    clearance : float, pair of float, or None
        Zero-position clearance :math:`x_{d0}`, or the two nozzle gaps
        (:func:`check_gaps`); ``None``: the initial one. [m]
    command : CurrentCommand
        Coil current.
    model : {"nonlinear", "linearised"}, optional
        Model variant.

    Returns
    -------
    ndarray, shape (7,)
        Time derivative of the state. [SI units per second]

    Raises
    ------
    InputRangeError
        On a bad clearance, state, time or model name.

    Notes
    -----
    With :math:`y = (\\theta, \\omega, P_1, P_2, x_v, v_v, P_b)` and
    :math:`x_d = r\\theta` (model.md section 2):

    .. math::

       \\dot\\theta &= \\omega, \\qquad
       J_a \\dot\\omega = K_t i - K_{net}\\theta - B_a\\omega - r A_p (P_1 - P_2)
           - K_w x_v + T_c \\qquad (1\\text{-}4)\\\\
       \\dot P_{1,2} &= \\frac{E_y}{V_p \\pm A_v x_v}
           (Q_{j1,2} - Q_{n1,2} \\mp A_v v_v)\\\\
       \\dot x_v &= v_v, \\qquad
       m_v \\dot v_v = A_v (P_1 - P_2) - A_f (P_b - P_r) - F_0 - (k_h + k_s) x_v
           - B_v v_v - F_f \\tanh(v_v/v_0) + F_{stop} \\qquad (7)\\\\
       \\dot P_b &= \\frac{E_y}{V_t} (Q_s - Q_r) \\qquad (9, 10)

    with the orifice flows of :mod:`engine.orifice`
    (:math:`Q_{n1,2} \\propto \\max(x_{d0} \\mp x_d, 0)`, eq 20) and the penalty
    forces :math:`T_c`, :math:`F_{stop}` of the module docstring. The linearised
    variant replaces the pilot rows by eqs 5-6,
    :math:`\\dot P_{1,2} = \\pm\\frac{E_y}{V_p}(k_{qp} x_d - k_{cp} P_p - A_v v_v)`
    with :math:`P_p = P_1 - P_2` (eqs 21-23).
    """
    x = check_gaps(valve, clearance)
    tt = _finite("t", t, "a finite time [s]")
    m = _coefficients(valve, x, _check_model(model))
    return np.array(_rhs_list(_check_state(y), command.current(tt), m))


def _blocked_null(m: _Coefficients, gap: float) -> float:
    a2 = (m.perimeter * gap / m.fixed) ** 2
    p0 = m.ret + (m.supply - m.ret) / (1.0 + a2)
    # Newton polish on the smoothed flow balance Q_j(P) = Q_n(P)
    cn = m.perimeter * gap
    for _ in range(4):
        g = m.fixed * _ss(m.supply - p0, m.delta) - cn * _ss(p0 - m.ret, m.delta)
        dg = -m.fixed * _dss(m.supply - p0, m.delta) - cn * _dss(p0 - m.ret, m.delta)
        p0 -= g / dg
    return p0


def _spool_rest(net: float, m: _Coefficients) -> float:
    """Spool position where ``net`` (drive minus preload) meets spring and stops."""
    xv = net / m.spring
    if xv < -m.stop_neg:
        xv = (net - m.stop_k * m.stop_neg) / (m.spring + m.stop_k)
    elif xv > m.stop_pos:
        xv = (net + m.stop_k * m.stop_pos) / (m.spring + m.stop_k)
    return xv


def _blocked_difference(theta: float, m: _Coefficients) -> float:
    """Blocked-load :math:`P_1 - P_2` at flapper angle ``theta`` (eq 20, unsmoothed)."""
    if m.linear:
        return m.kqp / m.kcp * m.flapper_length * theta
    xd = m.flapper_length * theta
    cj2 = m.fixed * m.fixed
    c1 = (m.perimeter * max(m.clearance - xd, 0.0)) ** 2
    c2 = (m.perimeter * max(m.clearance_2 + xd, 0.0)) ** 2
    return (m.supply - m.ret) * (cj2 / (cj2 + c1) - cj2 / (cj2 + c2))


def _wired_rest_angle(m: _Coefficients) -> tuple[float, float]:
    r"""Flapper angle and spool position at rest with a spool feedback spring.

    Nested bisection: for a spool position :math:`x_v` the armature balance
    :math:`K_{net}\theta + r A_p P_p(\theta) = -K_w x_v` (zero current) fixes
    :math:`\theta`; the spool balance :math:`A_v P_p - F_0 - k x_v + F_{stop} = 0`
    then fixes :math:`x_v` (both monotone). The reference of its compiled
    mirror :func:`engine.compiled.rest_angle`, which the rest state uses.
    """
    r = m.flapper_length
    lim = 4.0 * max(m.clearance, m.clearance_2) / r

    def angle(xv: float) -> float:
        lo, hi = -lim, lim
        for _ in range(60):
            th = 0.5 * (lo + hi)
            tq = -m.spool_feedback * xv - m.net_stiffness * th
            tq -= r * m.nozzle_area * _blocked_difference(th, m)
            xd = r * th
            tq -= r * m.contact_k * (max(xd - m.clearance, 0.0))
            tq += r * m.contact_k * (max(-xd - m.clearance_2, 0.0))
            if tq > 0.0:
                lo = th
            else:
                hi = th
        return 0.5 * (lo + hi)

    lo, hi = -m.stop_neg - 1e-5, m.stop_pos + 1e-5
    for _ in range(60):
        xv = 0.5 * (lo + hi)
        net = m.control_area * _blocked_difference(angle(xv), m) - m.preload
        if _spool_rest(net, m) > xv:
            lo = xv
        else:
            hi = xv
    xv = 0.5 * (lo + hi)
    return angle(xv), xv


@functools.lru_cache(maxsize=128)
def _initial_cached(m: _Coefficients) -> tuple[float, ...]:
    # the compiled mirror of _wired_rest_angle (the reference; equal to
    # round-off), a hundredth of its cost (imported here: engine.compiled
    # imports this module)
    from engine import compiled

    th, xv = compiled.rest_angle(compiled.pack(m))
    xd = m.flapper_length * th
    if m.linear:
        pp = _blocked_difference(th, m)
        p0, p02 = m.null_pressure + 0.5 * pp, m.null_pressure - 0.5 * pp
    else:
        p0 = _blocked_null(m, max(m.clearance - xd, 0.0))
        p02 = _blocked_null(m, max(m.clearance_2 + xd, 0.0))
        # the spool balance on the smoothed pressures (a shift of picometres)
        xv = _spool_rest(m.control_area * (p0 - p02) - m.preload, m)
    return (th, 0.0, p0, p02, xv, 0.0, m.ret)


def _initial(m: _Coefficients) -> list[float]:
    if m.spool_feedback:
        return list(_initial_cached(m))
    if m.linear:
        p0 = p02 = m.null_pressure
    else:
        p0 = _blocked_null(m, m.clearance)
        p02 = p0 if m.clearance_2 == m.clearance else _blocked_null(m, m.clearance_2)
    return [0.0, 0.0, p0, p02, _spool_rest(-m.preload, m), 0.0, m.ret]


def initial_state(
    valve: ValveType,
    clearance: float | Gaps | None = None,
    *,
    model: ModelName = "nonlinear",
) -> FloatArray:
    """Compute the rest state at zero current (model.md section 2).

    Parameters
    ----------
    valve : ValveType
        Valve parameters.
    clearance : float, pair of float, or None, optional
        Zero-position clearance, or the two nozzle gaps (:func:`check_gaps`);
        ``None``: the initial one. [m]
    model : {"nonlinear", "linearised"}, optional
        Model variant.

    Returns
    -------
    ndarray, shape (7,)
        Flapper centred and at rest, each nozzle pressure at its own blocked
        null :math:`P_r + (P_h - P_r)/(1 + a_k^2)` (:math:`P_1 = P_2` with equal
        gaps), spool at rest against its preload,
        :math:`P_b = P_r`.

    Raises
    ------
    InputRangeError
        On a bad clearance or model name.

    Notes
    -----
    The nozzle pressure solves the smoothed blocked-load balance
    :math:`Q_j(P_h - P_0) = Q_n(P_0 - P_r)` (Newton from the unsmoothed
    :math:`P_0 = P_r + (P_h - P_r)/(1 + a^2)`, eq 23); the linearised model uses the
    unsmoothed null. The spool rests where eq 7 balances with :math:`P_p = 0`,
    :math:`P_b = P_r`: :math:`x_v = -F_0/(k_h + k_s)`, or on a stop's penalty if
    that is beyond the stroke. With a spool feedback spring
    (:math:`K_w \ne 0`) the spring's torque :math:`-K_w x_v` deflects the
    flapper at rest: flapper angle and spool position solve the coupled balance
    by nested bisection, the nozzle pressures are the blocked nulls of the two
    deflected gaps.
    """
    x = check_gaps(valve, clearance)
    return np.array(_initial(_coefficients(valve, x, _check_model(model))))
