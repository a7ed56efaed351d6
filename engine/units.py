"""SI conversion factors as named constants.

Inside :mod:`engine` every quantity is SI. Values that cross a boundary (HTTP, the
database, CSV, plots) carry their unit in their name, and are converted with these
factors at exactly one place (the service packages of ``app``: records,
prognosis, planning, pages)::

    clearance = body.clearance_um * MICROMETRE
    body.brake_pressure_mpa = pressure / MEGAPASCAL

This module imports nothing.
"""

__all__ = [
    "MEGAPASCAL",
    "MICROMETRE",
    "MILLIAMPERE",
    "MILLILITRE",
    "MILLIMETRE",
    "MILLISECOND",
    "MINUTE",
    "PERCENT",
]

MICROMETRE = 1e-6
"""One micrometre. [m]"""

MILLIMETRE = 1e-3
"""One millimetre. [m]"""

MEGAPASCAL = 1e6
"""One megapascal. [Pa]"""

MILLIAMPERE = 1e-3
"""One milliampere. [A]"""

MILLISECOND = 1e-3
"""One millisecond. [s]"""

MILLILITRE = 1e-6
"""One millilitre. [m³]"""

MINUTE = 60.0
"""One minute. [s]"""

PERCENT = 1e-2
"""One per cent, as a fraction. [1]"""
