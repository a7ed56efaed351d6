"""Benchmark of the two-gap, duty and frequency physics: prints figures only.

- one 0.4 s simulation of the paper's square wave with two different nozzle gaps
  (55 and 51 µm), median over rounds (target <= 5 ms);
- a type's type tables, cold (the engine's caches cleared): the duty table
  (per-nozzle depth per cycle over 37 clearances and the type's duty currents)
  and the frequency table (the 30 ± 6 mA sine over 17 frequencies at 19
  clearances), for nfpsv-steel (target <= 30 s together);
- the frequency response of one valve from the type's tables, through the
  service function behind ``GET /valves/{valve_id}/frequency-response`` on a
  SQLite database (tables already persisted), median (target <= 20 ms).

Figures from a shared 2-core machine: the load of other processes is printed.

Run:  .venv/bin/python bench/wear_physics.py [repeats]
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time

from engine import commands as cm
from engine import duty, erosion, frequency
from engine.dynamics import simulate
from engine.parameters import PAPER_VALVE, STEEL_VALVE
from engine.units import MICROMETRE


def _median_ms(fn, repeat: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def _median_cpu_ms(fn, repeat: int) -> float:  # type: ignore[no-untyped-def]
    """CPU time of this process (less sensitive to the other sessions' load)."""
    times = []
    for _ in range(repeat):
        t = time.process_time()
        fn()
        times.append((time.process_time() - t) * 1e3)
    return statistics.median(times)


def _clear_engine_caches() -> None:
    for f in (
        duty._face_rates,
        duty.duty_rate_table,
        frequency.frequency_table,
        frequency._settled,
        erosion._flapper_motion,
        erosion._dynamic_rate6,
    ):
        f.cache_clear()


def main() -> None:
    repeat = int(sys.argv[1]) if len(sys.argv) > 1 else 31
    print(f"load average: {os.getloadavg()}")
    cmd = cm.CurrentCommand.square_wave()
    gaps = (55 * MICROMETRE, 51 * MICROMETRE)
    simulate(PAPER_VALVE, cmd, 0.4, clearance=gaps)
    one = _median_ms(lambda: simulate(PAPER_VALVE, cmd, 0.4, clearance=gaps), repeat)
    sym = _median_ms(lambda: simulate(PAPER_VALVE, cmd, 0.4), repeat)
    one_cpu = _median_cpu_ms(
        lambda: simulate(PAPER_VALVE, cmd, 0.4, clearance=gaps), repeat
    )
    sym_cpu = _median_cpu_ms(lambda: simulate(PAPER_VALVE, cmd, 0.4), repeat)
    print(
        f"0.4 s simulation, two gaps (55, 51 um): median {one:.2f} ms wall, "
        f"{one_cpu:.2f} ms CPU"
    )
    print(
        f"0.4 s simulation, one clearance (50 um): median {sym:.2f} ms wall, "
        f"{sym_cpu:.2f} ms CPU"
    )

    _clear_engine_caches()
    t, c = time.perf_counter(), time.process_time()
    duty.duty_rate_table(STEEL_VALVE)
    t_duty, c_duty = time.perf_counter() - t, time.process_time() - c
    t, c = time.perf_counter(), time.process_time()
    frequency.frequency_table(STEEL_VALVE)
    t_freq, c_freq = time.perf_counter() - t, time.process_time() - c
    print(
        f"nfpsv-steel type tables, cold: duty {t_duty:.2f} s + frequency "
        f"{t_freq:.2f} s = {t_duty + t_freq:.2f} s wall "
        f"({c_duty + c_freq:.2f} s CPU)"
    )

    from fastapi.testclient import TestClient

    from app.core.config import Settings
    from app.main import create_app
    from app.prognosis import frequency as service

    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{tmp}/bench.db"
        from app.core import migrations

        migrations.upgrade(url, "head")
        app = create_app(Settings(database_url=url, warm_up=False))
        with TestClient(app) as client:
            body = {
                "valve_id": "BV-B1",
                "valve_type": "nfpsv-steel",
                "flight_cycles_at_install": 0,
                "initial_clearance_um": 50.0,
            }
            assert client.post("/valves", json=body).status_code == 201
            batch = {
                "samples": [
                    {
                        "sample_id": f"S{k}",
                        "valve_id": "BV-B1",
                        "sampled_at": f"2021-0{k + 1}-01T00:00:00Z",
                        "flight_cycles": 3000 * k,
                        "contamination_standard": "GJB420B",
                        "contamination_class": str(6 + k),
                    }
                    for k in range(3)
                ]
            }
            assert client.post("/oil-samples/batch", json=batch).status_code == 201
            first = client.get("/valves/BV-B1/frequency-response").json()
            state = app.state.service
            per_call = _median_ms(
                lambda: service.valve_frequency_response(state, None, "BV-B1"), repeat
            )
            http = _median_ms(
                lambda: client.get("/valves/BV-B1/frequency-response"), repeat
            )
    print(
        f"frequency response of one valve from the type's tables: service "
        f"{per_call:.2f} ms, HTTP (TestClient) {http:.2f} ms median; bandwidth "
        f"{first['bandwidth_hz']:.2f} Hz now, {first['bandwidth_new_hz']:.2f} Hz new"
    )


if __name__ == "__main__":
    main()
