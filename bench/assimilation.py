"""Synthetic-fleet proof of the measurement assimilation, and its speed.

A fleet of nfpsv-paper valves with a known truth that the model does not know:

- each valve's erosion-rate factor is lognormal, fleet median 1.6, log-sigma 0.5;
- each unit's parameters are perturbed, uniform within the type's tolerances
  (PAPER_VALVE.tolerances: +-5 % on its nine parameters), pseudo-random and
  independent of the table's units (the threshold distribution's Sobol draws);
  its true threshold is eq 24 of the perturbed unit
  (engine.threshold_distribution.fast_threshold, checked against the full search
  of engine.threshold.failure_threshold in bench/threshold.py);
- its initial clearance is normal, 50 um +- 1 um;
- its oil has a constant true level (uniform 5.5 to 7.5, the stated future
  contamination process: it goes on at that level); the lab reports every 500
  cycles the class round(level + N(0, 0.3));
- the evaluation point is half the valve's true life; half of the valves get one
  overhaul at a uniform count in 30-100 % of it, with a bench test and a teardown,
  the values computed by direct simulation of the perturbed unit at its true
  clearance (engine.measurements.measure_unit), plus measurement noise of the
  default sigma (the overhaul returns the valve to service as found).

Arms: (a) oil only (the assimilation without measurements; the shipped open-loop
Monte Carlo engine.uncertainty is printed beside it as (a0)); (b) each valve's own
measurements, default prior; (c) (b) with fleet learning (the population fitted
from the measured valves' evidence is the prior of every valve).

Run: ``.venv/bin/python bench/assimilation.py [n_valves]`` (default 1000; about
eight minutes on 2 shared cores, two to three with the truth cached: set
VALVE_LIFE_BENCH_TRUTH to a .npz path); ``bench/assimilation.py performance``
runs the speed part alone (about ten seconds, the new type's tables included;
``OMP_NUM_THREADS=1`` for the figures of docs/model.md, "Speed, third pass").
"""

from __future__ import annotations

import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from engine import PAPER_VALVE
from engine.assimilation import (
    REFERENCE_PRIOR_SIGMA_LN,
    FactorEvidence,
    Measurement,
    Posterior,
    Prior,
    assimilate,
)
from engine.forecast import Forecast
from engine.life import valve_depth_per_cycle
from engine.measurements import (
    DEFAULT_SIGMA,
    MeasurementTable,
    measure_unit,
    measurement_table,
)
from engine.parameters import ValveType, with_overrides
from engine.population import fit_population
from engine.threshold_distribution import fast_threshold
from engine.uncertainty import remaining_life_distribution
from engine.units import MICROMETRE

SEED = 20_261_217
BENCH_KINDS = (
    ("clearance_um", None),
    ("dead_zone_ma", None),
    ("brake_pressure_mpa", 60.0),
    ("brake_pressure_mpa", 30.0),
    ("quiescent_flow_lpm", None),
    ("rise_time_ms", None),
    ("fall_time_ms", None),
)


TOLERANCED = PAPER_VALVE.tolerances.parameters
TOLERANCE = PAPER_VALVE.tolerances.relative


def perturbed(rel: np.ndarray) -> ValveType:
    v = PAPER_VALVE
    ov: dict[str, float | None] = {}
    for name, r in zip(TOLERANCED, rel, strict=True):
        comp, attr = name.split(".")
        ov[name] = float(getattr(getattr(v, comp), attr)) * (1.0 + float(r))
    return with_overrides(v, ov)


def truth_of(args: tuple[int, np.ndarray, float | None]) -> tuple[float, list[float]]:
    """True threshold of a unit and its readings at the overhaul clearance."""
    _i, rel, x_overhaul = args
    unit = perturbed(rel)
    th = fast_threshold(unit)[0] if x_overhaul is None else math.nan
    readings: list[float] = []
    if x_overhaul is not None:
        x = min(x_overhaul, 2.0 * unit.pilot.initial_clearance)
        for kind, cur in BENCH_KINDS:
            readings.append(measure_unit(unit, x, kind, current_ma=cur))
    return th, readings


def scores(
    p05: np.ndarray, p50: np.ndarray, p95: np.ndarray, y: np.ndarray
) -> dict[str, float]:
    alpha = 0.1
    rel = np.abs(p50 - y) / y
    inside = (y >= p05) & (y <= p95)
    width = p95 - p05
    penalty = (2.0 / alpha) * (np.maximum(p05 - y, 0.0) + np.maximum(y - p95, 0.0))
    interval = (width + penalty) / y
    return {
        "median_rel_error": float(np.median(rel)),
        "coverage": float(np.mean(inside)),
        "sharpness": float(np.median(p95 / np.maximum(p05, 1.0))),
        "interval_score": float(np.mean(interval)),
        "alpha_lambda": float(np.mean(rel <= 0.2)),
    }


def main() -> None:
    if sys.argv[1:] == ["performance"]:
        # the performance part alone (a minute): its own table
        performance(
            MeasurementTable.from_dict(measurement_table(PAPER_VALVE).to_dict())
        )
        return
    n_valves = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    rng = np.random.default_rng(SEED)
    t_start = time.perf_counter()
    t0 = time.perf_counter()
    table = measurement_table(PAPER_VALVE)
    t_table = time.perf_counter() - t0
    # round trip through the stored form, as the service will
    table = MeasurementTable.from_dict(table.to_dict())
    k = valve_depth_per_cycle(PAPER_VALVE)
    f_true = np.exp(math.log(1.6) + 0.5 * rng.standard_normal(n_valves))
    x0_true = 50e-6 + 1e-6 * rng.standard_normal(n_valves)
    level = rng.uniform(5.5, 7.5, n_valves)
    rel = TOLERANCE * (2.0 * rng.random((n_valves, len(TOLERANCED))) - 1.0)
    overhauled = np.zeros(n_valves, dtype=bool)
    overhauled[rng.permutation(n_valves)[: n_valves // 2]] = True
    frac_overhaul = rng.uniform(0.3, 1.0, n_valves)

    # thresholds first (the overhaul count needs the true life)
    t0 = time.perf_counter()
    workers = min(2, os.cpu_count() or 1)
    cache = os.environ.get("VALVE_LIFE_BENCH_TRUTH")  # a .npz to reuse the truth
    rate = k * f_true * np.exp2(level - 6.0)  # m per cycle
    if cache and os.path.exists(cache):
        saved = np.load(cache)
        th, read_arr = saved["th"], saved["readings"]
    else:
        with ProcessPoolExecutor(workers) as pool:
            th = np.array(
                [
                    r[0]
                    for r in pool.map(
                        truth_of,
                        [(i, rel[i], None) for i in range(n_valves)],
                        chunksize=10,
                    )
                ]
            )
        life = (th - x0_true) / rate
        t_over = np.floor(frac_overhaul * 0.5 * life)
        x_over = x0_true + rate * t_over
        jobs = [(i, rel[i], float(x_over[i])) for i in range(n_valves) if overhauled[i]]
        read_arr = np.full((n_valves, len(BENCH_KINDS)), np.nan)
        with ProcessPoolExecutor(workers) as pool:
            for (i, *_), r in zip(
                jobs, pool.map(truth_of, jobs, chunksize=10), strict=True
            ):
                read_arr[i] = r[1]
        if cache:
            np.savez(cache, th=th, readings=read_arr)
    # a unit whose true threshold is at or below its own initial clearance fails
    # its acceptance test when new: it never enters service (the threshold
    # distribution's near-install cluster, docs/model.md); the fleet is the rest
    alive = th > x0_true
    dead = int(n_valves - alive.sum())
    f_true, x0_true, level, rel = (
        f_true[alive],
        x0_true[alive],
        level[alive],
        rel[alive],
    )
    overhauled, frac_overhaul = overhauled[alive], frac_overhaul[alive]
    th, read_arr, rate = th[alive], read_arr[alive], rate[alive]
    n_valves = int(alive.sum())
    life = (th - x0_true) / rate
    t_eval = 0.5 * life
    t_over = np.floor(frac_overhaul * t_eval)
    readings = {i: list(read_arr[i]) for i in np.flatnonzero(overhauled)}
    t_truth = time.perf_counter() - t0
    remaining_true = life - t_eval

    histories = []
    meas: list[list[Measurement]] = []
    for i in range(n_valves):
        c = np.arange(500.0, t_eval[i] + 1e-9, 500.0)
        if c.size == 0:
            c = np.array([math.floor(t_eval[i])])
        lv = np.clip(np.round(level[i] + 0.3 * rng.standard_normal(c.size)), -2, 12)
        histories.append((c, lv))
        ms: list[Measurement] = []
        if overhauled[i]:
            for (kind, cur), value in zip(BENCH_KINDS, readings[i], strict=True):
                noisy = value + DEFAULT_SIGMA[kind] * rng.standard_normal()
                ms.append(
                    Measurement(
                        kind=kind,
                        value=float(noisy),
                        flight_cycles=float(t_over[i]),
                        current_ma=cur,
                        measurement_id=f"v{i}-{kind}-{cur}",
                    )
                )
        meas.append(ms)

    def run(prior: Prior, use: bool) -> list[Posterior]:
        out = []
        for i in range(n_valves):
            c, lv = histories[i]
            out.append(
                assimilate(
                    PAPER_VALVE,
                    c,
                    lv,
                    meas[i] if use else (),
                    as_of_cycles=float(t_eval[i]),
                    table=table,
                    prior=prior,
                )
            )
        return out

    t0 = time.perf_counter()
    arm_a = run(Prior(), False)
    arm_b = run(Prior(), True)
    # each measured valve's evidence, under the wide reference prior
    informed = []
    evidence_of: dict[int, FactorEvidence] = {}
    for i in np.flatnonzero(overhauled):
        c, lv = histories[i]
        p = assimilate(
            PAPER_VALVE,
            c,
            lv,
            meas[i],
            as_of_cycles=float(t_eval[i]),
            table=table,
            prior=Prior(erosion_sigma_ln=REFERENCE_PRIOR_SIGMA_LN),
            with_evidence=True,
        )
        if p.evidence is not None:
            informed.append(p.evidence)
            evidence_of[int(i)] = p.evidence
    pop = fit_population(informed)
    arm_c = run(pop.prior(), True)
    t_arms = time.perf_counter() - t0
    a0 = []
    for i in range(n_valves):
        c, lv = histories[i]
        d = remaining_life_distribution(
            PAPER_VALVE, c, lv, as_of_cycles=float(t_eval[i])
        )
        a0.append((d.remaining_p05, d.remaining_p50, d.remaining_p95))

    def arrays(ps: list[Posterior]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (
            np.array([p.remaining_p05 for p in ps]),
            np.array([p.remaining_p50 for p in ps]),
            np.array([p.remaining_p95 for p in ps]),
        )

    print(
        f"synthetic fleet: {n_valves} nfpsv-paper valves, true factor median 1.6 "
        f"log-sigma 0.5, units +-{100 * TOLERANCE:g} % ({len(TOLERANCED)} parameters), "
        f"true eq 24 threshold {np.mean(th) / MICROMETRE:.2f} +- "
        f"{np.std(th) / MICROMETRE:.2f} um, evaluation at half the true life "
        f"(median {np.median(t_eval):.0f} cycles), {overhauled.sum()} overhauled "
        f"(bench + teardown, {len(BENCH_KINDS)} readings each, direct simulation); "
        f"{dead} units failing when new left out"
    )
    print(
        f"fleet fit: median {pop.median:.3f} [{pop.median_p05:.3f}, "
        f"{pop.median_p95:.3f}], log-sigma {pop.log_sigma:.3f} "
        f"[{pop.log_sigma_p05:.3f}, {pop.log_sigma_p95:.3f}] from {pop.valves} "
        f"valves, {pop.measurements} measurements"
    )
    flagged = sum(p.inconsistent_with_history for p in arm_b)
    ess_b = np.array([p.ess for p in arm_b])[overhauled]
    print(
        f"arm (b): {flagged} valves with a measurement flagged inconsistent; "
        f"Kish ESS of the measured valves min {ess_b.min():.0f}, median "
        f"{np.median(ess_b):.0f} of {arm_b[0].draws} draws, "
        f"{int(np.sum(ess_b < 500))} below 500"
    )
    header = (
        f"{'arm':<28}{'valves':>7}{'med |rel err|':>15}{'cover 90%':>11}"
        f"{'p95/p05':>9}{'int. score':>12}{'a-l +-20%':>11}"
    )
    print(header)
    rows = [
        (
            "(a0) shipped open-loop MC",
            tuple(np.array(x) for x in zip(*a0, strict=True)),
        ),
        ("(a) oil only", arrays(arm_a)),
        ("(b) own measurements", arrays(arm_b)),
        ("(c) + fleet learning", arrays(arm_c)),
    ]
    results = {}
    for subset, mask in (("all", np.ones(n_valves, bool)), ("torn down", overhauled)):
        for name, (lo, mid, hi) in rows:
            s = scores(lo[mask], mid[mask], hi[mask], remaining_true[mask])
            results[(subset, name)] = s
            print(
                f"{name + ' ' + subset:<28}{int(mask.sum()):>7}"
                f"{s['median_rel_error']:>15.3f}{s['coverage']:>11.3f}"
                f"{s['sharpness']:>9.2f}{s['interval_score']:>12.3f}"
                f"{s['alpha_lambda']:>11.3f}"
            )
    a_all = results[("all", "(a) oil only")]
    c_all = results[("all", "(c) + fleet learning")]
    a_td = results[("torn down", "(a) oil only")]
    c_td = results[("torn down", "(c) + fleet learning")]
    print(
        f"acceptance: coverage (c) {c_all['coverage']:.3f} in [0.85, 0.95]: "
        f"{0.85 <= c_all['coverage'] <= 0.95}; interval score (c) < (a): "
        f"{c_all['interval_score'] < a_all['interval_score']}; error cut all "
        f"{a_all['median_rel_error'] / c_all['median_rel_error']:.2f}x (>= 2), "
        f"torn down {a_td['median_rel_error'] / c_td['median_rel_error']:.2f}x (>= 3)"
    )
    print(
        f"time: tables {t_table:.2f} s, truth (eq 24 of {n_valves} units + "
        f"{len(readings)} bench simulations, {workers} processes) {t_truth:.1f} s, "
        f"3 arms x {n_valves} posteriors {t_arms:.1f} s"
    )
    design_check()
    if os.environ.get("VALVE_LIFE_BENCH_DIAG"):
        diagnose(arm_b, overhauled, f_true, th, remaining_true, evidence_of)
    performance(table)
    print(f"total {time.perf_counter() - t_start:.0f} s")


def diagnose(arm_b, overhauled, f_true, th, remaining_true, evidence_of):  # type: ignore[no-untyped-def]
    for i in np.flatnonzero(overhauled)[:25]:
        p = arm_b[i]
        e = evidence_of.get(int(i))
        print(
            f"v{i}: lnf true {math.log(f_true[i]):+.2f} ev "
            f"{(e.mean if e else math.nan):+.2f}+-{(e.sd if e else math.nan):.2f} "
            f"post f50 {p.erosion_factor_p50:.2f} th true {th[i] * 1e6:.2f} post "
            f"{p.threshold_p50 * 1e6:.2f} rem {remaining_true[i]:.0f} "
            f"[{p.remaining_p05:.0f} {p.remaining_p50:.0f} {p.remaining_p95:.0f}] "
            f"ess {p.ess:.0f} tails "
            + " ".join(f"{c.tail_probability:.3f}" for c in p.checks)
        )


def design_check() -> None:
    """The fleet fit on exact teardown likelihoods (initial clearance integrated
    out analytically), with the overhaul tied to each valve's true life as in
    this benchmark, and at a fixed count: the first is biased (the count itself
    carries the factor, which a fit conditional on the counts ignores)."""
    k = valve_depth_per_cycle(PAPER_VALVE) / MICROMETRE
    grid = np.linspace(-3.0, 3.0, 121)
    out = []
    for design in ("tied to life", "fixed 4000"):
        rng = np.random.default_rng(2)
        ev = []
        lf = rng.normal(math.log(1.6), 0.5, 2000)
        for theta in lf:
            x0 = 50.0 + rng.standard_normal()
            half = 0.5 * 11.0 / (k * math.exp(theta))
            t_o = math.floor(
                rng.uniform(0.3, 1.0) * (half if design != "fixed 4000" else 4000.0)
            )
            y = x0 + k * math.exp(theta) * t_o + 0.5 * rng.standard_normal()
            ll = -0.5 * (y - (50.0 + k * t_o * np.exp(grid))) ** 2 / 1.25
            ev.append(FactorEvidence(tuple((ll - ll.max()).tolist()), 0.0, 1.0, 1))
        pop = fit_population(ev, prior_valves=0.0)
        out.append(f"{design}: {pop.median:.3f} (true {math.exp(lf.mean()):.3f})")
    print(
        "design check, fleet median from 2000 exact teardowns, overhaul "
        + "; ".join(out)
    )


def performance(table: MeasurementTable) -> None:
    print(
        f"performance: load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    rng = np.random.default_rng(7)
    c = np.arange(1000) * 10.0
    lv = np.clip(np.round(6.0 + np.cumsum(0.05 * rng.standard_normal(1000))), 2, 10)
    ms = []
    for j in range(20):
        kind, cur, val = (
            ("clearance_um", None, 50.6),
            ("dead_zone_ma", None, 3.24),
            ("brake_pressure_mpa", 60.0, 20.9),
            ("rise_time_ms", None, 44.0),
        )[j % 4]
        ms.append(Measurement(kind, val, 500.0 * j + 250.0, current_ma=cur))
    for _ in range(3):
        assimilate(PAPER_VALVE, c, lv, ms, table=table)
    walls, cpus = [], []
    for _ in range(31):
        w0, c0 = time.perf_counter(), time.process_time()
        p = assimilate(PAPER_VALVE, c, lv, ms, table=table)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    print(
        f"performance: remaining life, 1000 samples + 20 measurements, "
        f"{p.draws} draws: median {np.median(walls) * 1e3:.2f} ms wall, "
        f"{np.median(cpus) * 1e3:.2f} ms CPU (target <= 5 ms; {p.adaptations} "
        f"adaptive steps, ESS {p.ess:.0f})"
    )
    walls = []
    for _ in range(31):
        w0 = time.perf_counter()
        assimilate(PAPER_VALVE, c, lv, (), table=table)
        walls.append(time.perf_counter() - w0)
    print(f"  same valve without measurements: {np.median(walls) * 1e3:.2f} ms wall")
    sched = Forecast(scenario="schedule")
    walls, cpus = [], []
    for _ in range(31):
        w0, c0 = time.perf_counter(), time.process_time()
        assimilate(PAPER_VALVE, c, lv, ms, table=table, forecast=sched)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    print(
        f"  same, scenario=schedule: median {np.median(walls) * 1e3:.2f} ms wall, "
        f"{np.median(cpus) * 1e3:.2f} ms CPU"
    )
    n = 10_000
    means = math.log(1.6) + 0.5 * rng.standard_normal(n) + 0.2 * rng.standard_normal(n)
    sds = rng.uniform(0.1, 0.4, n)
    evs = [FactorEvidence.gaussian(m, s, 3) for m, s in zip(means, sds, strict=True)]
    fit_population(evs)
    walls, fit_cpu = [], []
    for _ in range(7):
        w0, c0 = time.perf_counter(), time.process_time()
        pop = fit_population(evs)
        walls.append(time.perf_counter() - w0)
        fit_cpu.append(time.process_time() - c0)
    c3 = np.arange(500.0, 10_001.0, 500.0)
    l3 = np.full(c3.size, 6.0)
    m3 = [
        Measurement("clearance_um", 53.0, 6000.0),
        Measurement("dead_zone_ma", 3.5, 6000.0),
        Measurement("brake_pressure_mpa", 19.5, 6000.0, current_ma=60.0),
    ]
    ev = []
    for _ in range(31):
        w0 = time.perf_counter()
        assimilate(
            PAPER_VALVE,
            c3,
            l3,
            m3,
            table=table,
            prior=Prior(erosion_sigma_ln=REFERENCE_PRIOR_SIGMA_LN),
            with_evidence=True,
        )
        ev.append(time.perf_counter() - w0)
    print(
        f"performance: fleet fit over {n} valves x 3 measurements: median "
        f"{np.median(walls) * 1e3:.1f} ms wall, {np.median(fit_cpu) * 1e3:.1f} ms CPU "
        f"(target <= 1 s) -> median {pop.median:.3f}, "
        f"log-sigma {pop.log_sigma:.3f}; each valve's evidence (its posterior, "
        f"computed when a measurement arrives) {np.median(ev) * 1e3:.2f} ms"
    )
    t0 = time.perf_counter()
    measurement_table(PAPER_VALVE, seed=99)
    print(
        "performance: measurement tables of a new type: "
        f"{time.perf_counter() - t0:.2f} s "
        f"(target <= 10 s); load average {os.getloadavg()[0]:.1f} on "
        f"{os.cpu_count()} cores"
    )


if __name__ == "__main__":
    main()
