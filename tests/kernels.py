"""Which numerical kernels this process runs, and the check of the other-kernels run.

numpy picks its SIMD loops at run time from the CPU (its "dispatch groups" above
the build's baseline) and OpenBLAS its BLAS/LAPACK kernels (the "core"); both move
the last bits of a result from one CPU to the next. ``scripts/test-other-kernels``
runs the suite with every dispatch group switched off
(``NPY_DISABLE_CPU_FEATURES``) and OpenBLAS's Sandybridge core
(``OPENBLAS_CORETYPE``), and sets ``VALVE_LIFE_TEST_BASELINE_KERNELS=1``; the
session then checks that both took effect (an unknown group name only warns, an
unknown core silently falls back), in every worker, before any test runs.
"""

from __future__ import annotations

import os

REQUEST = "VALVE_LIFE_TEST_BASELINE_KERNELS"
"""Environment variable: ``1`` asks the session to check the other kernels."""


def numpy_dispatch() -> dict[str, bool]:
    """numpy's dispatch groups above the baseline, each with whether it runs."""
    from numpy._core import _multiarray_umath as umath

    features: dict[str, bool] = umath.__cpu_features__
    return {name: bool(features.get(name, False)) for name in umath.__cpu_dispatch__}


def openblas_cores() -> list[tuple[str, str]]:
    """(library file, kernel core) of every OpenBLAS loaded by numpy and scipy."""
    import numpy  # noqa: F401  (loads numpy's OpenBLAS)
    import scipy.linalg  # noqa: F401  (loads scipy's own)
    from threadpoolctl import threadpool_info

    return [
        (os.path.basename(i["filepath"]), str(i.get("architecture")))
        for i in threadpool_info()
        if i.get("internal_api") == "openblas"
    ]


def describe() -> str:
    """One line: the dispatch groups that run and the OpenBLAS cores."""
    on = [name for name, active in numpy_dispatch().items() if active]
    cores = ", ".join(f"{core} ({lib})" for lib, core in openblas_cores())
    return (
        f"numpy dispatch groups on: {on or 'none (baseline only)'}; OpenBLAS: {cores}"
    )


def check_baseline_kernels() -> None:
    """Raise unless every numpy dispatch group is off and every OpenBLAS runs the
    core named by ``OPENBLAS_CORETYPE``.

    Raises
    ------
    RuntimeError
        Naming what still runs: a group left on (for this numpy's group names, set
        ``NPY_DISABLE_CPU_FEATURES`` to the groups listed) or a different core.
    """
    on = [name for name, active in numpy_dispatch().items() if active]
    if on:
        raise RuntimeError(
            f"numpy still dispatches to {on} (NPY_DISABLE_CPU_FEATURES="
            f"{os.environ.get('NPY_DISABLE_CPU_FEATURES')!r}); this numpy's groups "
            f"above the baseline are {sorted(numpy_dispatch())}"
        )
    want = os.environ.get("OPENBLAS_CORETYPE", "")
    cores = openblas_cores()
    wrong = [(lib, core) for lib, core in cores if core.lower() != want.lower()]
    if not want or not cores or wrong:
        raise RuntimeError(
            f"OpenBLAS does not run the requested core OPENBLAS_CORETYPE={want!r}: "
            f"{cores or 'no OpenBLAS loaded'}"
        )
