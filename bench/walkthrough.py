"""The README walkthrough's answers, run through the real HTTP stack, as JSON.

Runs the README's curl walkthrough (steps 1-9, then the planning walkthrough's due
list) against a fresh SQLite database in a temporary folder, in process, and prints
the figures the README quotes, one JSON object. Run it on two checkouts and compare
the outputs to list a model change's old and new answers in CHANGELOG.md:

    .venv/bin/python bench/walkthrough.py > new.json

Options: ``--out FILE`` writes the JSON there instead of standard output.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent

LAB_CSV = (
    "valve_id,sample_id,sampled_at,flight_cycles,contamination_standard,"
    "contamination_class,particle_counts_per_100ml.5-15,"
    "particle_counts_per_100ml.15-25,particle_counts_per_100ml.25-50,"
    "particle_counts_per_100ml.50-100,particle_counts_per_100ml.>100\n"
    "BV-0042,LAB-2026-0001,2026-01-10T09:00:00Z,0,GJB420B,6,,,,,\n"
    "BV-0042,LAB-2026-0002,2026-04-02T09:00:00Z,2000,NAS1638,,32000,5700,1012,180,32\n"
    "BV-0042,LAB-2026-0003,2026-07-15T09:00:00Z,4000,GJB420B,8,,,,,\n"
)

LIFE_FIELDS = (
    "clearance_um",
    "remaining_flight_cycles",
    "predicted_failure_flight_cycles",
    "remaining_flight_cycles_p05",
    "remaining_flight_cycles_p50",
    "remaining_flight_cycles_p95",
    "failed",
)
CLEARANCE_FIELDS = (
    "as_of_flight_cycles",
    "erosion_um",
    "clearance_um",
    "clearance_p05_um",
    "clearance_p95_um",
    "threshold_clearance_um",
)
DUE_FIELDS = (
    "band",
    "days_to_due",
    "remaining_flight_cycles",
    "remaining_flight_cycles_p05",
    "remaining_flight_cycles_p50",
    "remaining_flight_cycles_p95",
    "predicted_failure_flight_cycles",
    "due_date",
    "probability_failure_before",
)


def _pick(body: dict[str, Any], fields: tuple[str, ...]) -> dict[str, Any]:
    return {f: body.get(f) for f in fields}


def _ok(response: Any) -> dict[str, Any]:
    if response.status_code >= 400:
        raise SystemExit(
            f"{response.request.method} {response.request.url}: "
            f"{response.status_code} {response.text[:500]}"
        )
    body: dict[str, Any] = response.json()
    return body


def run(database: Path) -> dict[str, Any]:
    """Run the walkthrough on a new SQLite file and return the quoted figures."""
    from fastapi.testclient import TestClient

    from app.core import migrations
    from app.core.config import Settings
    from app.main import create_app

    url = f"sqlite:///{database}"
    migrations.upgrade(url, "head")
    out: dict[str, Any] = {}
    with TestClient(create_app(Settings(database_url=url))) as c:
        _ok(
            c.post(
                "/valves",
                json={
                    "valve_id": "BV-0042",
                    "valve_type": "nfpsv-paper",
                    "aircraft_registration": "B-6021",
                    "position": "left main gear",
                    "flight_cycles_at_install": 0,
                    "initial_clearance_um": 50,
                },
            )
        )
        _ok(
            c.post(
                "/oil-samples/batch",
                content=LAB_CSV,
                headers={"Content-Type": "text/csv"},
            )
        )
        _ok(
            c.patch(
                "/valves/BV-0042",
                json={"flight_cycles": 5000},
            )
        )
        out["step4_clearance"] = _pick(
            _ok(c.get("/valves/BV-0042/clearance")), CLEARANCE_FIELDS
        )
        out["step5_remaining_life"] = _pick(
            _ok(c.get("/valves/BV-0042/remaining-life")), LIFE_FIELDS
        )
        freq = _ok(c.get("/valves/BV-0042/frequency-response"))
        out["step6_frequency"] = {
            k: freq.get(k) for k in ("bandwidth_hz", "bandwidth_new_hz")
        }
        out["step6_service_life"] = _ok(c.post("/service-life", json={})).get(
            "service_life_flight_cycles"
        )
        due = _ok(
            c.get(
                "/fleet/due",
                params={
                    "within_flight_cycles": 3000,
                    "before": "2026-08-01",
                    "today": "2026-07-20",
                },
            )
        )
        out["plan_due"] = [_pick(row, DUE_FIELDS) for row in due["data"]]
        _ok(
            c.post(
                "/aircraft",
                json={
                    "registration": "B-6090",
                    "aircraft_type": "A320",
                    "systems": ["brake"],
                    "flight_cycles": 30000,
                },
            )
        )
        _ok(
            c.post(
                "/valves/BV-0042/removals",
                json={
                    "aircraft_flight_cycles": 5000,
                    "removed_at": "2026-08-01T10:00:00Z",
                    "reason": "moved to B-6090",
                },
            )
        )
        _ok(
            c.post(
                "/valves/BV-0042/installations",
                json={
                    "aircraft_registration": "B-6090",
                    "position": "left main gear",
                    "aircraft_flight_cycles": 30000,
                    "installed_at": "2026-08-02T10:00:00Z",
                },
            )
        )
        _ok(
            c.patch(
                "/aircraft/B-6090",
                json={"flight_cycles": 30500},
            )
        )
        out["step8_clearance"] = _pick(
            _ok(c.get("/valves/BV-0042/clearance")), CLEARANCE_FIELDS
        )
        _ok(
            c.post(
                "/valves/BV-0042/measurements",
                json={
                    "measurement_id": "TD-2026-0001",
                    "kind": "clearance_um",
                    "value": 57.0,
                    "flight_cycles": 5500,
                    "measured_at": "2026-09-01T10:00:00Z",
                    "source": "inspection",
                },
            )
        )
        out["step9_clearance"] = _pick(
            _ok(c.get("/valves/BV-0042/clearance")), CLEARANCE_FIELDS
        )
        life = _ok(c.get("/valves/BV-0042/remaining-life"))
        out["step9_remaining_life"] = _pick(life, LIFE_FIELDS)
        basis = life.get("basis", {})
        out["step9_basis"] = {
            "erosion_factor": basis.get("erosion_factor"),
            "oil_only": _pick(basis.get("oil_only") or {}, LIFE_FIELDS),
        }
        out["step9_oil_only"] = _pick(
            _ok(
                c.get(
                    "/valves/BV-0042/remaining-life",
                    params={"use_measurements": "false"},
                )
            ),
            LIFE_FIELDS,
        )
        out["model_version"] = life.get("model", {}).get("version")
        for name in ("nfpsv-paper", "nfpsv-steel"):
            th = _ok(c.get(f"/valve-types/{name}/threshold"))
            out[f"threshold_{name}"] = {
                "threshold_clearance_um": th.get("threshold_clearance_um"),
                "distribution": th.get("distribution"),
            }
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="write the JSON to this file")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    with tempfile.TemporaryDirectory() as tmp:
        figures = run(Path(tmp) / "walkthrough.db")
    text = json.dumps(figures, indent=2, sort_keys=True)
    if args.out:
        args.out.write_text(text + "\n")
    else:
        print(text)


if __name__ == "__main__":
    main()
