"""The compiled Jacobian fills one array in place; public results never alias it."""

from __future__ import annotations

import numpy as np

from engine import commands as cm
from engine import jacobian as jac
from engine import model as mo
from engine.parameters import PAPER_VALVE


def test_jacobian_returns_a_new_array_each_call() -> None:
    cmd = cm.CurrentCommand.step(0.06)
    ya = mo.initial_state(PAPER_VALVE)
    yb = np.array([52.5e-6 / 0.017, 0.3, 6e6, 2e6, 115.5e-6, 0.01, 10e6])
    ja = jac.jacobian(0.1, ya, PAPER_VALVE, None, cmd)
    kept = ja.copy()
    jb = jac.jacobian(0.1, yb, PAPER_VALVE, None, cmd)
    assert ja is not jb
    assert np.array_equal(ja, kept)
    assert not np.array_equal(ja, jb)


def test_jacobian_entries_reset_when_contact_and_edges_release() -> None:
    # In contact, on a stop and with an edge open, then back at rest: the state-
    # dependent entries of the reused array must all be rewritten.
    cmd = cm.CurrentCommand.step(0.06)
    rest = mo.initial_state(PAPER_VALVE)
    before = jac.jacobian(0.0, rest, PAPER_VALVE, None, cmd)
    jac.jacobian(
        0.1,
        [52.5e-6 / 0.017, 0.3, 6e6, 2e6, 115.5e-6, 0.01, 10e6],
        PAPER_VALVE,
        None,
        cmd,
    )
    after = jac.jacobian(0.0, rest, PAPER_VALVE, None, cmd)
    assert np.array_equal(before, after)
