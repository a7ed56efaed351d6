"""Benchmark of the per-aircraft duty: prints figures, asserts
nothing.

- the tables of a type under an aircraft's duty, cold (the engine's rate caches
  cleared): ``engine.duty.duty_rate_table`` on the type with the aircraft's duty
  and, for a per-nozzle type, the eq 24 threshold on that duty's wear path
  (``app.records.aircraft_duty.compute``), CPU and wall;
- the README's worked example (BV-0042: levels 6, 7, 8 at 0, 2000, 4000 cycles,
  as of 5000, installed at 50 µm) through the HTTP stack on SQLite, on an
  aircraft without and with its own duty, for nfpsv-paper and nfpsv-steel;
- a memoised and an unmemoised ``GET /valves/{id}/remaining-life`` of a valve on
  an aircraft with its own duty against one without, median;
- nfpsv-steel's eq 24 threshold on the straight wear paths of its type duty and
  the alternative duty, and on the bent path of a valve that moves between them
  at a mean gap of 54 µm (the engine's scan and bisection along that path: what
  the service's approximation, the current duty's straight path, leaves out).

Run:  .venv/bin/python bench/aircraft_duty.py [repeats]
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from typing import Any

from engine import duty, erosion, parameters
from engine import threshold as engine_threshold

PAPER_DUTY = {
    "segments": [
        {"name": "parking brake", "current_ma": 60, "time_s": 120},
        {"name": "landing braking", "current_ma": 30, "time_s": 60},
    ]
}
STEEL_DUTY = {
    "segments": [
        {"name": "pressurised idle", "current_ma": 0, "time_s": 870},
        {"name": "taxi braking", "current_ma": 15, "time_s": 150},
        {"name": "landing braking", "current_ma": 30, "time_s": 60},
        {"name": "parking brake", "current_ma": 60, "time_s": 600},
    ]
}


def _clear_caches() -> None:
    duty._face_rates.cache_clear()
    duty.duty_rate_table.cache_clear()
    erosion._flapper_motion.cache_clear()
    engine_threshold._cached.cache_clear()


def _tables_cold() -> None:
    from app.records import aircraft_duty

    for name, body in (("nfpsv-paper", PAPER_DUTY), ("nfpsv-steel", STEEL_DUTY)):
        vt = aircraft_duty.duty_type(parameters.get_preset(name), body)
        _clear_caches()
        c, w = time.process_time(), time.perf_counter()
        aircraft_duty.compute(vt)
        print(
            f"tables of {name} under its alternative duty, cold: "
            f"{time.perf_counter() - w:.2f} s wall, {time.process_time() - c:.2f} s CPU"
        )


def _readme(client: Any, valve_id: str, reg: str, valve_type: str) -> None:
    assert client.post("/aircraft", json={"registration": reg}).status_code == 201
    r = client.post(
        "/valves",
        json={
            "valve_id": valve_id,
            "valve_type": valve_type,
            "aircraft_registration": reg,
            "flight_cycles_at_install": 0,
            "initial_clearance_um": 50.0,
        },
    )
    assert r.status_code == 201, r.text
    for j, (c, lv) in enumerate(((0, 6), (2000, 7), (4000, 8))):
        r = client.post(
            f"/valves/{valve_id}/oil-samples",
            json={
                "sample_id": f"{valve_id}-{j}",
                "sampled_at": f"2026-0{j + 1}-10T09:00:00Z",
                "flight_cycles": c,
                "contamination_standard": "GJB420B",
                "contamination_class": str(lv),
            },
        )
        assert r.status_code == 201, r.text
    assert client.patch(f"/aircraft/{reg}", json={"flight_cycles": 5000}).status_code


def _show(label: str, a: dict[str, Any]) -> None:
    gaps = a["clearance_by_nozzle_um"]
    g = "" if gaps is None else f" (gaps {gaps[0]:.3f} / {gaps[1]:.3f})"
    print(
        f"  {label}: clearance {a['clearance_um']:.3f} µm{g}, threshold "
        f"{a['threshold_clearance_um']:.2f} µm, remaining "
        f"{a['remaining_flight_cycles']} (p05 {a['remaining_flight_cycles_p05']}, "
        f"p50 {a['remaining_flight_cycles_p50']})"
    )


def _service(repeat: int) -> None:
    from fastapi.testclient import TestClient

    from app.core import migrations
    from app.core.config import Settings
    from app.main import create_app
    from app.records import aircraft_duty

    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{os.path.join(tmp, 'b.db')}"
        migrations.upgrade(url, "head")
        with TestClient(create_app(Settings(database_url=url))) as client:
            state = client.app.state.service
            for vtype, body, reg in (
                ("nfpsv-paper", PAPER_DUTY, "P"),
                ("nfpsv-steel", STEEL_DUTY, "S"),
            ):
                _readme(client, f"{reg}-0", f"{reg}-PLAIN", vtype)
                _readme(client, f"{reg}-1", f"{reg}-DUTY", vtype)
                plain = client.get(f"/valves/{reg}-0/remaining-life").json()
                t = time.perf_counter()
                r = client.put(f"/aircraft/{reg}-DUTY/duty", json=body)
                assert r.status_code == 200, r.text
                aircraft_duty.wait(state)
                ready = time.perf_counter() - t
                own = client.get(f"/valves/{reg}-1/remaining-life").json()
                print(
                    f"BV-0042 as {vtype} (duty tables ready {ready:.2f} s after PUT):"
                )
                _show("type duty", plain)
                _show(
                    "aircraft duty "
                    + ", ".join(
                        f"{s['current_ma']} mA {s['time_s']} s"
                        for s in body["segments"]
                    ),
                    own,
                )
            for label, vid in (("type duty", "S-0"), ("aircraft duty", "S-1")):
                times = []
                for _ in range(repeat):
                    t = time.perf_counter()
                    client.get(f"/valves/{vid}/remaining-life")
                    times.append((time.perf_counter() - t) * 1e3)
                memo = statistics.median(times)
                times = []
                for _ in range(max(3, repeat // 10)):
                    state.answers._data.clear()  # unmemoised
                    t = time.perf_counter()
                    client.get(f"/valves/{vid}/remaining-life")
                    times.append((time.perf_counter() - t) * 1e3)
                print(
                    f"GET remaining-life, nfpsv-steel, {label}: memoised "
                    f"{memo:.2f} ms, unmemoised {statistics.median(times):.2f} ms"
                )


def _bent_paths() -> None:
    from app.records import aircraft_duty
    from engine.units import MICROMETRE

    steel = parameters.get_preset("nfpsv-steel")
    other = aircraft_duty.duty_type(steel, STEEL_DUTY)
    x0 = steel.pilot.initial_clearance
    for label, vt in (("type duty", steel), ("alternative duty", other)):
        k = duty.nozzle_depth_per_cycle(vt, x0)
        res = engine_threshold.cached_failure_threshold(vt)
        gaps = res.clearance_by_nozzle or (res.clearance, res.clearance)
        print(
            f"nfpsv-steel, {label}: k = {k[0]:.4g} / {k[1]:.4g} m per cycle "
            f"(ratio {k[0] / k[1]:.2f}), threshold {res.clearance / MICROMETRE:.2f} "
            f"µm (gaps {gaps[0] / MICROMETRE:.2f} / {gaps[1] / MICROMETRE:.2f})"
        )
    straight = engine_threshold.wear_path
    bend = 54.0 * MICROMETRE
    for first, then, label in (
        (steel, other, "type duty, then the alternative"),
        (other, steel, "alternative duty, then the type's"),
    ):
        k_a = duty.nozzle_depth_per_cycle(first, x0)
        k_b = duty.nozzle_depth_per_cycle(then, x0)
        at_bend = duty.nozzle_gaps(bend, x0, k_a)

        def gaps_at(x: float, k_a: Any = k_a, k_b: Any = k_b, g: Any = at_bend) -> Any:
            if x <= bend:
                g1, g2 = duty.nozzle_gaps(x, x0, k_a)
                return float(g1), float(g2)
            w = 2.0 * (x - bend) / (k_b[0] + k_b[1])
            return float(g[0] + w * k_b[0]), float(g[1] + w * k_b[1])

        top = straight(then)[1]  # type: ignore[index]
        engine_threshold.wear_path = lambda _v, f=gaps_at, t=top: (f, t)  # type: ignore[assignment]
        try:
            res = engine_threshold.failure_threshold(then)
        finally:
            engine_threshold.wear_path = straight
        gaps = res.clearance_by_nozzle or (res.clearance, res.clearance)
        print(
            f"bent at 54 µm, {label}: threshold {res.clearance / MICROMETRE:.2f} µm "
            f"(gaps {gaps[0] / MICROMETRE:.2f} / {gaps[1] / MICROMETRE:.2f})"
        )


def main() -> None:
    repeat = int(sys.argv[1]) if len(sys.argv) > 1 else 50
    print(f"load average {os.getloadavg()[0]:.1f}")
    _tables_cold()
    _service(repeat)
    _bent_paths()


if __name__ == "__main__":
    main()
