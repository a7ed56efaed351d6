"""valve-life engine: pure numerics for nozzle-flapper pressure servo valve wear.

No web, no database: this package imports only numpy, scipy and the standard library.
Everything inside is SI (m, Pa, A, s, kg). One module a concept:

- :mod:`engine.parameters`: frozen valve-type parameter sets and the presets;
- :mod:`engine.orifice`: orifice and nozzle-flapper flow equations (eqs 9, 21-23);
- :mod:`engine.commands`: the coil-current command;
- :mod:`engine.model`: the valve's equations (eqs 1-10, 21-23), their coefficients
  and right-hand side; :mod:`engine.contact`: contact and stop penalties;
- :mod:`engine.jacobian`: their analytic Jacobian;
- :mod:`engine.integrators`: LSODA and Rosenbrock integration;
- :mod:`engine.dynamics`: :func:`~engine.dynamics.simulate`, the front door of the
  dynamics;
- :mod:`engine.quasi_static`: the quasi-static curve and settled states;
- :mod:`engine.metrics`: rise and fall time, overshoot, errors, dead zone,
  hysteresis, linearity;
- :mod:`engine.threshold`: the failure threshold clearance (eq 24), health;
- :mod:`engine.calibration`: least-squares calibration against published targets;
- :mod:`engine.contamination`: oil cleanliness classes and codes;
- :mod:`engine.erosion`: erosion rate against distance and contamination
  (eqs 18-20, Figs 10-16);
- :mod:`engine.life`: service life (eqs 25-27, Table 4), depth per cycle and the
  exposure-clearance wear map;
- :mod:`engine.history`: a valve's own oil-sample history and its clearance;
- :mod:`engine.forecast`: remaining life under a forecast of the oil;
- :mod:`engine.uncertainty`: Monte Carlo uncertainty of the remaining life;
- :mod:`engine.fleet`: remaining life of many valves at once, vectorised.

See ``docs/model.md`` for the model and its sources. The names below are the
everyday entry points; each module's ``__all__`` lists the rest.
"""

from engine.commands import CurrentCommand
from engine.contamination import class_from_counts, erosion_level, parse_class
from engine.dynamics import simulate
from engine.erosion import dynamic_erosion_rate, erosion_rate
from engine.exceptions import EngineError, InputRangeError, IntegrationError
from engine.fleet import fleet_remaining_life
from engine.forecast import remaining_life
from engine.history import clearance_history
from engine.life import service_life
from engine.metrics import step_metrics, valve_static_metrics
from engine.parameters import PAPER_VALVE, PRESETS, STEEL_VALVE, ValveType, get_preset
from engine.quasi_static import static_characteristic
from engine.threshold import failure_threshold, health
from engine.uncertainty import remaining_life_distribution

__all__ = [
    "PAPER_VALVE",
    "PRESETS",
    "STEEL_VALVE",
    "CurrentCommand",
    "EngineError",
    "InputRangeError",
    "IntegrationError",
    "ValveType",
    "class_from_counts",
    "clearance_history",
    "dynamic_erosion_rate",
    "erosion_level",
    "erosion_rate",
    "failure_threshold",
    "fleet_remaining_life",
    "get_preset",
    "health",
    "parse_class",
    "remaining_life",
    "remaining_life_distribution",
    "service_life",
    "simulate",
    "static_characteristic",
    "step_metrics",
    "valve_static_metrics",
]
