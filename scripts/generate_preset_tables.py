"""Write the presets' per-type tables shipped with the package.

``app/data/preset_tables.json`` holds, for every engine preset, what the service
would otherwise compute on first use (tens of seconds): the eq 24 threshold and
its criteria, the threshold distribution (calibration x unit draws), the level-6
dynamic erosion rate and the erosion-rate table over clearance. Each entry is
keyed by the parameter set and model version (``parameter_key``), so a changed
preset or model is recomputed rather than read stale. ``tests/app/
test_preset_tables.py`` checks that regenerating gives the same tables, field by
field within each method's accuracy (``tests/accuracy.py``; every table but the
threshold distributions, and two calibration rows of each distribution:
seconds); ``--check`` regenerates the whole file and compares its text (a
minute; byte for byte, so on another CPU than the one that wrote the file it
differs in the last digits). Run this after changing a preset, the engine's
physics or the model version.

Run: ``.venv/bin/python scripts/generate_preset_tables.py [--check]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from app.prognosis import thresholds
from app.records.type_registry import MODEL_VERSION, PRESET_TABLES, parameter_key
from engine import parameters

TARGET = Path(__file__).resolve().parent.parent / "app" / "data" / PRESET_TABLES


def build_preset(vt: parameters.ValveType, distribution: bool = True) -> dict[str, Any]:
    """One preset's tables; without its threshold distribution (the slow part,
    ~15 s a preset) when ``distribution`` is False."""
    derived = thresholds.evaluate_new_type(vt)
    if distribution:
        derived.update(thresholds.type_tables(vt))
    derived["rate_table"] = thresholds._compute_rate_table(vt)
    return derived


def build() -> dict[str, Any]:
    """The file's content (deterministic: fixed seeds, sorted keys)."""
    presets: dict[str, Any] = {}
    for name, vt in sorted(parameters.PRESETS.items()):
        presets[name] = {"key": parameter_key(vt), "derived": build_preset(vt)}
    return {
        "format": "valve-life preset tables 1",
        "model_version": MODEL_VERSION,
        "presets": presets,
    }


def dumps(data: dict[str, Any]) -> str:
    """The file's text."""
    return json.dumps(data, indent=1, sort_keys=True) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--check", action="store_true", help="compare with the file, write nothing"
    )
    args = parser.parse_args()
    t0 = time.perf_counter()
    text = dumps(build())
    took = time.perf_counter() - t0
    if args.check:
        same = TARGET.is_file() and TARGET.read_text(encoding="utf-8") == text
        print(f"{TARGET}: {'up to date' if same else 'DIFFERS'} ({took:.1f} s)")
        return 0 if same else 1
    TARGET.write_text(text, encoding="utf-8")
    print(f"wrote {TARGET} ({len(text)} bytes, {took:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
