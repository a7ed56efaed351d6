"""Quasi-static (algebraic) limit of the valve model (eqs 1-4, 7, 10; Fig 4).

For a current swept slowly against every time constant the valve passes through
equilibria: the armature torque balance with blocked-load pilot pressures, the
spool force balance, and the blind brake cavity holding its pressure inside the
spool overlap. :func:`static_characteristic` gives the pressure-current curve of
both sweep directions, :func:`settled_state` one equilibrium.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from engine import compiled
from engine.commands import _finite
from engine.exceptions import InputRangeError
from engine.model import (
    ModelName,
    _check_model,
    _Coefficients,
    _coefficients,
    _initial,
    check_gaps,
)
from engine.parameters import ValveType

__all__ = [
    "SettledState",
    "StaticCharacteristic",
    "null_current",
    "settled_state",
    "static_characteristic",
]

FloatArray = npt.NDArray[np.float64]


def _pilot_pressure_difference(theta: FloatArray, m: _Coefficients) -> FloatArray:
    """Blocked-load :math:`P_1 - P_2` at flapper angle ``theta`` (flows balanced)."""
    r = m.flapper_length
    if m.linear:
        return np.asarray(m.kqp / m.kcp * r * theta, dtype=float)
    cj2 = m.fixed * m.fixed
    g1 = np.maximum(m.clearance - r * theta, 0.0)
    g2 = np.maximum(m.clearance_2 + r * theta, 0.0)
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
    g2 = np.maximum(m.clearance_2 + r * theta, 0.0)
    dp = m.supply - m.ret
    p1 = m.ret + dp * cj2 / (cj2 + (m.perimeter * g1) ** 2)
    p2 = m.ret + dp * cj2 / (cj2 + (m.perimeter * g2) ** 2)
    return p1, p2


def _equilibrium_angle(currents: FloatArray, m: _Coefficients) -> FloatArray:
    """Flapper angle where the armature torques balance (eqs 1-4, omega = 0).

    The compiled mirror (:func:`engine.compiled.equilibrium_angle`) of
    :func:`_equilibrium_angle_reference`, equal to round-off.
    """
    cur = np.ascontiguousarray(currents, dtype=np.float64)
    return compiled.equilibrium_angle(cur.ravel(), compiled.pack(m)).reshape(cur.shape)


def _equilibrium_angle_reference(currents: FloatArray, m: _Coefficients) -> FloatArray:
    """Flapper angle where the armature torques balance (eqs 1-4, omega = 0).

    Vectorised bisection on the monotone torque balance
    :math:`K_t i - K_{net}\\theta - r A_p P_p(\\theta) + T_c(\\theta) = 0`
    (60 halvings of ``[-limit, limit]``): the reference of
    :func:`_equilibrium_angle`.
    """
    r = m.flapper_length
    limit = 4.0 * max(m.clearance, m.clearance_2) / r
    lo = np.full(currents.shape, -limit)
    hi = np.full(currents.shape, limit)

    def torque(th: FloatArray) -> FloatArray:
        xd = r * th
        contact = -m.contact_k * np.maximum(xd - m.clearance, 0.0)
        contact += m.contact_k * np.maximum(-xd - m.clearance_2, 0.0)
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
        Settled flapper offset on the rising branch (the same on both branches
        without a spool feedback spring). [m]
    clearance : float
        Zero-position clearance (the mean of the two gaps). [m]
    model : str
        Model variant.
    clearance_by_nozzle : tuple of float
        Gaps of nozzle 1 and nozzle 2 (equal unless eroded one-sidedly). [m]
    flapper_offset_falling : ndarray or None
        Settled flapper offset on the falling branch with a spool feedback
        spring; ``None``: ``flapper_offset`` (the same on both branches). [m]
    """

    currents: FloatArray
    rising: FloatArray
    falling: FloatArray
    spool_rising: FloatArray
    spool_falling: FloatArray
    flapper_offset: FloatArray
    clearance: float
    model: str
    clearance_by_nozzle: tuple[float, float] = (math.nan, math.nan)
    flapper_offset_falling: FloatArray | None = None


def _wired_sweep(
    cur: FloatArray,
    m: _Coefficients,
    pb0: float,
    falling: bool,
    *,
    reference: bool = False,
) -> tuple[FloatArray, ...]:
    r"""Quasi-static sweep with a spool feedback spring (torque :math:`-K_w x_v`).

    The armature balance at current :math:`i` and spool position :math:`x_v` is
    the one without the spring at the effective current :math:`i - K_w x_v/K_t`.
    The supply edge closes (:math:`x_v = x_0`) at
    :math:`P_b^{\uparrow}(i) = P_r + (D(i - K_w x_0/K_t) - k x_0)/A_f` and the
    return edge (:math:`x_v = -x_0`) at
    :math:`P_b^{\downarrow}(i) = P_r + (D(i + K_w x_0/K_t) + k x_0)/A_f`, with the
    spool drive :math:`D = A_v P_p - F_0`; between them the cavity holds its
    pressure. Spool position and flapper angle then solve the spool balance by
    bisection on a fine table of :math:`D`. ``reference``: the numpy reference
    of each compiled step (the tests hold the two equal).
    """
    angle = _equilibrium_angle_reference if reference else _equilibrium_angle
    branch = _wired_branch_reference if reference else _wired_branch
    w = m.spool_feedback / m.torque_constant
    x0, k, af = m.overlap, m.spring, m.feedback_area

    def drive(i_eff: FloatArray) -> FloatArray:
        th = angle(i_eff, m)
        return np.asarray(
            m.control_area * _pilot_pressure_difference(th, m) - m.preload, dtype=float
        )

    edges = (
        m.ret + (drive(cur - w * x0) - k * x0) / af,
        m.ret + (drive(cur + w * x0) + k * x0) / af,
    )
    span = w * (max(m.stop_pos, m.stop_neg) + 1e-5)
    table_i = np.linspace(float(cur[0]) - span, float(cur[-1]) + span, 4001)
    table = (table_i, drive(table_i))
    idx = np.arange(cur.size, dtype=np.int64)
    up, xv_up = branch(idx, pb0, cur, w, edges, table, m)
    if falling:
        down, xv_down = branch(idx[::-1].copy(), float(up[-1]), cur, w, edges, table, m)
    else:
        down = np.full_like(up, math.nan)
        xv_down = np.full_like(up, math.nan)
    th_up = angle(cur - w * xv_up, m)
    th_down = angle(cur - w * xv_down, m) if falling else xv_down
    return up, down, xv_up, xv_down, th_up, th_down


def _wired_branch(
    order: npt.NDArray[np.int64],
    start: float,
    cur: FloatArray,
    w: float,
    edges: tuple[FloatArray, FloatArray],
    table: tuple[FloatArray, FloatArray],
    m: _Coefficients,
) -> tuple[FloatArray, FloatArray]:
    """One branch of :func:`_wired_sweep`: the compiled mirror
    (:func:`engine.compiled.wired_branch`) of :func:`_wired_branch_reference`,
    equal to round-off."""
    pbs, xvs = compiled.wired_branch(
        np.ascontiguousarray(order, dtype=np.int64),
        float(start),
        cur,
        float(w),
        edges[0],
        edges[1],
        table[0],
        table[1],
        compiled.pack(m),
    )
    return np.asarray(pbs, dtype=float), np.asarray(xvs, dtype=float)


def _wired_branch_reference(
    order: npt.NDArray[np.int64],
    start: float,
    cur: FloatArray,
    w: float,
    edges: tuple[FloatArray, FloatArray],
    table: tuple[FloatArray, FloatArray],
    m: _Coefficients,
) -> tuple[FloatArray, FloatArray]:
    """One branch of :func:`_wired_sweep` (the reference).

    Along ``order`` the cavity pressure stays between the edges' pressures
    ``edges = (up, down)`` (clipped to the supply and return); then at each
    current the spool balance
    :math:`D(i - w x_v) - A_f (P_b - P_r) = k x_v` (with the stops) by 50
    halvings, the drive :math:`D` interpolated in ``table`` (currents, drives).
    Returns the cavity pressures and the spool positions.
    """
    up_edge, down_edge = edges
    table_i, table_d = table
    k = m.spring
    pbs = np.empty(order.size)
    pb = start
    for n in order.astype(int).tolist():
        if pb < up_edge[n]:
            pb = min(float(up_edge[n]), m.supply)
        elif pb > down_edge[n]:
            pb = max(float(down_edge[n]), m.ret)
        pbs[n] = pb
    lo = np.full(cur.shape, -m.stop_neg - 1e-5)
    hi = np.full(cur.shape, m.stop_pos + 1e-5)
    for _ in range(50):
        xv = 0.5 * (lo + hi)
        net = np.interp(cur - w * xv, table_i, table_d) - m.feedback_area * (
            pbs - m.ret
        )
        bal = net / m.spring
        bal = np.where(
            bal > m.stop_pos, (net + m.stop_k * m.stop_pos) / (k + m.stop_k), bal
        )
        bal = np.where(
            bal < -m.stop_neg, (net - m.stop_k * m.stop_neg) / (k + m.stop_k), bal
        )
        ahead = bal > xv
        lo = np.where(ahead, xv, lo)
        hi = np.where(ahead, hi, xv)
    return pbs, np.asarray(0.5 * (lo + hi), dtype=float)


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
    clearance: float | tuple[float, float] | None = None,
    model: ModelName = "nonlinear",
    falling: bool = True,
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
    clearance : float, pair of float, or None, optional
        Zero-position clearance, ``0 < clearance <= 2 * initial``, or the two
        nozzle gaps (:func:`engine.model.check_gaps`); default the initial one.
        [m]
    model : {"nonlinear", "linearised"}, optional
        Model variant.
    falling : bool, optional
        Compute the falling branch too (default True); False leaves it NaN
        (what only needs the rising branch, e.g. the dead zone, saves its
        sweep).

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
    x = check_gaps(valve, clearance)
    m = _coefficients(valve, x, _check_model(model))
    cur = _check_currents(currents)
    offset_falling = None
    if m.spool_feedback:
        up, down, xv_up, xv_down, theta, th_down = _wired_sweep(
            cur, m, _initial(m)[6], falling
        )
        if falling:
            offset_falling = th_down * m.flapper_length
    else:
        theta = _equilibrium_angle(cur, m)
        pp = _pilot_pressure_difference(theta, m)
        drive = m.control_area * pp - m.preload
        rest = _initial(m)
        up, xv_up = _quasi_static_sweep(drive, m, rest[6])
        if falling:
            down_r, xv_down_r = _quasi_static_sweep(
                drive[::-1].copy(), m, float(up[-1])
            )
            down, xv_down = down_r[::-1].copy(), xv_down_r[::-1].copy()
        else:
            down = np.full_like(up, math.nan)
            xv_down = np.full_like(up, math.nan)
    return StaticCharacteristic(
        currents=cur,
        rising=up,
        falling=down,
        spool_rising=xv_up,
        spool_falling=xv_down,
        flapper_offset=theta * m.flapper_length,
        clearance=0.5 * (x[0] + x[1]),
        model=model,
        clearance_by_nozzle=x,
        flapper_offset_falling=offset_falling,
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
    clearance: float | tuple[float, float] | None = None,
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
        offsets = sc.flapper_offset_falling
        xd = float((sc.flapper_offset if offsets is None else offsets)[k])
    m = _coefficients(valve, sc.clearance_by_nozzle, model)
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


def null_current(
    valve: ValveType, clearance: float | tuple[float, float] | None = None
) -> float:
    """Coil current that balances the nozzle pressures (the null; its shift).

    Parameters
    ----------
    valve : ValveType
        Valve parameters.
    clearance : float, pair of float, or None, optional
        One clearance, or the gaps :math:`(x_{d01}, x_{d02})` after one-sided
        erosion; default the initial clearance. [m]

    Returns
    -------
    float
        :math:`i_0 = K_{net}\\,\\theta_0 / K_t` with
        :math:`\\theta_0 = (x_{d01} - x_{d02}) / (2 r)`: the current that holds the
        flapper where both curtains are equal, so :math:`P_1 = P_2` in the blocked
        pilot (eqs 1-4 with :math:`P_p = 0`). Zero with equal gaps; positive
        when nozzle 1's gap is the larger. [A]

    Raises
    ------
    InputRangeError
        On a bad clearance.
    """
    g1, g2 = check_gaps(valve, clearance)
    m = _coefficients(valve, (g1, g2), "nonlinear")
    theta = (g1 - g2) / (2.0 * m.flapper_length)
    return float(m.net_stiffness * theta / m.torque_constant)
