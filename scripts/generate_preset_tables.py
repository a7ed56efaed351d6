"""Generate the per-type tables of the engine's presets (one function per table).

Each ``*_table(preset)`` function returns the JSON-able data of one table for one
preset; ``main`` prints them (or, with ``--out DIR``, writes
``DIR/<table>-<preset>.json``). Whoever ships the tables as package data adds the
file names and the regenerate-and-compare test; this script only computes them.

Run:  .venv/bin/python scripts/generate_preset_tables.py [--out DIR] [--table NAME]
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

from engine import threshold_distribution as td
from engine.parameters import PRESETS, get_preset


def threshold_distribution_table(preset: str) -> dict[str, object]:
    """The eq 24 threshold distribution of a preset at the engine's defaults.

    ``engine.threshold_distribution.threshold_distribution`` with its default
    counts and seed (deterministic: the same data on every run), as
    ``ThresholdDistribution.to_dict`` gives it; about 15-25 s of CPU.
    """
    return td.threshold_distribution(get_preset(preset)).to_dict()


TABLES: dict[str, Callable[[str], dict[str, object]]] = {
    "threshold-distribution": threshold_distribution_table,
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--table", choices=sorted(TABLES), default=None)
    args = ap.parse_args()
    names = [args.table] if args.table else sorted(TABLES)
    for table in names:
        for preset in PRESETS:
            data = TABLES[table](preset)
            text = json.dumps(data, indent=1, sort_keys=True) + "\n"
            if args.out is None:
                print(f"{table} {preset}: {len(text)} bytes")
            else:
                args.out.mkdir(parents=True, exist_ok=True)
                (args.out / f"{table}-{preset}.json").write_text(text, "utf-8")


if __name__ == "__main__":
    main()
