"""Dynamics of the nozzle-flapper pressure servo valve (eqs 1-10; model.md section 2).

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
       - r A_p (P_1 - P_2) + T_c  \\qquad (1\\text{-}4),
       \\quad K_f = 8 \\pi r^2 C_p^2 (P_h - P_r) x_{d0}\\\\
   \\dot P_1 &= \\frac{E_y}{V_p + A_v x_v}(Q_{j1} - Q_{n1} - A_v v_v), \\quad
   \\dot P_2 = \\frac{E_y}{V_p - A_v x_v}(Q_{j2} - Q_{n2} + A_v v_v)\\\\
   m_v \\dot v_v &= A_v (P_1 - P_2) - A_f (P_b - P_r) - F_0 - (k_h + k_s) x_v
       - B_v v_v - F_f \\tanh(v_v / v_0) + F_{stop}  \\qquad (7)\\\\
   \\dot P_b &= \\frac{E_y}{V_t}(Q_s - Q_r)  \\qquad (9, 10)

with :math:`Q_{n1} \\propto x_{d0} - x_d` (positive :math:`x_d = r\\theta` closes
nozzle 1), :math:`Q_s = C_v W \\max(x_v - x_0, 0)\\sqrt{2/\\rho}\\,
\\mathrm{ssqrt}(P_h - P_b)` and :math:`Q_r = C_v W \\max(-x_v - x_0, 0)
\\sqrt{2/\\rho}\\,\\mathrm{ssqrt}(P_b - P_r)`. Contact and stop forces are stiff
penalties, :math:`F = -k\\delta - c\\,\\dot\\delta\\,\\min(\\delta/\\delta_c, 1)` for a
penetration :math:`\\delta > 0` (continuous force, :math:`\\delta_c` = 1 µm).

Integration (:func:`simulate`): by default ODEPACK's LSODA [3]_ through
:func:`scipy.integrate.odeint` with the analytic Jacobian (:func:`jacobian`),
which runs implicit BDF formulas with Newton iteration while the problem is stiff;
or (``method="rosenbrock"``) a pure-Python Rosenbrock method, Shampine's L-stable
ode23s pair [2]_, with the same Jacobian on scaled states and cubic Hermite output.
Both step exactly onto the breakpoints of the piecewise-linear current. A failed
integration raises :class:`~engine.exceptions.IntegrationError`; nothing is
returned.

References
----------
.. [1] Paper: "Research on the Dynamic Erosion Wear Characteristics of a Nozzle
   Flapper Pressure Servo Valve Used in Aircraft Brake System", eqs 1-10, 21-23.
.. [2] L. F. Shampine and M. W. Reichelt, "The MATLAB ODE suite," *SIAM J. Sci.
   Comput.*, vol. 18, no. 1, pp. 1-22, 1997, :doi:`10.1137/S1064827594276424`.
.. [3] L. R. Petzold, "Automatic selection of methods for solving stiff and nonstiff
   systems of ordinary differential equations," *SIAM J. Sci. Stat. Comput.*,
   vol. 4, no. 1, pp. 136-148, 1983, :doi:`10.1137/0904010`.
"""

from __future__ import annotations

import bisect
import functools
import itertools
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from math import sqrt, tanh
from typing import Literal, NamedTuple, cast, overload

import numpy as np
import numpy.typing as npt
from scipy.integrate import odeint

from engine.exceptions import InputRangeError, IntegrationError
from engine.orifice import DEFAULT_SMOOTHING_PRESSURE
from engine.parameters import ValveType

__all__ = [
    "MAX_CLEARANCE_FACTOR",
    "STATE_NAMES",
    "CurrentCommand",
    "SettledState",
    "SimulationResult",
    "StaticCharacteristic",
    "check_clearance",
    "initial_state",
    "jacobian",
    "rhs",
    "settled_state",
    "simulate",
    "static_characteristic",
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

_SCALE = np.array([1e-3, 1.0, 1e6, 1e6, 1e-4, 1e-2, 1e6])
"""Scale of each state for the integrator (a typical magnitude)."""

_CONTACT_RAMP = 1e-6
"""Penetration over which contact damping builds up, :math:`\\delta_c`. [m]"""


# --------------------------------------------------------------------------------------
# Input: the coil current
# --------------------------------------------------------------------------------------


def _finite(name: str, value: float, allowed: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
        raise InputRangeError(name, value, allowed)
    v = float(value)
    if not math.isfinite(v):
        raise InputRangeError(name, value, allowed)
    return v


@dataclass(frozen=True, slots=True)
class CurrentCommand:
    """Piecewise-linear coil current :math:`i(t)`, an ideal current source.

    Attributes
    ----------
    times : tuple of float
        Breakpoint times, non-decreasing; a time given twice marks a jump (the
        current takes the second value from that instant on). [s]
    currents : tuple of float
        Current at each breakpoint; held constant before the first and after the
        last breakpoint. [A]

    Raises
    ------
    InputRangeError
        If the tuples differ in length or are empty, a value is not finite, the
        times decrease, or a time appears more than twice.
    """

    times: tuple[float, ...]
    currents: tuple[float, ...]

    def __post_init__(self) -> None:
        times = tuple(_finite("times", t, "finite times [s]") for t in self.times)
        currents = tuple(
            _finite("currents", c, "finite currents [A]") for c in self.currents
        )
        if not times or len(times) != len(currents):
            raise InputRangeError(
                "currents",
                len(currents),
                f"as many currents as times ({len(times)}), at least one",
            )
        for k in range(1, len(times)):
            if times[k] < times[k - 1]:
                raise InputRangeError(
                    "times", self.times, "non-decreasing breakpoint times [s]"
                )
            if k >= 2 and times[k] == times[k - 2]:
                raise InputRangeError(
                    "times", self.times, "each breakpoint time at most twice (a jump)"
                )
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "currents", currents)

    # constructors -------------------------------------------------------------------
    @classmethod
    def step(cls, amplitude: float, start: float = 0.0) -> CurrentCommand:
        """Build a step from zero to ``amplitude`` at ``start``.

        Parameters
        ----------
        amplitude : float
            Current after the step. [A]
        start : float, optional
            Time of the step. [s]

        Returns
        -------
        CurrentCommand
            The command.
        """
        return cls((start, start), (0.0, amplitude))

    @classmethod
    def square_wave(
        cls, amplitude: float = 0.06, width: float = 0.2, start: float = 0.0
    ) -> CurrentCommand:
        """Build a single rectangular pulse, the paper's test signal (60 mA, 0.2 s).

        Parameters
        ----------
        amplitude : float, optional
            Pulse current (default 60 mA). [A]
        width : float, optional
            Pulse width (default 0.2 s), > 0. [s]
        start : float, optional
            Time of the rising edge. [s]

        Returns
        -------
        CurrentCommand
            The command.

        Raises
        ------
        InputRangeError
            If ``width`` is not positive.
        """
        w = _finite("width", width, "width > 0 s")
        if w <= 0.0:
            raise InputRangeError("width", width, "width > 0 s")
        end = start + w
        return cls((start, start, end, end), (0.0, amplitude, amplitude, 0.0))

    @classmethod
    def triangle(cls, peak: float, rate: float, start: float = 0.0) -> CurrentCommand:
        """Build a triangular sweep 0 -> ``peak`` -> 0 at a constant ``rate``.

        Parameters
        ----------
        peak : float
            Peak current, > 0. [A]
        rate : float
            Sweep rate, > 0 (the paper's static test: 1.2 mA/s). [A s⁻¹]
        start : float, optional
            Start of the sweep. [s]

        Returns
        -------
        CurrentCommand
            The command.

        Raises
        ------
        InputRangeError
            If ``peak`` or ``rate`` is not positive.
        """
        p = _finite("peak", peak, "peak > 0 A")
        r = _finite("rate", rate, "rate > 0 A/s")
        if p <= 0.0:
            raise InputRangeError("peak", peak, "peak > 0 A")
        if r <= 0.0:
            raise InputRangeError("rate", rate, "rate > 0 A/s")
        half = p / r
        return cls((start, start + half, start + 2 * half), (0.0, p, 0.0))

    @classmethod
    def piecewise_linear(
        cls, times: Sequence[float], currents: Sequence[float]
    ) -> CurrentCommand:
        """Build a piecewise-linear current through the given breakpoints.

        Parameters
        ----------
        times : sequence of float
            Non-decreasing breakpoint times (a repeated time is a jump). [s]
        currents : sequence of float
            Current at each breakpoint. [A]

        Returns
        -------
        CurrentCommand
            The command.

        Raises
        ------
        InputRangeError
            If the sequences differ in length or are empty, a value is not finite,
            the times decrease, or a time appears more than twice.
        """
        return cls(tuple(float(t) for t in times), tuple(float(c) for c in currents))

    # evaluation ---------------------------------------------------------------------
    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Distinct breakpoint times, increasing; the integrator steps onto each. [s]"""
        return tuple(sorted(set(self.times)))

    @overload
    def __call__(self, t: float) -> float: ...

    @overload
    def __call__(self, t: FloatArray) -> FloatArray: ...

    def __call__(self, t: float | FloatArray) -> float | FloatArray:
        """Evaluate the current (right-continuous at a jump).

        Parameters
        ----------
        t : float or ndarray
            Time. [s]

        Returns
        -------
        float or ndarray
            Current. [A]
        """
        return self.current(t)

    @overload
    def current(self, t: float) -> float: ...

    @overload
    def current(self, t: FloatArray) -> FloatArray: ...

    def current(self, t: float | FloatArray) -> float | FloatArray:
        """Evaluate the current, vectorised, right-continuous at a jump.

        Parameters
        ----------
        t : float or ndarray
            Time. [s]

        Returns
        -------
        float or ndarray
            Current. [A]

        Notes
        -----
        For :math:`t_k \\le t < t_{k+1}`,

        .. math:: i(t) = i_k + \\frac{t - t_k}{t_{k+1} - t_k}(i_{k+1} - i_k),

        :math:`i_k` taken as the second value at a repeated time (a jump), and
        :math:`i(t) = i_0` before the first, the last current after the last
        breakpoint.
        """
        if isinstance(t, int | float):
            return self._scalar(float(t))
        times = np.asarray(self.times)
        currents = np.asarray(self.currents)
        tt = np.asarray(t, dtype=float)
        k = np.searchsorted(times, tt, side="right")  # times[k-1] <= t < times[k]
        k0 = np.clip(k - 1, 0, len(times) - 1)
        k1 = np.clip(k, 0, len(times) - 1)
        t0 = times[k0]
        t1 = times[k1]
        dt = t1 - t0
        frac = np.where(dt > 0.0, (tt - t0) / np.where(dt > 0.0, dt, 1.0), 0.0)
        frac = np.clip(frac, 0.0, 1.0)
        out = currents[k0] + frac * (currents[k1] - currents[k0])
        out = np.where(k == 0, currents[0], out)
        if np.ndim(t) == 0:
            return float(out)
        return np.asarray(out, dtype=float)

    def _scalar(self, t: float) -> float:
        times, currents = self.times, self.currents
        k = bisect.bisect_right(times, t)  # times[k-1] <= t < times[k]
        if k == 0:
            return currents[0]
        if k == len(times):
            return currents[-1]
        t0, t1 = times[k - 1], times[k]
        c0, c1 = currents[k - 1], currents[k]
        if t1 <= t0:
            return c0
        return c0 + (t - t0) / (t1 - t0) * (c1 - c0)

    def segments(self, t0: float, t1: float) -> list[tuple[float, float, float, float]]:
        """Split ``[t0, t1]`` at the breakpoints into linear pieces.

        Parameters
        ----------
        t0, t1 : float
            Interval, ``t0 < t1``. [s]

        Returns
        -------
        list of tuple
            ``(start, end, current_at_start, slope)`` of each piece, with the
            current right-continuous at ``start``. [s, s, A, A s⁻¹]
        """
        cuts = [t0] + [b for b in self.breakpoints if t0 < b < t1] + [t1]
        out = []
        for a, b in itertools.pairwise(cuts):
            if not b > a:
                continue
            ia = self._scalar(a)
            # left limit at b: the first current listed at b, else interpolated
            k = bisect.bisect_left(self.times, b)
            if k < len(self.times) and self.times[k] == b:
                ib = self.currents[k]
            else:
                ib = self._scalar(b)
            out.append((a, b, ia, (ib - ia) / (b - a)))
        return out


# --------------------------------------------------------------------------------------
# Model coefficients
# --------------------------------------------------------------------------------------


class _Coefficients(NamedTuple):
    """Scalars of the right-hand side, precomputed for one valve and clearance."""

    inertia: float
    torque_constant: float
    net_stiffness: float
    armature_damping: float
    flapper_length: float
    nozzle_area: float
    clearance: float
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


def _coefficients(valve: ValveType, clearance: float, model: str) -> _Coefficients:
    tm, pi_, sp, su = valve.torque_motor, valve.pilot, valve.spool, valve.supply
    oil = valve.oil
    dp = su.supply_pressure - su.return_pressure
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
        flapper_length=pi_.flapper_length,
        nozzle_area=pi_.nozzle_area,
        clearance=clearance,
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


# --------------------------------------------------------------------------------------
# Right-hand side and Jacobian (scalar math: this is the hot path)
# --------------------------------------------------------------------------------------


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
    r = m.flapper_length
    rj = r * inv_j  # contact force on the tip -> angular acceleration
    x0 = m.clearance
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
    ramp = _CONTACT_RAMP

    def f(y: FloatArray, t: float, i0: float, slope: float, t0: float) -> list[float]:
        # Python floats: arithmetic on NumPy scalars would be three times slower
        th, om, p1, p2, xv, vv, pb = y.tolist()
        xd = r * th
        pp = p1 - p2
        dom = kt * (i0 + slope * (t - t0)) - kn * th - ba * om - rap * pp
        # flapper-nozzle contact: penalty on the tip, continuous at first touch
        pen = xd - x0
        if pen > 0.0:
            w = pen / ramp if pen < ramp else 1.0
            dom -= rj * (ck * pen + cc * r * om * w)
        else:
            pen = -xd - x0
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
            g = x0 + xd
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
    ramp = _CONTACT_RAMP
    jac = np.zeros((7, 7))
    jac[0, 1] = 1.0
    jac[1, 2] = -r * m.nozzle_area * inv_j
    jac[1, 3] = r * m.nozzle_area * inv_j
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
            pen = -xd - x0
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
            g2 = x0 + xd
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
            ch = math.cosh(vv / fv)
            dvv -= fr * im / (fv * ch * ch)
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
    clearance: float | None,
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
    clearance : float or None
        Zero-position clearance :math:`x_{d0}`; ``None``: the initial one. [m]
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
           + T_c \\qquad (1\\text{-}4)\\\\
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
    x = check_clearance(valve, clearance)
    tt = _finite("t", t, "a finite time [s]")
    m = _coefficients(valve, x, _check_model(model))
    return np.array(_rhs_list(_check_state(y), command.current(tt), m))


def jacobian(
    t: float,
    y: npt.ArrayLike,
    valve: ValveType,
    clearance: float | None,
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
    clearance : float or None
        Zero-position clearance; ``None``: the initial one. [m]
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
    x = check_clearance(valve, clearance)
    tt = _finite("t", t, "a finite time [s]")
    m = _coefficients(valve, x, _check_model(model))
    return _jac_array(_check_state(y), command.current(tt), m)


def _initial(m: _Coefficients) -> list[float]:
    if m.linear:
        p0 = m.null_pressure
    else:
        a2 = (m.perimeter * m.clearance / m.fixed) ** 2
        p0 = m.ret + (m.supply - m.ret) / (1.0 + a2)
        # Newton polish on the smoothed flow balance Q_j(P) = Q_n(P)
        cn = m.perimeter * m.clearance
        for _ in range(4):
            g = m.fixed * _ss(m.supply - p0, m.delta) - cn * _ss(p0 - m.ret, m.delta)
            dg = -m.fixed * _dss(m.supply - p0, m.delta) - cn * _dss(
                p0 - m.ret, m.delta
            )
            p0 -= g / dg
    xv = -m.preload / m.spring
    if xv < -m.stop_neg:
        xv = -(m.preload + m.stop_k * m.stop_neg) / (m.spring + m.stop_k)
    elif xv > m.stop_pos:
        xv = (-m.preload + m.stop_k * m.stop_pos) / (m.spring + m.stop_k)
    return [0.0, 0.0, p0, p0, xv, 0.0, m.ret]


def initial_state(
    valve: ValveType,
    clearance: float | None = None,
    *,
    model: ModelName = "nonlinear",
) -> FloatArray:
    """Compute the rest state at zero current (model.md section 2).

    Parameters
    ----------
    valve : ValveType
        Valve parameters.
    clearance : float or None, optional
        Zero-position clearance; ``None``: the initial one. [m]
    model : {"nonlinear", "linearised"}, optional
        Model variant.

    Returns
    -------
    ndarray, shape (7,)
        Flapper centred and at rest, :math:`P_1 = P_2` at the blocked null
        :math:`P_r + (P_h - P_r)/(1 + a^2)`, spool at rest against its preload,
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
    that is beyond the stroke.
    """
    x = check_clearance(valve, clearance)
    return np.array(_initial(_coefficients(valve, x, _check_model(model))))


# --------------------------------------------------------------------------------------
# Integrator: Rosenbrock ode23s with analytic Jacobian
# --------------------------------------------------------------------------------------

_D = 1.0 / (2.0 + math.sqrt(2.0))
_E32 = 6.0 + math.sqrt(2.0)


class _Trajectory(NamedTuple):
    t: FloatArray
    y: FloatArray
    f: FloatArray
    steps: int
    rejected: int


def _integrate(
    m: _Coefficients,
    command: CurrentCommand,
    y0: list[float],
    duration: float,
    rtol: float,
    atol: float,
    max_steps: int,
) -> _Trajectory:
    scale = _SCALE
    inv_scale = 1.0 / scale
    # scaled Jacobian: Jz = D^-1 J D
    jscale = np.outer(inv_scale, scale)
    eye = np.eye(7)
    ts: list[float] = []
    ys: list[FloatArray] = []
    fs: list[FloatArray] = []
    steps = 0
    rejected = 0
    z = np.array(y0) * inv_scale
    h = 1e-6
    fun = _compile_rhs(m)
    for a, b, ia, slope in command.segments(0.0, duration):
        t = a
        fz = np.array(fun(z * scale, a, ia, slope, a)) * inv_scale
        # a knot at each segment start; at a breakpoint it repeats the time of the
        # previous segment's last knot with the right-limit derivative
        ts.append(t)
        ys.append(z)
        fs.append(fz)
        tdz = np.zeros(7)
        tdz[1] = m.torque_constant * slope / m.inertia * inv_scale[1]
        h = min(max(h, 1e-7), b - a)
        while t < b:
            if steps + rejected > max_steps:
                raise IntegrationError(
                    f"integration did not finish: more than {max_steps} steps at "
                    f"t = {t:.6g} s of {duration:g} s (clearance {m.clearance:.4g} m)"
                )
            last = False
            if t + h >= b - 1e-12 * max(1.0, abs(b)):
                h = b - t
                last = True
            i_t = ia + slope * (t - a)
            jz = _jac_array(z * scale, i_t, m) * jscale
            w = eye - (h * _D) * jz
            try:
                winv = np.linalg.inv(w)
            except np.linalg.LinAlgError as exc:
                raise IntegrationError(
                    f"singular iteration matrix at t = {t:.6g} s"
                ) from exc
            k1 = winv @ (fz + (h * _D) * tdz)
            f1 = np.array(fun((z + 0.5 * h * k1) * scale, t + 0.5 * h, ia, slope, a))
            f1 *= inv_scale
            k2 = winv @ (f1 - k1) + k1
            znew = z + h * k2
            f2 = np.array(fun(znew * scale, t + h, ia, slope, a)) * inv_scale
            k3 = winv @ (f2 - _E32 * (k2 - f1) - 2.0 * (k1 - fz) + (h * _D) * tdz)
            err_vec = (h / 6.0) * (k1 - 2.0 * k2 + k3)
            tol = atol + rtol * np.maximum(np.abs(z), np.abs(znew))
            err = float(np.sqrt(np.mean((err_vec / tol) ** 2)))
            if not math.isfinite(err):
                err = 1e10
            if err <= 1.0:
                t = b if last else t + h
                z = znew
                fz = f2
                ts.append(t)
                ys.append(z)
                fs.append(fz)
                steps += 1
                fac = 5.0 if err == 0.0 else min(5.0, 0.9 * err ** (-1.0 / 3.0))
                h = h * max(fac, 0.2)
            else:
                rejected += 1
                h = h * max(0.2, 0.9 * err ** (-1.0 / 3.0))
                if h < 1e-14 * max(1.0, abs(t)):
                    raise IntegrationError(
                        f"step size underflow at t = {t:.6g} s "
                        f"(clearance {m.clearance:.4g} m)"
                    )
    ta = np.array(ts)
    ya = np.array(ys) * scale
    fa = np.array(fs) * scale
    if not np.all(np.isfinite(ya)):
        raise IntegrationError("integration produced non-finite states")
    return _Trajectory(ta, ya, fa, steps, rejected)


def _integrate_odepack(
    m: _Coefficients,
    command: CurrentCommand,
    y0: list[float],
    t_out: FloatArray,
    rtol: float,
    atol: float,
    max_steps: int,
) -> tuple[FloatArray, int, int, int]:
    """Integrate with ODEPACK's LSODA (analytic Jacobian), piece by piece."""
    out = np.empty((len(t_out), 7))
    y = np.array(y0)
    atol_vec = atol * _SCALE
    steps = nfe = nje = 0
    duration = float(t_out[-1])
    filled = 0
    fun = _compile_rhs(m)
    jac = _compile_jac(m)  # fills one array in place; odeint copies it

    for a, b, ia, slope in command.segments(0.0, duration):
        last = b >= duration
        inside = t_out[filled:]
        inside = inside[inside <= b] if last else inside[inside < b]
        times = np.concatenate(([a], inside, [b]))
        with warnings.catch_warnings():
            # a failure is reported through infodict and raised below
            warnings.simplefilter("ignore")
            sol, info = odeint(
                fun,
                y,
                times,
                args=(ia, slope, a),
                Dfun=jac,
                rtol=rtol,
                atol=atol_vec,
                full_output=True,
                mxstep=max_steps,
                tcrit=np.array([b]),
                h0=1e-7,
            )
        message = str(info["message"])
        if message != "Integration successful." or not np.all(np.isfinite(sol)):
            reached = float(info["tcur"][-1]) if len(info["tcur"]) else a
            raise IntegrationError(
                f"integration failed at t = {reached:.6g} s (clearance "
                f"{m.clearance:.4g} m, step budget {max_steps} steps per piece): "
                f"{message}"
            )
        k = len(inside)
        out[filled : filled + k] = sol[1 : 1 + k]
        filled += k
        y = sol[-1]
        steps += int(info["nst"][-1])
        nfe += int(info["nfe"][-1])
        nje += int(info["nje"][-1])
    if filled != len(t_out):  # pragma: no cover - guarded by construction
        raise IntegrationError("output grid not covered by the integration")
    return out, steps, nfe, nje


def _hermite(traj: _Trajectory, t_out: FloatArray) -> FloatArray:
    """Cubic Hermite interpolation of the accepted steps at ``t_out``."""
    t, y, f = traj.t, traj.y, traj.f
    k = np.searchsorted(t, t_out, side="right") - 1
    k = np.clip(k, 0, len(t) - 2)
    # at a breakpoint two knots share a time: skip zero-length intervals
    h = t[k + 1] - t[k]
    zero = h <= 0.0
    k = np.where(zero & (k + 2 < len(t)), k + 1, k)
    h = t[k + 1] - t[k]
    hs = np.where(h > 0.0, h, 1.0)
    s = ((t_out - t[k]) / hs)[:, None]
    hh = hs[:, None]
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    out = h00 * y[k] + h10 * hh * f[k] + h01 * y[k + 1] + h11 * hh * f[k + 1]
    return np.asarray(out, dtype=float)


# --------------------------------------------------------------------------------------
# Public simulation API
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class SimulationResult:
    """Result of :func:`simulate`, sampled on a uniform time grid (SI).

    Attributes
    ----------
    t : ndarray
        Sample times, from 0 to the duration. [s]
    current : ndarray
        Coil current :math:`i`. [A]
    brake_pressure : ndarray
        Brake pressure :math:`P_b`. [Pa]
    flapper_offset : ndarray
        Flapper offset :math:`x_d = r\\theta`; positive closes nozzle 1, so the
        approached nozzle distance is ``clearance - flapper_offset``. [m]
    spool_position : ndarray
        Spool displacement :math:`x_v`. [m]
    nozzle_pressure_1, nozzle_pressure_2 : ndarray
        Nozzle back pressures :math:`P_1, P_2`. [Pa]
    clearance : float
        Zero-position clearance :math:`x_{d0}` simulated. [m]
    model : str
        ``"nonlinear"`` or ``"linearised"``.
    command : CurrentCommand
        The coil current command.
    states : ndarray, shape (n, 7)
        Every state at every sample (columns :data:`STATE_NAMES`).
    method : str
        Integrator used (``"bdf"`` or ``"rosenbrock"``).
    steps : int
        Accepted integrator steps.
    function_evaluations : int
        Right-hand-side evaluations.
    jacobian_evaluations : int
        Analytic Jacobian evaluations.
    """

    t: FloatArray
    current: FloatArray
    brake_pressure: FloatArray
    flapper_offset: FloatArray
    spool_position: FloatArray
    nozzle_pressure_1: FloatArray
    nozzle_pressure_2: FloatArray
    clearance: float
    model: str
    command: CurrentCommand
    states: FloatArray
    method: str
    steps: int
    function_evaluations: int
    jacobian_evaluations: int


def simulate(
    valve: ValveType,
    command: CurrentCommand,
    duration: float,
    *,
    clearance: float | None = None,
    model: ModelName = "nonlinear",
    points: int | None = None,
    rtol: float = 1e-4,
    atol: float = 1e-4,
    method: Literal["bdf", "rosenbrock"] = "bdf",
    max_steps: int = 100_000,
) -> SimulationResult:
    """Simulate the valve's response to a coil-current command (eqs 1-10).

    Parameters
    ----------
    valve : ValveType
        Valve parameters.
    command : CurrentCommand
        Coil current :math:`i(t)`.
    duration : float
        Simulated time from the rest state at t = 0, ``1e-9 <= duration <= 1e4``.
        [s]
    clearance : float or None, optional
        Zero-position clearance :math:`x_{d0}`; default the valve's initial one,
        allowed ``0 < clearance <= 2 * initial``. [m]
    model : {"nonlinear", "linearised"}, optional
        Model variant (default ``"nonlinear"``).
    points : int or None, optional
        Number of uniformly spaced output samples including both ends, >= 2;
        default one per 0.1 ms (at least 201, at most 20001).
    rtol : float, optional
        Relative tolerance of the local error, ``1e-8 <= rtol <= 1e-1``.
    atol : float, optional
        Absolute tolerance on the scaled states (1 mrad, 1 rad/s, 1 MPa, 0.1 mm,
        1 cm/s, 1 MPa per unit), ``1e-10 <= atol <= 1e-1``.
    method : {"bdf", "rosenbrock"}, optional
        ``"bdf"`` (default): ODEPACK's LSODA through :func:`scipy.integrate.odeint`
        with the analytic Jacobian (compiled per coefficient set, filled in
        place), which runs the implicit BDF formulas (Newton iteration on
        :func:`jacobian`) while the problem is stiff and Adams formulas where it
        is not, its step loop compiled. ``"rosenbrock"``: the
        pure-Python L-stable Rosenbrock pair ode23s [2]_, also with the analytic
        Jacobian (an independent cross-check, slower).
    max_steps : int, optional
        Step budget per piece of the command; exceeding it raises
        :class:`IntegrationError`.

    Returns
    -------
    SimulationResult
        Time histories of current, brake pressure, flapper offset, spool position
        and both nozzle pressures.

    Raises
    ------
    InputRangeError
        On a bad clearance, duration, points, tolerance or model name.
    IntegrationError
        If the integration fails (step budget exceeded, step-size underflow,
        non-finite states); no partial result is returned.

    Notes
    -----
    Integrates eqs 1-10 (:func:`rhs`; model.md section 2) from
    :func:`initial_state`. Both integrators step exactly onto each breakpoint of
    ``command`` (each linear piece is integrated on its own, the next one
    restarting from the state reached), and both use the analytic Jacobian
    (:func:`jacobian`). The local error test is, per component,

    .. math:: |e_k| \\le \\mathrm{rtol}\\,|y_k| + \\mathrm{atol}\\,s_k

    with the state scales :math:`s = (10^{-3}, 1, 10^6, 10^6, 10^{-4}, 10^{-2},
    10^6)` in SI; at the default ``rtol = atol = 1e-4`` the brake pressure of the
    paper's pulse is within 0.003 MPa of a converged solution (model.md
    section 3).
    """
    x = check_clearance(valve, clearance)
    _check_model(model)
    dur = _finite("duration", duration, "1e-9 s <= duration <= 1e4 s")
    if not 1e-9 <= dur <= 1e4:
        raise InputRangeError("duration", duration, "1e-9 s <= duration <= 1e4 s")
    if points is None:
        n = int(min(20001, max(201, round(dur / 1e-4) + 1)))
    else:
        if isinstance(points, bool) or not isinstance(points, int | np.integer):
            raise InputRangeError("points", points, "an integer >= 2")
        n = int(points)
        if n < 2 or n > 10_000_000:
            raise InputRangeError("points", points, "an integer 2 <= points <= 1e7")
    rt = _finite("rtol", rtol, "1e-8 <= rtol <= 1e-1")
    if not 1e-8 <= rt <= 1e-1:
        raise InputRangeError("rtol", rtol, "1e-8 <= rtol <= 1e-1")
    at = _finite("atol", atol, "1e-10 <= atol <= 1e-1")
    if not 1e-10 <= at <= 1e-1:
        raise InputRangeError("atol", atol, "1e-10 <= atol <= 1e-1")
    if method not in ("bdf", "rosenbrock"):
        raise InputRangeError("method", method, "'bdf' or 'rosenbrock'")
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise InputRangeError("max_steps", max_steps, "an integer >= 1")
    m = _coefficients(valve, x, model)
    t_out = np.linspace(0.0, dur, n)
    if method == "bdf":
        ys, steps, nfe, nje = _integrate_odepack(
            m, command, _initial(m), t_out, rt, at, max_steps
        )
    else:
        traj = _integrate(m, command, _initial(m), dur, rt, at, max_steps)
        ys = _hermite(traj, t_out)
        steps = traj.steps
        nfe = 1 + 3 * (traj.steps + traj.rejected)
        nje = traj.steps + traj.rejected
    return SimulationResult(
        t=t_out,
        current=np.asarray(command.current(t_out), dtype=float),
        brake_pressure=ys[:, 6].copy(),
        flapper_offset=ys[:, 0] * m.flapper_length,
        spool_position=ys[:, 4].copy(),
        nozzle_pressure_1=ys[:, 2].copy(),
        nozzle_pressure_2=ys[:, 3].copy(),
        clearance=x,
        model=model,
        command=command,
        states=ys,
        method=method,
        steps=steps,
        function_evaluations=nfe,
        jacobian_evaluations=nje,
    )


# --------------------------------------------------------------------------------------
# Quasi-static algebraic solver
# --------------------------------------------------------------------------------------


def _pilot_pressure_difference(theta: FloatArray, m: _Coefficients) -> FloatArray:
    """Blocked-load :math:`P_1 - P_2` at flapper angle ``theta`` (flows balanced)."""
    r = m.flapper_length
    if m.linear:
        return np.asarray(m.kqp / m.kcp * r * theta, dtype=float)
    cj2 = m.fixed * m.fixed
    g1 = np.maximum(m.clearance - r * theta, 0.0)
    g2 = np.maximum(m.clearance + r * theta, 0.0)
    c1 = (m.perimeter * g1) ** 2
    c2 = (m.perimeter * g2) ** 2
    dp = m.supply - m.ret
    return np.asarray(dp * (cj2 / (cj2 + c1) - cj2 / (cj2 + c2)), dtype=float)


def _nozzle_pressures(
    theta: FloatArray, m: _Coefficients
) -> tuple[FloatArray, FloatArray]:
    r = m.flapper_length
    if m.linear:
        pp = _pilot_pressure_difference(theta, m)
        return m.null_pressure + 0.5 * pp, m.null_pressure - 0.5 * pp
    cj2 = m.fixed * m.fixed
    g1 = np.maximum(m.clearance - r * theta, 0.0)
    g2 = np.maximum(m.clearance + r * theta, 0.0)
    dp = m.supply - m.ret
    p1 = m.ret + dp * cj2 / (cj2 + (m.perimeter * g1) ** 2)
    p2 = m.ret + dp * cj2 / (cj2 + (m.perimeter * g2) ** 2)
    return p1, p2


def _equilibrium_angle(currents: FloatArray, m: _Coefficients) -> FloatArray:
    """Flapper angle where the armature torques balance (eqs 1-4, omega = 0).

    Vectorised bisection on the monotone torque balance
    :math:`K_t i - K_{net}\\theta - r A_p P_p(\\theta) + T_c(\\theta) = 0`.
    """
    r = m.flapper_length
    limit = 4.0 * m.clearance / r
    lo = np.full(currents.shape, -limit)
    hi = np.full(currents.shape, limit)

    def torque(th: FloatArray) -> FloatArray:
        xd = r * th
        contact = -m.contact_k * np.maximum(xd - m.clearance, 0.0)
        contact += m.contact_k * np.maximum(-xd - m.clearance, 0.0)
        out = (
            m.torque_constant * currents
            - m.net_stiffness * th
            - r * m.nozzle_area * _pilot_pressure_difference(th, m)
            + r * contact
        )
        return np.asarray(out, dtype=float)

    for _ in range(60):
        mid = 0.5 * (lo + hi)
        pos = torque(mid) > 0.0
        lo = np.where(pos, mid, lo)
        hi = np.where(pos, hi, mid)
    return np.asarray(0.5 * (lo + hi), dtype=float)


def _spool_balance_position(drive: float, pb: float, m: _Coefficients) -> float:
    """Spool position where forces balance at brake pressure ``pb`` (with stops)."""
    net = drive - m.feedback_area * (pb - m.ret)
    xv = net / m.spring
    if xv > m.stop_pos:
        xv = (net + m.stop_k * m.stop_pos) / (m.spring + m.stop_k)
    elif xv < -m.stop_neg:
        xv = (net - m.stop_k * m.stop_neg) / (m.spring + m.stop_k)
    return xv


def _quasi_static_sweep(
    drive: FloatArray, m: _Coefficients, pb0: float
) -> tuple[FloatArray, FloatArray]:
    """Brake pressure and spool position along a slow sweep of spool drive force.

    With both metering edges closed (|x_v| <= x_0) the blind cavity holds its
    pressure; otherwise the open edge fills or drains it until the spool returns to
    that edge (or the pressure reaches P_h or P_r).
    """
    pb = pb0
    pbs = np.empty_like(drive)
    xvs = np.empty_like(drive)
    k, af, x0 = m.spring, m.feedback_area, m.overlap
    for n, g in enumerate(drive.tolist()):
        xv = _spool_balance_position(g, pb, m)
        if xv > x0:
            pb = min(m.ret + (g - k * x0) / af, m.supply)
            xv = _spool_balance_position(g, pb, m)
        elif xv < -x0:
            pb = max(m.ret + (g + k * x0) / af, m.ret)
            xv = _spool_balance_position(g, pb, m)
        pbs[n] = pb
        xvs[n] = xv
    return pbs, xvs


@dataclass(frozen=True, slots=True, eq=False)
class StaticCharacteristic:
    """Quasi-static pressure-current characteristic (Fig 4; model.md section 3).

    Attributes
    ----------
    currents : ndarray
        Increasing coil currents of the sweep. [A]
    rising : ndarray
        Brake pressure on the rising branch (sweep up from rest). [Pa]
    falling : ndarray
        Brake pressure on the falling branch (sweep back down from the top). [Pa]
    spool_rising, spool_falling : ndarray
        Spool position on each branch. [m]
    flapper_offset : ndarray
        Settled flapper offset (the same on both branches). [m]
    clearance : float
        Zero-position clearance. [m]
    model : str
        Model variant.
    """

    currents: FloatArray
    rising: FloatArray
    falling: FloatArray
    spool_rising: FloatArray
    spool_falling: FloatArray
    flapper_offset: FloatArray
    clearance: float
    model: str


def _check_currents(currents: npt.ArrayLike) -> FloatArray:
    arr = np.asarray(currents, dtype=float)
    allowed = "a 1-D array of at least 2 finite, increasing currents >= 0 A"
    if arr.ndim != 1 or arr.size < 2 or not np.all(np.isfinite(arr)):
        raise InputRangeError("currents", currents, allowed)
    if np.any(np.diff(arr) <= 0.0) or arr[0] < 0.0:
        raise InputRangeError("currents", currents, allowed)
    return arr


def static_characteristic(
    valve: ValveType,
    currents: npt.ArrayLike,
    *,
    clearance: float | None = None,
    model: ModelName = "nonlinear",
) -> StaticCharacteristic:
    """Compute the quasi-static brake pressure against current, both directions.

    Parameters
    ----------
    valve : ValveType
        Valve parameters.
    currents : array_like
        Increasing currents >= 0 of the sweep (at least 2). The rising branch starts
        from the rest state (P_b = P_r) at ``currents[0]``; the falling branch
        returns from the last current. [A]
    clearance : float or None, optional
        Zero-position clearance, ``0 < clearance <= 2 * initial``; default the
        initial one. [m]
    model : {"nonlinear", "linearised"}, optional
        Model variant.

    Returns
    -------
    StaticCharacteristic
        Rising and falling branches; their difference is the hysteresis that the
        spool overlap causes.

    Raises
    ------
    InputRangeError
        On bad currents, clearance or model name.

    Notes
    -----
    The algebraic limit of the model for a sweep slow against every time constant
    (the 1.2 mA/s sweep of model.md section 3). At each current the armature
    torque balance (eqs 1-4) with blocked-load pilot pressures (flows through
    fixed orifice and nozzle equal) gives :math:`P_p`, and the spool force
    balance (eq 7) gives :math:`x_v` for the cavity pressure held. While
    :math:`|x_v| \\le x_0` both edges are closed and the blind cavity (eq 10) keeps
    its pressure; otherwise the open edge moves :math:`P_b` until the spool is
    back on that edge:
    :math:`P_b = P_r + (A_v P_p - F_0 \\mp (k_h + k_s) x_0)/A_f`, clipped to
    :math:`[P_r, P_h]`. The band between the branches is
    :math:`2 (k_h + k_s) x_0 / A_f`.
    """
    x = check_clearance(valve, clearance)
    m = _coefficients(valve, x, _check_model(model))
    cur = _check_currents(currents)
    theta = _equilibrium_angle(cur, m)
    pp = _pilot_pressure_difference(theta, m)
    drive = m.control_area * pp - m.preload
    rest = _initial(m)
    up, xv_up = _quasi_static_sweep(drive, m, rest[6])
    down_r, xv_down_r = _quasi_static_sweep(drive[::-1].copy(), m, float(up[-1]))
    return StaticCharacteristic(
        currents=cur,
        rising=up,
        falling=down_r[::-1].copy(),
        spool_rising=xv_up,
        spool_falling=xv_down_r[::-1].copy(),
        flapper_offset=theta * m.flapper_length,
        clearance=x,
        model=model,
    )


@dataclass(frozen=True, slots=True, eq=False)
class SettledState:
    """Algebraic equilibrium of the valve at a held current.

    Attributes
    ----------
    current : float
        Coil current. [A]
    state : ndarray, shape (7,)
        Equilibrium state (columns :data:`STATE_NAMES`; velocities zero).
    brake_pressure : float
        Settled brake pressure. [Pa]
    flapper_offset : float
        Settled flapper offset. [m]
    spool_position : float
        Settled spool position. [m]
    clearance : float
        Zero-position clearance. [m]
    """

    current: float
    state: FloatArray
    brake_pressure: float
    flapper_offset: float
    spool_position: float
    clearance: float


def settled_state(
    valve: ValveType,
    current: float,
    clearance: float | None = None,
    *,
    branch: Literal["rising", "falling"] = "rising",
    model: ModelName = "nonlinear",
) -> SettledState:
    """Compute the equilibrium reached when ``current`` is approached slowly.

    Parameters
    ----------
    valve : ValveType
        Valve parameters.
    current : float
        Held coil current, ``0 <= current <= 10 * rated``. [A]
    clearance : float or None, optional
        Zero-position clearance; default the initial one. [m]
    branch : {"rising", "falling"}, optional
        Approach from below (from rest) or from above (from the rated current, or
        from ``current`` itself when it is above the rated current).
    model : {"nonlinear", "linearised"}, optional
        Model variant.

    Returns
    -------
    SettledState
        The equilibrium.

    Raises
    ------
    InputRangeError
        On a bad current, clearance, branch or model name.

    Notes
    -----
    Uses the quasi-static solver of :func:`static_characteristic` on a sweep of
    401 points ending at ``current`` (801 for the falling branch): the armature
    torque balance (eqs 1-4 with :math:`\\omega = 0`), the blocked-load nozzle
    pressures :math:`P_{1,2} = P_r + (P_h - P_r)\\,C_j^2 A_j^2/(C_j^2 A_j^2 +
    (C_p \\pi d_N L_{d1,2})^2)`, and the spool force balance (eq 7) with the
    overlap band holding :math:`P_b` (eq 10).
    """
    rated = valve.supply.rated_current
    c = _finite("current", current, f"0 <= current <= {10 * rated:g} A")
    if not 0.0 <= c <= 10 * rated:
        raise InputRangeError("current", current, f"0 <= current <= {10 * rated:g} A")
    if branch not in ("rising", "falling"):
        raise InputRangeError("branch", branch, "'rising' or 'falling'")
    top = max(c, rated)
    if branch == "rising":
        grid = np.linspace(0.0, c, 401) if c > 0.0 else np.array([0.0, 1e-12])
        sc = static_characteristic(valve, grid, clearance=clearance, model=model)
        k = -1 if c > 0.0 else 0
        pb = float(sc.rising[k])
        xv = float(sc.spool_rising[k])
        xd = float(sc.flapper_offset[k])
    else:
        grid = np.linspace(0.0, top, 801)
        grid = np.unique(np.append(grid, c))
        sc = static_characteristic(valve, grid, clearance=clearance, model=model)
        k = int(np.searchsorted(grid, c))
        pb = float(sc.falling[k])
        xv = float(sc.spool_falling[k])
        xd = float(sc.flapper_offset[k])
    m = _coefficients(valve, sc.clearance, model)
    theta = np.array([xd / m.flapper_length])
    p1, p2 = _nozzle_pressures(theta, m)
    state = np.array([theta[0], 0.0, float(p1[0]), float(p2[0]), xv, 0.0, pb])
    return SettledState(
        current=c,
        state=state,
        brake_pressure=pb,
        flapper_offset=xd,
        spool_position=xv,
        clearance=sc.clearance,
    )
