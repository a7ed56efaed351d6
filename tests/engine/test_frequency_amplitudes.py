"""The frequency response at stated amplitudes, and its tables read off-grid."""

import numpy as np
import pytest

from engine import frequency
from engine.exceptions import InputRangeError
from engine.parameters import STEEL_VALVE
from engine.units import MICROMETRE, MILLIAMPERE


def test_only_tabulated_amplitudes_are_accepted():
    assert frequency.TABULATED_AMPLITUDES == pytest.approx((1.5e-3, 3e-3, 6e-3, 12e-3))
    assert frequency.check_amplitude(3.0 * MILLIAMPERE) == 3e-3
    for bad in (5e-3, 0.0, -6e-3, float("nan")):
        with pytest.raises(InputRangeError, match=r"1\.5, 3, 6, 12 mA"):
            frequency.check_amplitude(bad)
    with pytest.raises(InputRangeError):
        frequency.frequency_table(STEEL_VALVE, 5e-3)


def test_table_read_off_grid_agrees_with_a_direct_computation():
    """Read at 53 um (between the 52 and 54 um nodes, on the wear path), the
    table is within 0.5 dB and 3 degrees of the response computed there."""
    table = frequency.frequency_table(STEEL_VALVE)
    assert table.amplitude == frequency.DEFAULT_AMPLITUDE
    off = 53.0 * MICROMETRE
    assert off not in table.clearances
    at = table.at(off)
    direct = frequency.frequency_response(STEEL_VALVE, at["clearance_by_nozzle"])
    new = frequency.frequency_response(STEEL_VALVE)
    gain_db = 20.0 * np.log10(direct.gain / new.gain[0])
    assert np.abs(at["gain_db"] - gain_db).max() < 0.5
    assert np.abs(at["phase_deg"] - direct.phase_deg).max() < 3.0
    assert at["bandwidth"] == pytest.approx(direct.bandwidth, abs=1.0)
    assert at["phase_90"] == pytest.approx(direct.phase_90, abs=1.0)
