"""Oil contamination classes: GJB420B, NAS 1638, SAE AS4059 and ISO 4406.

The erosion law of :mod:`engine.erosion` needs one number per oil sample, the
contamination *level* :math:`l` (the rate doubles per level, paper Fig 16 and
Table 4). Labs report a class in one of four standards, or raw particle counts.
This module turns either into a class and a level.

Standards and tables (shipped in ``engine/data``):

- **NAS 1638** = **SAE AS4059 Table 1** (differential): maximum particle counts per
  100 mL in the bins 5-15, 15-25, 25-50, 50-100 and >100 µm (ISO 4402 sizes;
  6-14, 14-21, 21-38, 38-70, >70 µm(c) in ISO 11171 sizes), classes 00, 0, 1 ... 12.
- **SAE AS4059 Table 2** (cumulative): maximum counts per 100 mL above 1, 5, 15,
  25, 50, 100 µm (size codes A-F; >4, >6, >14, >21, >38, >70 µm(c)), classes
  000, 00, 0, 1 ... 12.
- **GJB420B** (the paper's standard): uses the AS4059 size bins and doubles per
  level. *Assumption*: GJB420B level k is AS4059 class k, with the AS4059 tables.
- **ISO 4406**: a code ``R4/R6/R14`` of scale numbers of the cumulative counts per
  mL at >=4, >=6 and >=14 µm(c) (``-/R6/R14`` when the >=4 µm count is not given).

A class from counts is the *highest* class over the size bins given (the NAS
rule): each bin gets the smallest class whose limit admits its count.

Levels (the numeric input of the erosion law): GJB420B, NAS 1638 and AS4059 class
k is level k; class 00 is level -1 and class 000 is level -2 (*assumption*: the
doubling per level continues below class 0, which the tables support, as each
row halves the next one). An ISO 4406 code maps to a level through the approximate
conversion of :func:`convert_class`.

References
----------
.. [1] Paper, sec 4.1.2(3) and Fig 16: GJB420B concentration doubles per level.
.. [2] NAS 1638 (1964, cancelled), reproduced as SAE AS4059E Table 1.
.. [3] SAE AS4059E, "Aerospace Fluid Power - Cleanliness Classification for
   Hydraulic Fluids", Tables 1-2.
.. [4] ISO 4406:2021, "Hydraulic fluid power - Fluids - Method for coding the
   level of contamination by solid particles", Table 1.
"""

from __future__ import annotations

import csv
import functools
import itertools
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from types import MappingProxyType

from engine.exceptions import InputRangeError

__all__ = [
    "CLASSES",
    "CUMULATIVE_SIZES",
    "DIFFERENTIAL_BINS",
    "ISO4406_MAX_SCALE_NUMBER",
    "STANDARDS",
    "ContaminationClass",
    "class_from_counts",
    "class_limits",
    "convert_class",
    "erosion_level",
    "iso4406_code",
    "iso4406_range",
    "iso4406_scale_number",
    "measured_level",
    "normalize_standard",
    "parse_class",
]

STANDARDS: tuple[str, ...] = ("GJB420B", "NAS1638", "AS4059", "ISO4406")
"""The contamination standards understood, in their canonical spelling."""

DIFFERENTIAL_BINS: tuple[str, ...] = ("5-15", "15-25", "25-50", "50-100", ">100")
"""Differential size bins of NAS 1638 / AS4059 Table 1, in µm (ISO 4402 sizes)."""

CUMULATIVE_SIZES: tuple[str, ...] = (">1", ">5", ">15", ">25", ">50", ">100")
"""Cumulative sizes of AS4059 Table 2 (codes A-F), in µm (as GJB420B-2006)."""

_DIFFERENTIAL_ALIASES: Mapping[str, str] = MappingProxyType(
    {
        "6-14": "5-15",
        "14-21": "15-25",
        "21-38": "25-50",
        "38-70": "50-100",
        ">70": ">100",
    }
)
_CUMULATIVE_ALIASES: Mapping[str, str] = MappingProxyType(
    {
        "A": ">1",
        "B": ">5",
        "C": ">15",
        "D": ">25",
        "E": ">50",
        "F": ">100",
        ">4": ">1",
        ">6": ">5",
        ">14": ">15",
        ">21": ">25",
        ">38": ">50",
    }
)

_NAS_CLASSES: tuple[str, ...] = ("00", "0", *(str(k) for k in range(1, 13)))
_AS4059_CLASSES: tuple[str, ...] = ("000", *_NAS_CLASSES)

ISO4406_MAX_SCALE_NUMBER = 28
"""Highest ISO 4406 scale number of the published table (> 1.3e6 to 2.5e6 per mL)."""

CLASSES: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "GJB420B": _AS4059_CLASSES,
        "NAS1638": _NAS_CLASSES,
        "AS4059": _AS4059_CLASSES,
        "ISO4406": ("R4/R6/R14 or -/R6/R14 with scale numbers 0-28, non-increasing",),
    }
)
"""Allowed classes per standard (ISO 4406: the form of a code, in words)."""

_LEVEL_OF_CLASS: Mapping[str, int] = MappingProxyType(
    {"000": -2, "00": -1, **{str(k): k for k in range(13)}}
)


@dataclass(frozen=True, slots=True)
class ContaminationClass:
    """A validated contamination class.

    Attributes
    ----------
    standard : str
        Canonical standard name, one of :data:`STANDARDS`.
    name : str
        Canonical class string (``"6"``, ``"00"``, ``"18/16/13"``).
    level : float
        Numeric level of the erosion law (GJB420B/AS4059 class number; 00 is -1,
        000 is -2; ISO 4406 through :func:`convert_class`). [1]
    exact : bool
        False when the level comes from an approximate conversion (ISO 4406).
    """

    standard: str
    name: str
    level: float
    exact: bool


# --------------------------------------------------------------------------- tables
@functools.cache
def _tables() -> tuple[
    Mapping[str, Mapping[str, float]], Mapping[str, Mapping[str, float]]
]:
    """Load the differential and cumulative class tables (class -> bin -> limit)."""
    differential: dict[str, dict[str, float]] = {}
    cumulative: dict[str, dict[str, float]] = {}
    path = resources.files("engine") / "data" / "contamination_classes.csv"
    with path.open("r", encoding="utf-8") as handle:
        for row in csv.DictReader(handle):
            target = differential if row["basis"] == "differential" else cumulative
            target.setdefault(row["class"], {})[row["size_range_um"]] = float(
                row["max_count_per_100mL"]
            )
    return (
        MappingProxyType({k: MappingProxyType(v) for k, v in differential.items()}),
        MappingProxyType({k: MappingProxyType(v) for k, v in cumulative.items()}),
    )


@functools.cache
def _iso_table() -> tuple[tuple[int, float, float], ...]:
    """Load the ISO 4406 scale (code, more than, up to and including) per mL."""
    path = resources.files("engine") / "data" / "iso4406_codes.csv"
    with path.open("r", encoding="utf-8") as handle:
        rows = [
            (
                int(r["iso4406_code"]),
                float(r["more_than_per_mL"]),
                float(r["up_to_incl_per_mL"]),
            )
            for r in csv.DictReader(handle)
        ]
    return tuple(sorted(rows))


def class_limits(basis: str = "differential") -> Mapping[str, Mapping[str, float]]:
    """Return the class table: maximum counts per 100 mL by class and size bin.

    Parameters
    ----------
    basis : {"differential", "cumulative"}
        ``"differential"``: NAS 1638 = AS4059 Table 1, bins
        :data:`DIFFERENTIAL_BINS`. ``"cumulative"``: AS4059 Table 2, sizes
        :data:`CUMULATIVE_SIZES`.

    Returns
    -------
    mapping of str to mapping of str to float
        ``limits[class][bin]``, the largest count per 100 mL the class admits in
        that bin. [count per 100 mL]

    Raises
    ------
    InputRangeError
        If ``basis`` is not one of the two.
    """
    differential, cumulative = _tables()
    if basis == "differential":
        return differential
    if basis == "cumulative":
        return cumulative
    raise InputRangeError("basis", basis, "'differential' or 'cumulative'")


# ------------------------------------------------------------------------ parsing
def normalize_standard(standard: str) -> str:
    """Return the canonical name of a contamination standard.

    Parameters
    ----------
    standard : str
        A standard's name; case, spaces, hyphens and an ``SAE`` prefix are ignored
        (``"NAS 1638"``, ``"sae-as4059"``, ``"iso4406"``), and so are an ISO 4406
        edition year (``"ISO 4406:1999"``, ``":2021"``) and an AS4059 revision
        letter E or F (``"AS4059F"``, ``"SAE AS4059 Rev F"``).

    Returns
    -------
    str
        One of :data:`STANDARDS`.

    Raises
    ------
    InputRangeError
        If the standard is unknown.
    """
    if not isinstance(standard, str):
        raise InputRangeError("standard", standard, f"one of {list(STANDARDS)}")
    # ISO 4406:1999 and :2021 are one code; AS4059 revisions E and F one table
    key = re.sub(r":\s*(19|20)\d\d\s*$", "", standard.strip())
    key = re.sub(r"[\s_\-/.]", "", key).upper()
    if key.startswith("SAE"):
        key = key[3:]
    key = re.sub(r"^AS4059(?:REV)?[EF]$", "AS4059", key)
    key = {"AS4059E": "AS4059", "GJB420": "GJB420B", "GJB420B2006": "GJB420B"}.get(
        key, key
    )
    if key not in STANDARDS:
        raise InputRangeError("standard", standard, f"one of {list(STANDARDS)}")
    return key


_ISO_RE = re.compile(r"^\s*(-|\d{1,2})\s*/\s*(\d{1,2})\s*/\s*(\d{1,2})\s*$")
_AS_RE = re.compile(r"^\s*(000|00|0|[1-9]|1[0-2])\s*([A-F](?:\s*-\s*[A-F])?)?\s*$")


def parse_class(standard: str, contamination_class: str) -> ContaminationClass:
    """Validate a class string of a standard and return it with its level.

    Parameters
    ----------
    standard : str
        Standard, see :func:`normalize_standard`.
    contamination_class : str
        The class as the lab reports it: ``"6"``, ``"00"``, ``"000"`` (GJB420B and
        AS4059 only); AS4059 may carry size letters (``"6B-F"``, ``"7B"``), which
        are kept in the name and do not change the level; ISO 4406 ``"18/16/13"``
        or ``"-/16/13"``.

    Returns
    -------
    ContaminationClass
        Canonical standard and class, level, and whether the level is exact.

    Raises
    ------
    InputRangeError
        If the standard is unknown or the class is not one of the standard's
        classes (the message lists the allowed ones).
    """
    if not isinstance(standard, str):
        raise InputRangeError("standard", standard, f"one of {list(STANDARDS)}")
    if not isinstance(contamination_class, str):
        std = normalize_standard(standard)
        raise InputRangeError(
            "contamination_class",
            contamination_class,
            f"a {std} class: {', '.join(CLASSES[std])}",
        )
    return _parse_class(standard, contamination_class)


@functools.lru_cache(maxsize=4096)
def _parse_class(standard: str, contamination_class: str) -> ContaminationClass:
    std = normalize_standard(standard)
    allowed = ", ".join(CLASSES[std])
    if not isinstance(contamination_class, str):
        raise InputRangeError(
            "contamination_class", contamination_class, f"a {std} class: {allowed}"
        )
    if std == "ISO4406":
        match = _ISO_RE.match(contamination_class)
        if match is None:
            raise InputRangeError(
                "contamination_class",
                contamination_class,
                f"an ISO 4406 code: {allowed}",
            )
        codes = [None if g == "-" else int(g) for g in match.groups()]
        given = [c for c in codes if c is not None]
        if any(c > ISO4406_MAX_SCALE_NUMBER for c in given) or any(
            a < b for a, b in itertools.pairwise(given)
        ):
            raise InputRangeError(
                "contamination_class",
                contamination_class,
                f"an ISO 4406 code: {allowed}",
            )
        name = "/".join("-" if c is None else str(c) for c in codes)
        level = _iso_level(tuple(codes), contamination_class)
        return ContaminationClass(std, name, float(level), exact=False)
    match = _AS_RE.match(contamination_class)
    number = None if match is None else match.group(1)
    letters = None if match is None else match.group(2)
    if (
        number is None
        or number not in CLASSES[std]
        or (letters is not None and std != "AS4059")
    ):
        raise InputRangeError(
            "contamination_class", contamination_class, f"a {std} class: {allowed}"
        )
    name = number if letters is None else number + re.sub(r"\s", "", letters)
    return ContaminationClass(std, name, float(_LEVEL_OF_CLASS[number]), exact=True)


def erosion_level(standard: str, contamination_class: str) -> float:
    """Numeric contamination level of a class, the input of the erosion law.

    Parameters
    ----------
    standard : str
        Standard, see :func:`normalize_standard`.
    contamination_class : str
        Class string, see :func:`parse_class`.

    Returns
    -------
    float
        Level :math:`l` of :func:`engine.erosion.erosion_rate`. [1]

    Raises
    ------
    InputRangeError
        For an unknown standard or class.

    Notes
    -----
    Assumptions: GJB420B level k = AS4059 class k = NAS 1638 class k; class 00 is
    level -1 and class 000 is level -2 (the doubling continues below class 0).
    An ISO 4406 code maps to the AS4059 class of :func:`convert_class`, an
    approximate conversion.
    """
    return parse_class(standard, contamination_class).level


# ----------------------------------------------------------------- counts -> class
def _check_count(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputRangeError(name, value, "a finite count >= 0")
    number = float(value)
    if not math.isfinite(number) or number < 0.0:
        raise InputRangeError(name, value, "a finite count >= 0")
    return number


def _canonical_bins(
    counts: Mapping[str, object], basis: str | None
) -> tuple[str, dict[str, float]]:
    """Map the count keys to canonical bins and decide the basis."""
    if not isinstance(counts, Mapping) or not counts:
        raise InputRangeError(
            "counts_per_100ml",
            counts,
            f"a non-empty mapping of size bin to count; bins {list(DIFFERENTIAL_BINS)}"
            f" (differential) or {list(CUMULATIVE_SIZES)} (cumulative)",
        )
    diff: dict[str, float] = {}
    cum: dict[str, float] = {}
    for key, value in counts.items():
        k = re.sub(r"\s|um|µm|\(c\)", "", str(key)) if isinstance(key, str) else key
        number = _check_count(f"counts_per_100ml[{key!r}]", value)
        in_diff = k in DIFFERENTIAL_BINS or k in _DIFFERENTIAL_ALIASES
        in_cum = k in CUMULATIVE_SIZES or k in _CUMULATIVE_ALIASES
        if not (in_diff or in_cum):
            raise InputRangeError(
                "counts_per_100ml",
                key,
                f"size bins {list(DIFFERENTIAL_BINS)} (differential, µm) or "
                f"{list(CUMULATIVE_SIZES)} / A-F (cumulative, µm)",
            )
        if in_diff:
            diff[_DIFFERENTIAL_ALIASES.get(k, k)] = number
        if in_cum:
            cum[_CUMULATIVE_ALIASES.get(k, k)] = number
    only_diff = set(diff) - set(cum)
    only_cum = set(cum) - set(diff)
    if basis is None:
        if only_diff and only_cum:
            raise InputRangeError(
                "counts_per_100ml",
                dict(counts),
                "counts of one basis: differential bins or cumulative sizes, not both",
            )
        basis = "cumulative" if only_cum else "differential"
    if basis == "differential":
        if only_cum:
            raise InputRangeError(
                "counts_per_100ml",
                sorted(only_cum),
                f"differential bins {list(DIFFERENTIAL_BINS)}",
            )
        return basis, diff
    if basis == "cumulative":
        if only_diff:
            raise InputRangeError(
                "counts_per_100ml",
                sorted(only_diff),
                f"cumulative sizes {list(CUMULATIVE_SIZES)}",
            )
        return basis, cum
    raise InputRangeError("basis", basis, "None, 'differential' or 'cumulative'")


def class_from_counts(
    standard: str,
    counts_per_100ml: Mapping[str, float],
    *,
    basis: str | None = None,
) -> ContaminationClass:
    """Class of an oil sample from its particle counts per 100 mL (NAS rule).

    Parameters
    ----------
    standard : {"GJB420B", "NAS1638", "AS4059"}
        Standard of the answer.
    counts_per_100ml : mapping of str to float
        Particle counts per 100 mL by size bin. Differential bins
        ``"5-15", "15-25", "25-50", "50-100", ">100"`` (µm; the ISO 11171 labels
        ``"6-14" ... ">70"`` are accepted too) or, for GJB420B and AS4059,
        cumulative sizes ``">1", ">5", ">15", ">25", ">50", ">100"`` (or ``"A"``-
        ``"F"``, ``">4"`` ... ``">70"`` µm(c)). Any non-empty subset. [count per
        100 mL]
    basis : {None, "differential", "cumulative"}, optional
        Force the table; by default it follows from the keys (``">100"`` alone is
        the same in both tables).

    Returns
    -------
    ContaminationClass
        The highest class over the bins given, each bin taking the smallest class
        whose limit admits its count.

    Raises
    ------
    InputRangeError
        Unknown standard (ISO 4406 is coded from counts per mL by
        :func:`iso4406_code`), unknown bin, a negative, non-finite or non-numeric
        count, counts above the class-12 limit, or cumulative counts for NAS 1638.
    """
    std = normalize_standard(standard)
    if std == "ISO4406":
        raise InputRangeError(
            "standard",
            standard,
            "GJB420B, NAS1638 or AS4059 (ISO 4406 codes come from counts per mL: "
            "iso4406_code)",
        )
    basis, counts = _canonical_bins(counts_per_100ml, basis)
    if std == "NAS1638" and basis != "differential":
        raise InputRangeError(
            "counts_per_100ml",
            dict(counts_per_100ml),
            f"NAS 1638 differential bins {list(DIFFERENTIAL_BINS)}",
        )
    table = class_limits(basis)
    order = _AS4059_CLASSES if basis == "cumulative" else _NAS_CLASSES
    worst = 0
    for size, count in counts.items():
        index = next(
            (i for i, cls in enumerate(order) if count <= table[cls][size]), None
        )
        if index is None:
            raise InputRangeError(
                f"counts_per_100ml[{size!r}]",
                count,
                f"at most {table['12'][size]:g} per 100 mL (class 12, the top of "
                "the table)",
            )
        worst = max(worst, index)
    name = order[worst]
    if std == "NAS1638" and name == "000":  # pragma: no cover - NAS has no 000
        name = "00"
    return ContaminationClass(std, name, float(_LEVEL_OF_CLASS[name]), exact=True)


def measured_level(
    standard: str,
    counts_per_100ml: Mapping[str, float],
    *,
    basis: str | None = None,
) -> float:
    """Compute the continuous contamination level of a sample from its counts.

    Parameters
    ----------
    standard : {"GJB420B", "NAS1638", "AS4059", "ISO4406"}
        Standard of the class.
    counts_per_100ml : mapping of str to float
        Particle counts per 100 mL by size bin, as :func:`class_from_counts`;
        for ISO 4406 the cumulative counts at ``">4"`` (optional), ``">6"`` and
        ``">14"`` µm(c). [count per 100 mL]
    basis : {None, "differential", "cumulative"}, optional
        As :func:`class_from_counts`.

    Returns
    -------
    float
        The level as measured, -2 to 12: the sample's class :math:`k` plus
        :math:`\\log_2` of the governing bin's count over its class-:math:`k`
        limit, so within :math:`(k-1, k]` (the limits double per class); the
        governing bin is the one of the highest class, the nearest to its limit
        among ties. ISO 4406: the highest over the sizes of the continuous
        AS4059 level at which the Table 2 limit equals the count (log-linear
        between the rows, as :func:`convert_class`). [1]

    Raises
    ------
    InputRangeError
        As :func:`class_from_counts` (or :func:`iso4406_code`): unknown bins or
        standard, negative or non-finite counts, counts beyond class 12.

    Notes
    -----
    A class is an upper bound on the counts: a sample of class :math:`k` lies
    between the limits of :math:`k-1` and :math:`k`. Reading it as level
    :math:`k` biases the erosion rate high (by :math:`1/\\ln 2 \\approx 1.44`
    times on average for a level uniform within the class); the counts give the
    level without that bias. Zero counts in every bin give the cleanest level,
    -2.
    """
    std = normalize_standard(standard)
    if std == "ISO4406":
        sizes = {">4": ">1", ">6": ">5", ">14": ">15"}
        unknown = sorted(set(counts_per_100ml) - set(sizes))
        if unknown or ">6" not in counts_per_100ml or ">14" not in counts_per_100ml:
            raise InputRangeError(
                "counts_per_100ml",
                dict(counts_per_100ml),
                "ISO 4406 cumulative counts per 100 mL at '>4' (optional), '>6' "
                "and '>14' µm(c)",
            )
        c4 = counts_per_100ml.get(">4")
        iso4406_code(  # validates (cumulative, within the table)
            None if c4 is None else c4 / 100.0,
            counts_per_100ml[">6"] / 100.0,
            counts_per_100ml[">14"] / 100.0,
        )
        levels = [
            _level_at(sizes[key], float(value))
            for key, value in counts_per_100ml.items()
            if float(value) > 0.0
        ]
        best = max(levels, default=-math.inf)
        return float(min(max(best, -2.0), 12.0))
    cls = class_from_counts(std, counts_per_100ml, basis=basis)
    basis, counts = _canonical_bins(counts_per_100ml, basis)
    table = class_limits(basis)
    name = "00" if cls.name == "000" and basis == "differential" else cls.name
    limits = table[name]
    ratios = [count / limits[size] for size, count in counts.items() if count > 0.0]
    if not ratios:
        return -2.0
    return float(max(cls.level + math.log2(max(ratios)), -2.0))


# ----------------------------------------------------------------------- ISO 4406
def iso4406_scale_number(count_per_ml: float) -> int:
    """ISO 4406 scale number of a cumulative particle count per mL.

    Parameters
    ----------
    count_per_ml : float
        Cumulative count per mL at one size. [count per mL]

    Returns
    -------
    int
        The scale number N with ``more_than(N) < count <= up_to(N)``, per ISO 4406
        Table 1 (N = 1 is > 0.01 to 0.02 per mL ... N = 28 is > 1.3e6 to 2.5e6).
        Counts at or below 0.01 per mL give 0 (an extension: the published table
        starts at 1).

    Raises
    ------
    InputRangeError
        For a negative, non-finite or non-numeric count, or one above 2.5e6 per mL
        (beyond scale number 28).
    """
    count = _check_count("count_per_ml", count_per_ml)
    table = _iso_table()
    if count <= table[0][1]:
        return 0
    for code, _lower, upper in table:
        if count <= upper:
            return code
    raise InputRangeError(
        "count_per_ml",
        count_per_ml,
        f"at most {table[-1][2]:g} per mL (scale number 28)",
    )


def iso4406_range(scale_number: int) -> tuple[float, float]:
    """Count range per mL of an ISO 4406 scale number.

    Parameters
    ----------
    scale_number : int
        0 to 28 (0: at most 0.01 per mL, an extension of the published table).

    Returns
    -------
    tuple of float
        ``(more_than, up_to_and_including)``. [count per mL]

    Raises
    ------
    InputRangeError
        If the scale number is not an integer from 0 to 28.
    """
    if isinstance(scale_number, bool) or not isinstance(scale_number, int):
        raise InputRangeError("scale_number", scale_number, "an integer 0-28")
    table = _iso_table()
    if scale_number == 0:
        return 0.0, table[0][1]
    for code, lower, upper in table:
        if code == scale_number:
            return lower, upper
    raise InputRangeError("scale_number", scale_number, "an integer 0-28")


def iso4406_code(
    count_4um: float | None, count_6um: float, count_14um: float
) -> ContaminationClass:
    """ISO 4406 code from cumulative particle counts per mL.

    Parameters
    ----------
    count_4um : float or None
        Particles per mL at >= 4 µm(c); ``None`` gives a ``-/R6/R14`` code.
        [count per mL]
    count_6um : float
        Particles per mL at >= 6 µm(c). [count per mL]
    count_14um : float
        Particles per mL at >= 14 µm(c). [count per mL]

    Returns
    -------
    ContaminationClass
        The code ``"R4/R6/R14"`` with its approximate level.

    Raises
    ------
    InputRangeError
        For a negative or non-finite count, counts that increase with size
        (cumulative counts cannot), or a count beyond scale number 28.
    """
    names = ("count_4um", "count_6um", "count_14um")
    values = [
        None if v is None and n == "count_4um" else _check_count(n, v)
        for n, v in zip(names, (count_4um, count_6um, count_14um), strict=True)
    ]
    given = [(n, v) for n, v in zip(names, values, strict=True) if v is not None]
    for (n_small, v_small), (n_big, v_big) in itertools.pairwise(given):
        if v_big > v_small:
            raise InputRangeError(
                n_big, v_big, f"<= {n_small} = {v_small:g} (cumulative counts)"
            )
    parts = ["-" if v is None else str(iso4406_scale_number(v)) for v in values]
    return parse_class("ISO4406", "/".join(parts))


# -------------------------------------------------------------------- conversions
_ISO_SIZES = (">1", ">5", ">15")  # AS4059 A, B, C = >4, >6, >14 µm(c)


def _level_at(size: str, count_per_100ml: float) -> float:
    """Continuous AS4059 level at which the cumulative limit at ``size`` is ``count``.

    Log-linear interpolation of level against ln(limit) through the Table 2 rows;
    outside the table the doubling per level extrapolates.
    """
    table = class_limits("cumulative")
    levels = [float(_LEVEL_OF_CLASS[c]) for c in _AS4059_CLASSES]
    logs = [math.log(table[c][size]) for c in _AS4059_CLASSES]
    x = math.log(count_per_100ml)
    if x <= logs[0]:
        return levels[0] + (x - logs[0]) / math.log(2.0)
    if x >= logs[-1]:
        return levels[-1] + (x - logs[-1]) / math.log(2.0)
    for i in range(len(logs) - 1):
        if x <= logs[i + 1]:
            frac = (x - logs[i]) / (logs[i + 1] - logs[i])
            return levels[i] + frac * (levels[i + 1] - levels[i])
    raise AssertionError("unreachable")  # pragma: no cover


def _iso_level(codes: tuple[int | None, ...], text: str) -> int:
    """AS4059 level of an ISO 4406 code (approximate; see :func:`convert_class`)."""
    worst = -math.inf
    for size, code in zip(_ISO_SIZES, codes, strict=True):
        if code is None:
            continue
        lower, upper = iso4406_range(code)
        representative = math.sqrt(max(lower, upper / 2.0) * upper)  # per mL
        worst = max(worst, _level_at(size, 100.0 * representative))
    level = max(math.floor(worst + 0.5), -2)
    if level > 12:
        raise InputRangeError(
            "contamination_class",
            text,
            "an ISO 4406 code no dirtier than AS4059 class 12 (about 23/21/18)",
        )
    return level


def convert_class(
    contamination_class: str, from_standard: str, to_standard: str
) -> ContaminationClass:
    """Convert a class between standards (approximate where ISO 4406 is involved).

    Parameters
    ----------
    contamination_class : str
        Class in ``from_standard``, see :func:`parse_class`.
    from_standard, to_standard : str
        Standards, see :func:`normalize_standard`.

    Returns
    -------
    ContaminationClass
        The class in ``to_standard``; ``exact`` says whether the conversion is
        exact.

    Raises
    ------
    InputRangeError
        For an unknown standard or class, or a class with no counterpart.

    Notes
    -----
    - GJB420B, NAS 1638 and AS4059: class k is class k (NAS 1638 = AS4059 Table 1
      by definition; GJB420B = AS4059 is an *assumption*). AS4059/GJB420B class
      000 becomes NAS 1638 class 00, the cleanest NAS class, which admits it.
    - To ISO 4406 (*approximate*): the scale numbers of the AS4059 Table 2 limits
      of the class at >4, >6, >14 µm(c) (size codes A, B, C), per mL. Class 6 gives
      16/15/12.
    - From ISO 4406 (*approximate*): each scale number's range is represented by
      its geometric midpoint, converted to a continuous AS4059 level by log-linear
      interpolation of the Table 2 limits at that size; the class is the highest
      level over the sizes given, rounded to the nearest integer, at least 000.
      Every AS4059 class survives the round trip class -> ISO -> class.
    """
    source = parse_class(from_standard, contamination_class)
    target = normalize_standard(to_standard)
    if target == source.standard:
        return source
    level = int(source.level)
    if target == "ISO4406":
        table = class_limits("cumulative")
        cls = {v: k for k, v in _LEVEL_OF_CLASS.items()}[level]
        codes = [iso4406_scale_number(table[cls][s] / 100.0) for s in _ISO_SIZES]
        converted = parse_class("ISO4406", "/".join(str(c) for c in codes))
        return converted
    name = {v: k for k, v in _LEVEL_OF_CLASS.items()}[level]
    if target == "NAS1638" and name == "000":
        name = "00"
    exact = source.exact and not (target == "NAS1638" and level == -2)
    return ContaminationClass(target, name, float(_LEVEL_OF_CLASS[name]), exact=exact)
