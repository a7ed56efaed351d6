"""Service commands of the ``valve-life`` command line: serve, db."""

from __future__ import annotations

import typer


def register(cli: typer.Typer) -> None:
    """Add the service commands to ``cli``."""
