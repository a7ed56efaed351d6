"""Engine commands of the ``valve-life`` command line: simulate, threshold, calibrate.

Numbers printed carry their unit in their name (``rise_time_ms``); the engine
works in SI and the conversion happens here, with the :mod:`engine.units`
factors.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from engine.calibration import CalibrationTargets, calibrate
from engine.exceptions import EngineError
from engine.metrics import pulse_metrics, valve_static_metrics
from engine.parameters import get_preset
from engine.threshold import failure_threshold
from engine.units import MEGAPASCAL, MICROMETRE, MILLIAMPERE, MILLISECOND, PERCENT

_UNITS = {
    "threshold_clearance": ("threshold_clearance_um", MICROMETRE),
    "rise_time": ("rise_time_ms", MILLISECOND),
    "fall_time": ("fall_time_ms", MILLISECOND),
    "overshoot": ("overshoot_pct", PERCENT),
    "steady_state_error": ("steady_state_error_pct", PERCENT),
    "dead_zone": ("dead_zone_ma", MILLIAMPERE),
    "hysteresis": ("hysteresis_pct", PERCENT),
    "linearity": ("linearity_pct", PERCENT),
    "flapper_steady": ("flapper_steady_um", MICROMETRE),
    "flapper_peak": ("flapper_peak_um", MICROMETRE),
}


def _emit(data: dict[str, Any], as_json: bool) -> None:
    if as_json:
        typer.echo(json.dumps(data, indent=2))
        return
    width = max(len(k) for k in data)
    for key, value in data.items():
        if isinstance(value, float):
            typer.echo(f"{key:<{width}}  {value:.4g}")
        elif isinstance(value, dict):
            typer.echo(f"{key}:")
            for k2, v2 in value.items():
                typer.echo(f"  {k2}: {v2}")
        else:
            typer.echo(f"{key:<{width}}  {value}")


def _scaled(value: float | None, factor: float) -> float | None:
    return None if value is None else value / factor


def simulate_command(
    clearance_um: Annotated[
        float, typer.Option(help="Nozzle-flapper clearance [um].")
    ] = 50.0,
    current_ma: Annotated[float, typer.Option(help="Pulse current [mA].")] = 60.0,
    pulse_width_s: Annotated[float, typer.Option(help="Pulse width [s].")] = 0.2,
    duration_s: Annotated[float, typer.Option(help="Simulated time [s].")] = 0.4,
    valve_type: Annotated[str, typer.Option(help="Preset valve type.")] = "nfpsv-paper",
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Simulate the square-wave test and print the step and static metrics."""
    try:
        valve = get_preset(valve_type)
        clearance = clearance_um * MICROMETRE
        m = pulse_metrics(
            valve,
            clearance,
            amplitude=current_ma * MILLIAMPERE,
            width=pulse_width_s,
            duration=duration_s,
        )
        s = valve_static_metrics(valve, clearance)
    except EngineError as exc:
        raise typer.BadParameter(str(exc)) from exc
    data: dict[str, Any] = {
        "valve_type": valve.name,
        "clearance_um": clearance_um,
        "current_ma": current_ma,
        "final_brake_pressure_mpa": m.final_pressure / MEGAPASCAL,
        "rise_time_ms": m.rise_time / MILLISECOND,
        "rise_time_0_90_ms": m.rise_time_0_90 / MILLISECOND,
        "fall_time_ms": _scaled(m.fall_time, MILLISECOND),
        "fall_time_0_90_ms": _scaled(m.fall_time_0_90, MILLISECOND),
        "overshoot_pct": m.overshoot / PERCENT,
        "steady_state_error_pct": m.steady_state_error / PERCENT,
        "regulation_time_ms": m.regulation_time / MILLISECOND,
        "regulation_time_2pct_ms": m.regulation_time_2pct / MILLISECOND,
        "flapper_peak_um": m.flapper_peak / MICROMETRE,
        "flapper_steady_um": m.flapper_steady / MICROMETRE,
        "dead_zone_ma": s.dead_zone / MILLIAMPERE,
        "hysteresis_pct": s.hysteresis / PERCENT,
        "linearity_pct": s.linearity / PERCENT,
    }
    _emit(data, as_json)


def threshold_command(
    valve_type: Annotated[str, typer.Option(help="Preset valve type.")] = "nfpsv-paper",
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Print the eq 24 failure threshold and each criterion's clearance."""
    try:
        r = failure_threshold(get_preset(valve_type))
    except EngineError as exc:
        raise typer.BadParameter(str(exc)) from exc
    data: dict[str, Any] = {
        "valve_type": valve_type,
        "threshold_clearance_um": r.clearance / MICROMETRE,
        "governing_criterion": r.governing_criterion,
        "brake_pressure_at_threshold_mpa": _scaled(r.brake_pressure, MEGAPASCAL),
        "initial_regulation_time_ms": _scaled(r.initial_regulation_time, MILLISECOND),
        "criteria": {
            name: {
                ("limit_ms" if name == "regulation_time" else "limit_pct"): (
                    c.limit / (MILLISECOND if name == "regulation_time" else PERCENT)
                ),
                "clearance_um": _scaled(c.clearance, MICROMETRE),
            }
            for name, c in r.criteria.items()
        },
    }
    _emit(data, as_json)


def calibrate_command(
    targets: Annotated[
        Path | None, typer.Option(help="Targets file (.toml or .json).")
    ] = None,
    valve_type: Annotated[str, typer.Option(help="Starting preset.")] = "nfpsv-paper",
    max_evaluations: Annotated[
        int, typer.Option(help="Budget of model evaluations.")
    ] = 2000,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Fit the calibrated parameters to the targets and print the report."""
    from tqdm import tqdm

    try:
        tg = (
            CalibrationTargets()
            if targets is None
            else CalibrationTargets.from_file(targets)
        )
        with tqdm(desc="calibrate (model evaluations)", disable=as_json) as bar:

            def progress(n: int, cost: float) -> None:
                bar.update(1)
                bar.set_postfix(cost=f"{cost:.3g}")

            rep = calibrate(
                get_preset(valve_type),
                tg,
                max_evaluations=max_evaluations,
                callback=progress,
            )
    except EngineError as exc:
        raise typer.BadParameter(str(exc)) from exc
    lines = {}
    for t in rep.targets:
        key, factor = _UNITS[t.name]
        lines[key] = {
            "target": t.target / factor,
            "achieved": t.achieved / factor,
            "residual": t.residual,
        }
    data: dict[str, Any] = {
        "parameters_si": dict(rep.parameters),
        "initial_parameters_si": dict(rep.initial_parameters),
        "targets": lines,
        "governing_criterion": rep.governing_criterion,
        "cost": rep.cost,
        "evaluations": rep.evaluations,
        "success": rep.success,
        "missed": rep.missed,
        "message": rep.message,
    }
    if as_json:
        typer.echo(json.dumps(data, indent=2))
        return
    typer.echo("fitted parameters (SI):")
    for k, v in rep.parameters.items():
        typer.echo(f"  {k:<34} {v:.6g}   (from {rep.initial_parameters[k]:.6g})")
    typer.echo("targets:                        target     achieved   residual")
    for k, line in lines.items():
        typer.echo(
            f"  {k:<28} {line['target']:9.4g}  {line['achieved']:9.4g}"
            f"  {line['residual']:8.3g}"
        )
    typer.echo(
        f"governing criterion: {rep.governing_criterion}; cost {rep.cost:.4g}; "
        f"{rep.evaluations} evaluations; {rep.message}"
    )


def register(cli: typer.Typer) -> None:
    """Add the engine commands to ``cli``.

    Parameters
    ----------
    cli : typer.Typer
        The ``valve-life`` application.
    """
    cli.command("simulate")(simulate_command)
    cli.command("threshold")(threshold_command)
    cli.command("calibrate")(calibrate_command)
