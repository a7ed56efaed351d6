"""Benchmark and independent check of the eq 24 threshold distribution.

Prints figures, asserts nothing:

1. the time to compute a type's threshold distribution at the defaults
   (``engine.threshold_distribution.threshold_distribution``, 64 x 16 = 1024
   draws in ``--processes`` worker processes, default 2; target <= 30 s), wall and CPU
   time (the workers' included), and its quantiles, mean, standard deviation and
   governing criteria, with the calibration (between rows) and unit-to-unit
   (within rows) parts apart;
2. an independent check by direct simulation: ``--draws`` (default 2048) parameter
   draws of the same distribution, each threshold by the point search
   ``engine.threshold.failure_threshold`` (0.25 um regulation-time scan, bisection
   to 0.05 um on ``pulse_metrics``), their quantiles against the stored
   distribution's (target: within 0.5 um), and, on those same draws, the fast
   search against the direct one draw by draw; the direct quantiles' own sampling
   sd (bootstrap) and the share of near-install failures (thresholds within
   0.8 um of the install clearance: the rare cluster that decides p01) in each;
3. with ``--near-install N``: that share in N more draws (seed 12), by the fast
   search stopped 0.8 um above the install clearance (a few simulations a draw).

Run:  .venv/bin/python bench/threshold.py [--type nfpsv-paper] [--draws 2048]
      [--jobs 1] [--processes 2] [--quick] [--direct-cache FILE.npz]
      [--near-install 8192] [--n-calibration 64] [--n-unit 16]

``--n-calibration 512`` makes the distribution 512 x 16 = 8192 draws.

``--direct-cache``: the direct searches (the slow part: ~0.2 s of CPU a draw, about
40 minutes for 2048 draws on the shared 2-core machine) are read from FILE when it
exists and holds this type's draws, else computed and written there; they depend
on ``engine.threshold`` and the draws only, so a change to the fast search can be
re-checked against them.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from engine import threshold_distribution as td
from engine.parameters import ValveType, get_preset
from engine.threshold import failure_threshold

Q = (0.01, 0.05, 0.10, 0.25, 0.50, 0.75, 0.90, 0.95, 0.99)
NEAR = 0.8e-6  # a near-install failure: threshold below the install clearance + this


def _direct(valve: ValveType) -> tuple[float, str]:
    res = failure_threshold(valve, report_all=False)
    return res.clearance, res.governing_criterion


def _fast(valve: ValveType) -> tuple[float, str]:
    return td.fast_threshold(valve)


def _read_cache(
    path: str | None, type_name: str, n: int
) -> list[tuple[float, str]] | None:
    """Direct results stored by an earlier run for these draws, or None."""
    if not path or not os.path.isfile(path):
        return None
    data = np.load(path)
    if str(data["type"]) != type_name or data["x"].size != n:
        return None
    return [
        (float(x), str(g)) for x, g in zip(data["x"], data["governing"], strict=True)
    ]


def _shares(names: list[str]) -> str:
    return ", ".join(
        f"{g} {names.count(g) / len(names):.1%}" for g in sorted(set(names))
    )


def _row(label: str, values: np.ndarray) -> str:
    qs = np.quantile(values, Q) * 1e6
    cells = " ".join(f"{v:6.2f}" for v in qs)
    return (
        f"{label:<28s} {cells}  mean {values.mean() * 1e6:6.2f}"
        f"  sd {values.std(ddof=1) * 1e6:5.2f}"
    )


def _cpu() -> float:
    """CPU time of this process and its finished children (the workers). [s]"""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _near_install(valve: ValveType) -> tuple[float, str]:
    # the fast search, stopped 0.8 um above the install clearance
    # (run in a pool of its own: it changes the module's limit in the worker)
    x_init = valve.pilot.initial_clearance
    td.MAX_CLEARANCE_FACTOR = (x_init + NEAR) / x_init  # type: ignore[misc]
    return td.fast_threshold(valve)


def _bootstrap_sd(values: np.ndarray, n: int = 2000) -> np.ndarray:
    """Sampling sd of the quantiles Q of ``values`` (plain bootstrap, seed 0)."""
    rng = np.random.default_rng(0)
    idx = rng.integers(0, values.size, size=(n, values.size))
    return np.asarray(np.quantile(values[idx], Q, axis=1).std(axis=1, ddof=1))


def _share_near(values: np.ndarray, x_init: float) -> str:
    k = int(np.sum(values < x_init + NEAR))
    p = k / values.size
    se = math.sqrt(p * (1 - p) / values.size)
    return f"{k} of {values.size} ({p:.2%} +- {se:.2%})"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--type", default="nfpsv-paper")
    ap.add_argument("--draws", type=int, default=2048)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="64 direct draws")
    ap.add_argument("--direct-cache", default=None, help="npz file of direct results")
    ap.add_argument("--processes", type=int, default=td.DEFAULT_PROCESSES)
    ap.add_argument("--n-calibration", type=int, default=td.DEFAULT_N_CALIBRATION)
    ap.add_argument("--n-unit", type=int, default=td.DEFAULT_N_UNIT)
    ap.add_argument(
        "--near-install",
        type=int,
        default=0,
        help="screen this many more draws (seed 12) for near-install failures",
    )
    args = ap.parse_args()
    valve = get_preset(args.type)
    n_direct = 64 if args.quick else args.draws
    print(f"type {args.type}; load average {os.getloadavg()[0]:.1f} on 2 cores")

    wall, cpu = time.perf_counter(), _cpu()
    dist = td.threshold_distribution(
        valve,
        n_calibration=args.n_calibration,
        n_unit=args.n_unit,
        processes=args.processes,
    )
    wall, cpu = time.perf_counter() - wall, _cpu() - cpu
    n_cal, n_unit = dist.draws.shape
    print(
        f"threshold_distribution: {n_cal} x {n_unit} = {dist.draws.size} draws in "
        f"{wall:.1f} s wall, {cpu:.1f} s CPU ({args.processes} process(es); "
        f"load average {os.getloadavg()[0]:.1f} after)"
    )
    print(f"nominal eq 24 threshold {dist.nominal * 1e6:.2f} um", flush=True)
    print(
        f"{'quantiles [um]':<28s} "
        + " ".join(f"{'p' + str(round(q * 100)):>6s}" for q in Q)
    )
    flat = dist.draws.ravel()
    print(_row("stored distribution", flat))
    medians = np.median(dist.draws, axis=1)
    print(
        f"calibration part: row medians {medians.min() * 1e6:.2f}-"
        f"{medians.max() * 1e6:.2f} um, sd {medians.std(ddof=1) * 1e6:.2f} um; "
        f"unit part: mean within-row sd "
        f"{dist.draws.std(axis=1, ddof=1).mean() * 1e6:.2f} um"
    )
    print(f"governing: {_shares(list(dist.governing))}", flush=True)

    # direct simulation on independent draws of the same distribution
    n_unit_d = 64
    n_cal_d = max(1, math.ceil(n_direct / n_unit_d))
    rows = td.draw_valves(valve, n_cal_d, n_unit_d, seed=td.DEFAULT_SEED + 1)
    valves = [v for row in rows for v in row][:n_direct]
    wall = time.perf_counter()
    direct: list[tuple[float, str]] = []
    fast: list[tuple[float, str]] = []
    cached = _read_cache(args.direct_cache, args.type, len(valves))
    pool = ProcessPoolExecutor(args.jobs) if args.jobs > 1 else None
    chunk = 256
    for start in range(0, len(valves), chunk):
        part = valves[start : start + chunk]
        if cached is not None:
            direct += cached[start : start + chunk]
        elif pool is not None:
            direct += list(pool.map(_direct, part, chunksize=4))
        else:
            direct += [_direct(v) for v in part]
        if pool is not None:
            fast += list(pool.map(_fast, part, chunksize=4))
        else:
            fast += [_fast(v) for v in part]
        if len(direct) < len(valves):
            dx = np.array([d[0] for d in direct])
            diff = (np.quantile(dx, Q) - dist.quantile(Q)) * 1e6
            print(
                f"  ... {len(direct)} draws, {time.perf_counter() - wall:.0f} s: "
                "direct - stored quantiles " + " ".join(f"{v:+.2f}" for v in diff),
                flush=True,
            )
    if pool is not None:
        pool.shutdown()
    if cached is None and args.direct_cache:
        np.savez(
            args.direct_cache,
            type=args.type,
            x=np.array([d[0] for d in direct]),
            governing=np.array([d[1] for d in direct]),
        )
    wall = time.perf_counter() - wall
    dx = np.array([d[0] for d in direct])
    fx = np.array([f[0] for f in fast])
    what = (
        f"fast searches (direct ones read from {args.direct_cache})"
        if cached is not None
        else "direct + fast searches"
    )
    print(
        f"direct check: {len(valves)} independent draws (seed {td.DEFAULT_SEED + 1}), "
        f"{what} in {wall:.0f} s wall ({args.jobs} process(es))"
    )
    print(_row("direct simulation", dx))
    print(_row("fast search, same draws", fx))
    diff = (np.quantile(dx, Q) - dist.quantile(Q)) * 1e6
    print(
        "direct - stored quantiles [um]: "
        + " ".join(f"{v:+.2f}" for v in diff)
        + f"   max |diff| over p05-p95 {np.abs(diff[1:-1]).max():.2f} um,"
        f" over p01-p99 {np.abs(diff).max():.2f} um (target 0.5 um)"
    )
    d = (fx - dx) * 1e6
    print(
        f"fast - direct, draw by draw: median {np.median(d):+.3f} um, "
        f"max |d| {np.abs(d).max():.3f} um, {np.mean(np.abs(d) > 0.25):.1%} beyond "
        "0.25 um"
    )
    print(f"direct governing: {_shares([g for _, g in direct])}")
    x_init = valve.pilot.initial_clearance
    sd = _bootstrap_sd(dx) * 1e6
    print(
        "direct quantiles' own sampling sd (bootstrap) [um]: "
        + " ".join(f"{v:.2f}" for v in sd)
    )
    print(
        f"near-install failures (below {(x_init + NEAR) * 1e6:.1f} um): stored "
        f"{_share_near(flat, x_init)}, direct {_share_near(dx, x_init)}, "
        f"fast on the direct draws {_share_near(fx, x_init)}"
    )
    if args.near_install:
        n_s = args.near_install
        rows = td.draw_valves(valve, max(1, math.ceil(n_s / 16)), 16, seed=12)
        more = [v for row in rows for v in row][:n_s]
        wall = time.perf_counter()
        with ProcessPoolExecutor(max(1, args.jobs)) as screen:
            near = np.array(
                [x for x, _ in screen.map(_near_install, more, chunksize=32)]
            )
        k = int(np.sum(near < x_init + NEAR - 1e-12))
        p = k / near.size
        se = math.sqrt(p * (1 - p) / near.size)
        print(
            f"near-install screen: {k} of {near.size} more draws (seed 12) fail below "
            f"{(x_init + NEAR) * 1e6:.1f} um: {p:.2%} +- {se:.2%}"
            f" ({time.perf_counter() - wall:.0f} s wall)"
        )


if __name__ == "__main__":
    main()
