"""Engine commands of the ``valve-life`` command line: simulate, threshold, calibrate."""

from __future__ import annotations

import typer


def register(cli: typer.Typer) -> None:
    """Add the engine commands to ``cli``."""
