"""Output formats of the plots (no matplotlib here: importing this is cheap)."""

from __future__ import annotations

from typing import Literal

Format = Literal["svg", "png"]
FORMATS: tuple[Format, ...] = ("svg", "png")
MEDIA_TYPES: dict[Format, str] = {"svg": "image/svg+xml", "png": "image/png"}
NO_SAMPLES = "No oil samples yet"
"""How a picture of a valve without oil samples starts its message."""
