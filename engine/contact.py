"""Contact and stroke-stop penalty forces (model.md section 2).

The flapper touching a nozzle and the spool reaching a stroke stop are stiff
penalties on the penetration :math:`\\delta > 0`,

.. math:: F = -k\\,\\delta - c\\,\\dot\\delta\\,\\min(\\delta/\\delta_c, 1),

a force continuous at first touch (the damping builds up over the ramp
:math:`\\delta_c` = :data:`CONTACT_RAMP`). The right-hand side
(:mod:`engine.model`) and the Jacobian (:mod:`engine.jacobian`) inline this law in
their scalar hot paths (a function call would cost a tenth of the right-hand side);
:func:`penalty_force` is the reference they are tested against.
"""

from __future__ import annotations

__all__ = ["CONTACT_RAMP", "penalty_force"]

CONTACT_RAMP = 1e-6
"""Penetration over which contact damping builds up, :math:`\\delta_c`. [m]"""


def penalty_force(
    penetration: float, rate: float, stiffness: float, damping: float
) -> float:
    """Compute the penalty force of a contact or stop (opposing the penetration).

    Parameters
    ----------
    penetration : float
        Penetration :math:`\\delta`; no force unless > 0. [m]
    rate : float
        Penetration rate :math:`\\dot\\delta`. [m s⁻¹]
    stiffness : float
        Penalty stiffness :math:`k`. [N m⁻¹]
    damping : float
        Penalty damping :math:`c`. [N s m⁻¹]

    Returns
    -------
    float
        Force along the penetration direction, :math:`-k\\delta -
        c\\dot\\delta\\min(\\delta/\\delta_c, 1)` for :math:`\\delta > 0`,
        else 0. [N]
    """
    if penetration <= 0.0:
        return 0.0
    w = penetration / CONTACT_RAMP if penetration < CONTACT_RAMP else 1.0
    return -(stiffness * penetration + damping * rate * w)
