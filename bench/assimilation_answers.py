"""The assimilation's answers on a fixed set of cases, to compare two versions of
the engine (docs/model.md, "Speed, third pass").

``.venv/bin/python bench/assimilation_answers.py dump OUT.pkl`` runs 48 cases of
:func:`engine.assimilation.assimilate` (the performance case of
bench/assimilation.py under hold and schedule, without measurements and with
evidence; the fleet-evidence case and a fleet prior; the cases of
tests/engine/test_assimilation*.py; a 0.1 um teardown; threshold arrays with and
without a table; an install before the first sample; 200 and 8192 draws;
nfpsv-steel with and without tables) and pickles every field of each Posterior.
Run it in two checkouts (each with its own venv), then
``bench/assimilation_answers.py compare A.pkl B.pkl`` prints, per field, how many
values are equal bit for bit and the largest relative difference. About 15 s.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import pickle
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from engine import PAPER_VALVE, STEEL_VALVE
from engine.assimilation import (
    FAILURE_KIND,
    REFERENCE_PRIOR_SIGMA_LN,
    Measurement,
    Posterior,
    Prior,
    assimilate,
)
from engine.forecast import Forecast
from engine.life import paper_depth_per_cycle
from engine.measurements import MeasurementTable, measurement_table

UM = 1e-6
K = paper_depth_per_cycle()
X0, TH = 50 * UM, 61 * UM
FIXED = Prior(initial_clearance_sigma=0.0, threshold_sigma=0.0, level_halfwidth=0.0)
FAST = Forecast(scenario="schedule", flights_per_maintenance=100)
SCHEDULE = Forecast(scenario="schedule")


def _two_samples(ms: list[Measurement], prior: Prior, **kw: Any) -> Posterior:
    """The tests' valve: samples at 0 and 4000 (levels 6, 8), no table."""
    return assimilate(
        None,
        [0.0, 4000.0],
        [6.0, 8.0],
        ms,
        initial_clearance=X0,
        threshold=TH,
        depth_per_cycle=K,
        prior=prior,
        **kw,
    )


def cases() -> dict[str, Callable[[], Posterior]]:
    """The cases by name (tables computed here: default, 12-unit, steel)."""
    big = MeasurementTable.from_dict(measurement_table(PAPER_VALVE).to_dict())
    small = measurement_table(PAPER_VALVE, n_unit=12)
    steel = measurement_table(STEEL_VALVE, n_unit=12)
    rng = np.random.default_rng(7)
    c = np.arange(1000) * 10.0
    lv = np.clip(np.round(6.0 + np.cumsum(0.05 * rng.standard_normal(1000))), 2, 10)
    kinds = (
        ("clearance_um", None, 50.6),
        ("dead_zone_ma", None, 3.24),
        ("brake_pressure_mpa", 60.0, 20.9),
        ("rise_time_ms", None, 44.0),
    )
    ms = [
        Measurement(
            kinds[j % 4][0], kinds[j % 4][2], 500.0 * j + 250.0, None, kinds[j % 4][1]
        )
        for j in range(20)
    ]
    wide = Prior(erosion_sigma_ln=REFERENCE_PRIOR_SIGMA_LN)
    c3 = np.arange(500.0, 10_001.0, 500.0)
    l3 = np.full(c3.size, 6.0)
    m3 = [
        Measurement("clearance_um", 53.0, 6000.0),
        Measurement("dead_zone_ma", 3.5, 6000.0),
        Measurement("brake_pressure_mpa", 19.5, 6000.0, current_ma=60.0),
    ]
    out: dict[str, Callable[[], Posterior]] = {
        "bench": lambda: assimilate(PAPER_VALVE, c, lv, ms, table=big),
        "bench_nomeas": lambda: assimilate(PAPER_VALVE, c, lv, (), table=big),
        "bench_sched": lambda: assimilate(
            PAPER_VALVE, c, lv, ms, table=big, forecast=SCHEDULE
        ),
        "bench_evidence": lambda: assimilate(
            PAPER_VALVE, c, lv, ms, table=big, with_evidence=True, prior=wide
        ),
        "fleet_ev": lambda: assimilate(
            PAPER_VALVE, c3, l3, m3, table=big, prior=wide, with_evidence=True
        ),
        "fleet_prior": lambda: assimilate(
            PAPER_VALVE,
            c3,
            l3,
            m3,
            table=big,
            prior=Prior(erosion_factor_median=1.33, erosion_sigma_ln=0.53),
            as_of_cycles=10500.0,
        ),
    }

    def teardown(
        value: float, sigma: float, prior: Prior, **kw: Any
    ) -> Callable[[], Posterior]:
        m = Measurement("clearance_um", value, kw.pop("at", 5000.0), sigma)
        return lambda: _two_samples([m], prior, **kw)

    for mu, s in [(53.0, 0.5), (54.5, 0.3), (52.2, 1.0), (59.0, 0.5), (62.0, 0.5)]:
        out[f"analytic_{mu}_{s}"] = teardown(mu, s, FIXED)
    for mu in (53.0, 55.0):
        out[f"brute_{mu}"] = teardown(mu, 0.5, Prior())
    for mu in (59.0, 62.0, 64.0):
        out[f"tail_{mu}"] = teardown(mu, 0.5, Prior())
    out["prior_median"] = teardown(53.9, 0.5, Prior())
    out["teardown_0.1um"] = teardown(53.2, 0.1, Prior(), at=4500.0, as_of_cycles=6000.0)
    out["odd"] = teardown(47.0, 0.2, Prior())
    out["evidence"] = teardown(
        54.0,
        0.3,
        Prior(
            erosion_sigma_ln=1.0,
            initial_clearance_sigma=0.0,
            threshold_sigma=0.0,
            level_halfwidth=0.0,
        ),
        with_evidence=True,
    )
    out["grid"] = teardown(53.0, 0.5, Prior(), at=4000.0, as_of_cycles=5000.0)
    out["sched_analytic"] = teardown(57.0, 0.5, FIXED, at=6500.0, forecast=FAST)
    out["sched_tail"] = teardown(62.0, 0.5, Prior(), at=6500.0, forecast=FAST)
    out["draws_small"] = teardown(53.0, 0.5, Prior(draws=200))
    open_loop = Prior(initial_clearance_sigma=0.0, threshold_sigma=1 * UM)
    out["open_loop"] = lambda: _two_samples([], open_loop, as_of_cycles=5000)
    out["sched_open"] = lambda: _two_samples(
        [], open_loop, as_of_cycles=5000, forecast=SCHEDULE
    )
    out["good2"] = lambda: _two_samples(
        [
            Measurement("clearance_um", 53.2, 4500.0, 0.5, measurement_id="a"),
            Measurement("clearance_um", 53.9, 5000.0, 0.5, measurement_id="b"),
        ],
        Prior(),
    )
    for v in (1.0, 0.0):
        out[f"fail{v:g}"] = lambda v=v: _two_samples(
            [Measurement(FAILURE_KIND, v, 5000.0)], Prior(), as_of_cycles=5000
        )
    no_spread = Prior(
        erosion_sigma_ln=0.0,
        initial_clearance_sigma=0.0,
        threshold_sigma=0.0,
        level_halfwidth=0.0,
        draws=64,
    )
    for a in (4000.0, 4700.0, 6500.0):
        for name, f in (("sched", SCHEDULE), ("fast", FAST)):
            out[f"nospread_{name}_{a}"] = lambda a=a, f=f: _two_samples(
                [], no_spread, as_of_cycles=a, forecast=f
            )

    def long_history() -> Posterior:
        r = np.random.default_rng(11)
        cc = np.arange(1, 101) * 60.0
        ll = np.round(6.5 + 0.8 * np.sin(cc / 900.0) + 0.3 * r.standard_normal(100))
        return assimilate(
            None,
            cc,
            np.clip(ll, 0, 12),
            [Measurement("clearance_um", 51.4, 3000.0, 0.5)],
            initial_clearance=X0,
            threshold=TH,
            depth_per_cycle=K,
            prior=Prior(initial_clearance_sigma=0.0, threshold_sigma=0.0),
            as_of_cycles=6000.0,
        )

    out["long_history"] = long_history
    ct, lt = [0.0, 6000.0, 12000.0], [6.0, 6.0, 6.0]
    x_now = assimilate(PAPER_VALVE, ct, lt, table=small).clearance_p50
    nominal = float(small.predict("brake_pressure_mpa", x_now, current_ma=60.0)[0])
    common = [Measurement("clearance_um", x_now / UM, 12000.0, 0.3)]
    out["table_base"] = lambda: assimilate(PAPER_VALVE, ct, lt, table=small)
    for name, v in (("weak", nominal - 1.0), ("strong", nominal + 1.0), ("odd", 30.0)):
        pressure = Measurement("brake_pressure_mpa", v, 12000.0, current_ma=60.0)
        readings = [pressure] if name == "odd" else [*common, pressure]
        out["table_" + name] = lambda r=readings: assimilate(
            PAPER_VALVE, ct, lt, r, table=small
        )
    out["table_fail_verdict"] = lambda: assimilate(
        PAPER_VALVE,
        ct,
        lt,
        [
            *common,
            Measurement(FAILURE_KIND, 0.0, 12000.0),
            Measurement("dead_zone_ma", 3.3, 11000.0),
        ],
        table=small,
        threshold=np.array([60e-6, 61e-6, 62e-6]),
    )
    pilot = [
        Measurement(k, v, 1984.0, current_ma=cur)
        for k, v, cur in (
            ("clearance_um", 55.2603, None),
            ("dead_zone_ma", 3.7027, None),
            ("brake_pressure_mpa", 19.215, 60.0),
            ("brake_pressure_mpa", 9.0312, 30.0),
            ("quiescent_flow_lpm", 0.5301, None),
            ("rise_time_ms", 38.1549, None),
            ("fall_time_ms", 42.8204, None),
        )
    ]
    cp, lp = [500.0, 1000.0, 1500.0, 2000.0, 2500.0], [7.0, 6.0, 6.0, 7.0, 5.0]
    for name, tab, ev in (("", small, False), ("_big", big, True)):
        out["collapsed_pilot" + name] = lambda t=tab, e=ev: assimilate(
            PAPER_VALVE, cp, lp, pilot, as_of_cycles=2603.9, table=t, with_evidence=e
        )
    out["thr_array_notable"] = lambda: assimilate(
        None,
        [0.0, 4000.0],
        [6.0, 8.0],
        [Measurement("clearance_um", 53.0, 4000.0)],
        initial_clearance=X0,
        threshold=np.linspace(59e-6, 63e-6, 37),
        depth_per_cycle=K,
        as_of_cycles=4500.0,
    )
    out["install_offset"] = lambda: assimilate(
        PAPER_VALVE,
        np.arange(20) * 300.0 + 1000.0,
        np.full(20, 7.0),
        [
            Measurement("clearance_um", 52.0, 4000.0),
            Measurement("rise_time_ms", 43.0, 5000.0),
        ],
        install_cycles=900.0,
        table=big,
        as_of_cycles=7000.0,
        prior=Prior(draws=1000),
    )
    out["draws_large"] = lambda: assimilate(
        PAPER_VALVE, c, lv, ms[:7], table=big, prior=Prior(draws=8192)
    )
    x_steel = float(STEEL_VALVE.pilot.initial_clearance / UM) + 1.5
    cs, ls = np.arange(30) * 400.0, np.full(30, 7.0)
    out["steel_clear"] = lambda: assimilate(
        STEEL_VALVE, cs, ls, [Measurement("clearance_um", x_steel, 8000.0)]
    )
    out["steel_table"] = lambda: assimilate(
        STEEL_VALVE,
        cs,
        ls,
        [
            Measurement("clearance_um", x_steel, 8000.0),
            Measurement("dead_zone_ma", 3.3, 9000.0),
            Measurement("rise_time_ms", 44.0, 10000.0),
        ],
        table=steel,
        with_evidence=True,
    )
    return out


def compare(path_a: str, path_b: str) -> None:
    """Per field: values, how many equal bit for bit, the largest difference."""
    with open(path_a, "rb") as fa, open(path_b, "rb") as fb:
        a, b = pickle.load(fa), pickle.load(fb)
    if a.keys() != b.keys():
        raise SystemExit("different cases")
    worst: dict[str, tuple[float, str]] = collections.defaultdict(lambda: (0.0, ""))
    equal: collections.Counter[str] = collections.Counter()
    total: collections.Counter[str] = collections.Counter()

    def walk(x: Any, y: Any, path: str, field: str) -> None:
        if isinstance(x, dict):
            for k in x:
                walk(x[k], y[k], f"{path}.{k}", k if field in ("", "prior") else field)
        elif isinstance(x, (list, tuple)):
            if len(x) != len(y):
                raise SystemExit(f"{path}: lengths differ")
            for i, (u, v) in enumerate(zip(x, y, strict=True)):
                walk(u, v, f"{path}[{i}]", field)
        elif isinstance(x, float):
            total[field] += 1
            if x == y or (math.isnan(x) and math.isnan(y)):
                equal[field] += 1
                return
            rel = abs(x - y) / max(abs(x), abs(y), 1e-300)
            if rel > worst[field][0]:
                worst[field] = (rel, path)
        elif x != y:
            print(f"DIFFERENT {path}: {x!r} against {y!r}")

    for name in a:
        walk(a[name], b[name], name, "")
    for field in sorted(total):
        rel, where = worst[field]
        print(
            f"{field:24s} values {total[field]:5d}  bit for bit {equal[field]:5d}  "
            f"largest relative difference {rel:.1e} {where}"
        )


def main() -> None:
    if len(sys.argv) == 3 and sys.argv[1] == "dump":
        answers = {n: dataclasses.asdict(f()) for n, f in cases().items()}
        with open(sys.argv[2], "wb") as f:
            pickle.dump(answers, f)
        print(f"{len(answers)} cases -> {sys.argv[2]}")
    elif len(sys.argv) == 4 and sys.argv[1] == "compare":
        compare(sys.argv[2], sys.argv[3])
    else:
        raise SystemExit(__doc__)


if __name__ == "__main__":
    main()
