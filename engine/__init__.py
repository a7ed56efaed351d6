"""valve-life engine: pure numerics for nozzle-flapper pressure servo valve wear.

No web, no database: this package imports only numpy, scipy and the standard library.
Everything inside is SI. See ``docs/model.md`` for the model and its sources.
"""

from engine.exceptions import EngineError, InputRangeError, IntegrationError
from engine.parameters import PAPER_VALVE, PRESETS, STEEL_VALVE, ValveType, get_preset

__all__ = [
    "PAPER_VALVE",
    "PRESETS",
    "STEEL_VALVE",
    "EngineError",
    "InputRangeError",
    "IntegrationError",
    "ValveType",
    "get_preset",
]
