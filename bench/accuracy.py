"""The integrator's error in every shipped per-type table, and the kernels' share.

Prints figures, asserts nothing. Every quantity of ``app/data/preset_tables.json``
that passes through the ODE solver (the eq 24 threshold and its criteria, the
level-6 erosion rate, the erosion-rate and per-nozzle duty tables, the
measurement models of the first two units, the fast threshold search of the
first row of a draw of the threshold distribution, seed 0) is computed three times,
each in a fresh process:

1. ``as shipped``: the solver tolerances the code uses (``rtol = atol = 1e-4``
   for the pulse and step simulations);
2. ``reference``: every ``engine.dynamics.simulate`` call at a hundredth of its
   rtol and atol. rtol bounds the local error of a step only; the difference
   between 1 and 2 estimates the global error of 1;
3. ``other kernels``: as 1, with numpy's dispatch groups above the baseline and
   OpenBLAS's Haswell kernels switched off (``scripts/test-other-kernels``'s
   environment): how far another CPU moves the last bits.

Per field (list entries pooled) it prints the largest relative and absolute
difference of 2 and of 3 against 1. The tests' tolerances (``tests/accuracy.py``)
are taken from column 2; column 3 must stay well inside them.

Run:  OMP_NUM_THREADS=1 .venv/bin/python bench/accuracy.py [--type nfpsv-paper]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
OTHER_KERNELS = {
    "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR",
    "OPENBLAS_CORETYPE": "Sandybridge",
}


def _tighten(factor: float) -> None:
    """Make every ``engine.dynamics.simulate`` call run at rtol/factor, atol/factor
    (in every loaded module that holds it by name)."""
    import engine.dynamics

    original = engine.dynamics.simulate

    def tight(*args: Any, rtol: float = 1e-4, atol: float = 1e-4, **kw: Any) -> Any:
        return original(*args, rtol=rtol / factor, atol=atol / factor, **kw)

    for module in list(sys.modules.values()):
        if getattr(module, "simulate", None) is original:
            module.simulate = tight  # type: ignore[attr-defined]


def _compute(name: str, factor: float) -> dict[str, Any]:
    import runpy

    import numpy as np

    from engine import parameters
    from engine import threshold_distribution as td
    from engine.measurements import measurement_table

    gen = runpy.run_path(str(ROOT / "scripts" / "generate_preset_tables.py"))
    if factor != 1.0:
        _tighten(factor)
    vt = parameters.get_preset(name)
    out: dict[str, Any] = gen["build_preset"](vt, distribution=False)
    rows = td.draw_valves(vt, td.DEFAULT_N_CALIBRATION, td.DEFAULT_N_UNIT, seed=0)
    out["fast_threshold_row_m"] = [td.fast_threshold(v)[0] for v in rows[0]]
    two = measurement_table(vt, n_unit=2)
    out["measurement_observables"] = {
        f"{o.kind}@{o.current_ma}": {
            "nominal": np.asarray(o.nominal).ravel().tolist(),
            "units": np.asarray(o.units).ravel().tolist(),
        }
        for o in two.observables
    }
    return out


def _leaves(data: Any, where: str = "") -> dict[str, list[float]]:
    out: dict[str, list[float]] = {}
    if isinstance(data, dict):
        for k, v in data.items():
            for p, vals in _leaves(v, f"{where}.{k}" if where else str(k)).items():
                out.setdefault(p, []).extend(vals)
    elif isinstance(data, list):
        for v in data:
            for p, vals in _leaves(v, where).items():
                out.setdefault(p, []).extend(vals)
    elif isinstance(data, float) and math.isfinite(data):
        out[where] = [data]
    return out


def _run(name: str, factor: float, env: dict[str, str]) -> dict[str, list[float]]:
    cmd = [sys.executable, __file__, "--type", name, "--child", str(factor)]
    done = subprocess.run(
        cmd, env={**os.environ, **env}, capture_output=True, text=True, check=True
    )
    return _leaves(json.loads(done.stdout))


def _differences(
    base: dict[str, list[float]], other: dict[str, list[float]]
) -> dict[str, tuple[float, float]]:
    out = {}
    for path, xs in base.items():
        ys = other.get(path, [])
        if len(ys) != len(xs):
            out[path] = (math.nan, math.nan)
            continue
        rel = max(
            (abs(y - x) / abs(x) for x, y in zip(xs, ys, strict=True) if x),
            default=0.0,
        )
        ab = max(abs(y - x) for x, y in zip(xs, ys, strict=True))
        out[path] = (rel, ab)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--type", action="append", help="preset (default: all)")
    parser.add_argument("--factor", type=float, default=100.0)
    parser.add_argument("--child", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child is not None:
        print(json.dumps(_compute(args.type[0], args.child)))
        return 0
    from engine import parameters

    names = args.type or sorted(parameters.PRESETS)
    print(f"reference: rtol/{args.factor:g}; other kernels: {OTHER_KERNELS}")
    for name in names:
        shipped = _run(name, 1.0, {})
        reference = _differences(shipped, _run(name, args.factor, {}))
        kernels = _differences(shipped, _run(name, 1.0, OTHER_KERNELS))
        print(f"\n{name}")
        print(f"  {'field':58s} {'ref rel':>9s} {'ref abs':>9s} {'cpu rel':>9s}")
        for path in sorted(shipped):
            r, a = reference[path]
            k, _ = kernels[path]
            print(f"  {path:58s} {r:9.1e} {a:9.1e} {k:9.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
