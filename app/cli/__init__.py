"""The ``valve-life`` command line.

Engine commands (``simulate``, ``threshold``, ``calibrate``) live in
:mod:`app.cli.engine_commands`; service commands (``serve``, ``db``) in
:mod:`app.cli.service_commands`.
"""

from __future__ import annotations

import typer

from app.cli import engine_commands, fleet_commands, service_commands

cli = typer.Typer(
    name="valve-life",
    help="Wear-out prediction for nozzle-flapper pressure servo valves.",
    no_args_is_help=True,
    add_completion=False,
)
engine_commands.register(cli)
service_commands.register(cli)
fleet_commands.register(cli)


def main() -> None:
    """Run the ``valve-life`` command line."""
    cli()
