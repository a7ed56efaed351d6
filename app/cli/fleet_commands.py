"""Fleet command of the ``valve-life`` command line: recompute and rank every valve.

``valve-life fleet`` reads the database of ``VALVE_LIFE_DATABASE_URL``,
recomputes each valve's clearance and remaining life (with its Monte Carlo
quantiles) through the same services as ``GET /valves/{valve_id}/remaining-life``,
with a progress bar on stderr, and prints the valves ranked by remaining flight
cycles (fewest first). Valves without oil samples are counted apart.
"""

from __future__ import annotations

import json
from typing import Annotated, Any

import typer

PAGE = 1000


def _row_text(rank: int, e: dict[str, Any]) -> str:
    flag = "  FAILED" if e["failed"] else ""
    return (
        f"{rank:>5}  {e['valve_id']:<20} {e['valve_type']:<16} "
        f"{e['as_of_flight_cycles']:>12,} {e['clearance_um']:>10.3f} "
        f"{e['threshold_clearance_um']:>10.3f} {e['remaining_flight_cycles']:>12,} "
        f"{e['remaining_flight_cycles_p05']:>10,} "
        f"{e['remaining_flight_cycles_p95']:>10,}{flag}"
    )


HEADER = (
    f"{'rank':>5}  {'valve_id':<20} {'valve_type':<16} {'as_of_cycles':>12} "
    f"{'clear_um':>10} {'thresh_um':>10} {'remaining':>12} {'p05':>10} {'p95':>10}"
)


def fleet_command(
    scenario: Annotated[
        str, typer.Option(help="Forecast scenario: hold or schedule.")
    ] = "hold",
    limit: Annotated[
        int, typer.Option(min=1, help="Print at most this many valves.")
    ] = 50,
    below_flight_cycles: Annotated[
        int | None,
        typer.Option(min=0, help="Only valves with fewer remaining flight cycles."),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
    progress: Annotated[
        bool, typer.Option(help="Show a progress bar on stderr.")
    ] = True,
) -> None:
    """Recompute every valve's remaining life and print the ranking."""
    from tqdm import tqdm

    from app.core.config import get_settings
    from app.core.db import Database, make_engine
    from app.core.errors import AppError, NoSamples
    from app.prognosis import life
    from app.prognosis import valves as valve_service
    from app.records.state import ServiceState

    if scenario not in ("hold", "schedule"):
        raise typer.BadParameter("scenario must be 'hold' or 'schedule'")
    settings = get_settings()
    db = Database(make_engine(settings.database_url))
    state = ServiceState(settings, db)
    entries: list[dict[str, Any]] = []
    without: list[str] = []
    errors: list[dict[str, str]] = []
    try:
        with db.read() as session:
            total = int(
                valve_service.list_valves(
                    session, aircraft_registration=None, limit=1, offset=0
                )["count"]
            )
        with tqdm(total=total, desc="fleet", unit="valve", disable=not progress) as bar:
            for offset in range(0, total, PAGE):
                with db.read() as session:
                    page = valve_service.list_valves(
                        session, aircraft_registration=None, limit=PAGE, offset=offset
                    )["data"]
                for v in page:
                    vid = v["valve_id"]
                    try:
                        with db.read() as session:
                            rl = life.remaining_life(
                                state, session, vid, scenario=scenario
                            )
                    except NoSamples:
                        without.append(vid)
                    except AppError as exc:
                        errors.append({"valve_id": vid, "error": exc.detail})
                    else:
                        entries.append(
                            {
                                **rl,
                                "valve_type": v["valve_type"],
                                "aircraft_registration": v["aircraft_registration"],
                            }
                        )
                    bar.update(1)
    finally:
        db.dispose()
    entries.sort(key=lambda e: (e["remaining_flight_cycles"], e["valve_id"]))
    if below_flight_cycles is not None:
        entries = [
            e for e in entries if e["remaining_flight_cycles"] < below_flight_cycles
        ]
    shown = entries[:limit]
    if as_json:
        typer.echo(
            json.dumps(
                {
                    "scenario": scenario,
                    "valves": total,
                    "ranked": len(entries),
                    "valves_without_samples": without,
                    "errors": errors,
                    "data": shown,
                },
                indent=2,
                default=str,
            )
        )
        return
    failed = sum(1 for e in entries if e["failed"])
    typer.echo(
        f"{total} valves: {len(entries)} ranked ({scenario} scenario), "
        f"{len(without)} without oil samples, {failed} failed (past the "
        f"threshold), {len(errors)} not evaluated (model errors)"
    )
    if shown:
        typer.echo(HEADER)
        for rank, e in enumerate(shown, start=1):
            typer.echo(_row_text(rank, e))
    if len(entries) > len(shown):
        typer.echo(f"... {len(entries) - len(shown)} more (--limit)")
    for err in errors:
        typer.echo(f"error: {err['valve_id']}: {err['error']}", err=True)


def register(cli: typer.Typer) -> None:
    """Add the fleet command to ``cli``."""
    cli.command("fleet")(fleet_command)
