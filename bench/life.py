"""Benchmark of the remaining-life engine against its speed targets.

Prints
1. the time of one remaining-life answer with the default Monte Carlo draws
   (512 scrambled Sobol points) for a valve with 1000 oil samples (target
   <= 1 ms median), wall-clock and CPU (``time.process_time``), min
   and median of 1000 calls, without and with a threshold distribution (the
   service's call), with the machine's load average (the machine is shared:
   the CPU time and the minimum are the steadier figures);
2. the median time to rank a fleet of 10,000 valves x 20 samples by remaining
   cycles, vectorised (target <= 1 s), and its peak traced memory (target
   <= 500 MB, measured with tracemalloc, which sees numpy's buffers), and the
   process's peak RSS (resource.getrusage) for reference.

Per-type data (dynamic erosion rate, threshold) is computed once before timing,
as the service does; the timed calls run on the cached values.

Run: ``.venv/bin/python bench/life.py``
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import time
import tracemalloc
from pathlib import Path

import numpy as np

from engine.fleet import fleet_remaining_life
from engine.forecast import Forecast
from engine.life import failure_threshold_clearance, valve_depth_per_cycle
from engine.parameters import PAPER_VALVE
from engine.threshold_distribution import ThresholdDistribution
from engine.uncertainty import remaining_life_distribution

TABLES = Path(__file__).resolve().parents[1] / "app" / "data" / "preset_tables.json"


def history(
    rng: np.random.Generator, n: int, gap: tuple[int, int] = (50, 500)
) -> tuple[np.ndarray, np.ndarray]:
    """A plausible history: a sample every ``gap`` cycles, levels about 5 +- 1."""
    cycles = np.cumsum(rng.integers(*gap, n)).astype(np.float64)
    levels = np.clip(np.round(5.0 + rng.normal(0.0, 0.8, n)), 3, 8)
    return cycles, levels


def median_ms(fn, repeat: int) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """Median wall-clock and CPU time of ``fn`` over ``repeat`` calls. [ms]"""
    wall, cpu = timings_ms(fn, repeat)
    return statistics.median(wall), statistics.median(cpu)


def timings_ms(fn, repeat: int) -> tuple[list[float], list[float]]:  # type: ignore[no-untyped-def]
    """Wall-clock and CPU time of each of ``repeat`` calls of ``fn``. [ms]"""
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(1e3 * (time.perf_counter() - t0))
        cpu.append(1e3 * (time.process_time() - c0))
    return wall, cpu


def _min_median(values: list[float]) -> str:
    return f"min {min(values):.3f} / median {statistics.median(values):.3f} ms"


def main() -> None:
    rng = np.random.default_rng(2026)
    valve = PAPER_VALVE
    t0 = time.perf_counter()
    threshold = failure_threshold_clearance(valve)
    # warm the per-type caches (dynamic rate, threshold) once
    c1, l1 = history(rng, 1000, gap=(2, 20))  # ~11,000 cycles, not yet failed
    remaining_life_distribution(valve, c1, l1)
    print(
        f"per-type setup (threshold {threshold * 1e6:.2f} um, dynamic rate): "
        f"{time.perf_counter() - t0:.2f} s, once per valve type"
    )

    def single() -> None:
        remaining_life_distribution(valve, c1, l1, as_of_cycles=float(c1[-1]) + 100)

    d = remaining_life_distribution(valve, c1, l1, as_of_cycles=float(c1[-1]) + 100)
    wall, cpu = timings_ms(single, 1000)
    print(
        f"remaining life, 1000 samples, {d.uncertainty.draws} Sobol draws "
        f"(target <= 1 ms median), 1000 calls: wall {_min_median(wall)}, "
        f"CPU {_min_median(cpu)}; p05/p50/p95 = {d.remaining_p05:.0f}/"
        f"{d.remaining_p50:.0f}/{d.remaining_p95:.0f} cycles, deterministic "
        f"{d.deterministic.remaining_flight_cycles}"
    )
    # as the service calls it: the type's shipped threshold distribution, a
    # threshold and depth per cycle from the type's tables
    shipped = json.loads(TABLES.read_text(encoding="utf-8"))
    dist = ThresholdDistribution.from_dict(
        shipped["presets"]["nfpsv-paper"]["derived"]["threshold_distribution"]
    )
    k = valve_depth_per_cycle(valve)

    def service_like() -> None:
        remaining_life_distribution(
            valve,
            c1,
            l1,
            as_of_cycles=float(c1[-1]) + 100,
            threshold=threshold,
            depth_per_cycle=k,
            threshold_distribution=dist,
        )

    service_like()
    wall, cpu = timings_ms(service_like, 1000)
    print(
        f"  the same with the shipped threshold distribution "
        f"({dist.draws.shape[0]} x {dist.draws.shape[1]}), as the service calls it: "
        f"wall {_min_median(wall)}, CPU {_min_median(cpu)}"
    )

    n_valves, per = 10_000, 20
    parts = [history(rng, per) for _ in range(n_valves)]
    install = rng.integers(0, 40, n_valves).astype(np.float64)
    cycles = np.concatenate([c + i for (c, _), i in zip(parts, install, strict=True)])
    levels = np.concatenate([lv for _, lv in parts])
    offsets = np.arange(0, n_valves * per + 1, per)
    as_of = cycles[offsets[1:] - 1] + rng.integers(0, 2000, n_valves)
    x0 = np.full(n_valves, valve.pilot.initial_clearance)

    def fleet(scenario: str) -> np.ndarray:
        res = fleet_remaining_life(
            valve,
            cycles,
            levels,
            offsets,
            install_cycles=install,
            initial_clearance=x0,
            as_of_cycles=as_of,
            forecast=Forecast(scenario=scenario),  # type: ignore[arg-type]
        )
        return res.ranking

    for scenario in ("hold", "schedule"):
        fleet(scenario)
        ms, cpu = median_ms(lambda s=scenario: fleet(s), 15)
        tracemalloc.start()
        ranking = fleet(scenario)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        print(
            f"fleet {n_valves} valves x {per} samples, {scenario}: median {ms:.1f} ms "
            f"wall, {cpu:.1f} ms CPU (target <= 1000 ms), peak traced memory "
            f"{peak / 2**20:.1f} MB "
            f"(target <= 500 MB); first ranked valve #{int(ranking[0])}"
        )
    print(f"load average {os.getloadavg()[0]:.2f} (1 min) on {os.cpu_count()} cores")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"process peak RSS {rss:.0f} MB (includes numpy, scipy and the dynamics)")


if __name__ == "__main__":
    main()
