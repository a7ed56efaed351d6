"""Contamination classes: the published tables, the NAS rule and ISO 4406 codes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.contamination import (
    CLASSES,
    CUMULATIVE_SIZES,
    DIFFERENTIAL_BINS,
    STANDARDS,
    class_from_counts,
    class_limits,
    convert_class,
    erosion_level,
    iso4406_code,
    iso4406_range,
    iso4406_scale_number,
    normalize_standard,
    parse_class,
)
from engine.exceptions import InputRangeError

NAS_ORDER = CLASSES["NAS1638"]
AS_ORDER = CLASSES["AS4059"]


def test_standards_and_classes() -> None:
    assert STANDARDS == ("GJB420B", "NAS1638", "AS4059", "ISO4406")
    assert NAS_ORDER == ("00", "0", *(str(k) for k in range(1, 13)))
    assert AS_ORDER == ("000", *NAS_ORDER)
    assert CLASSES["GJB420B"] == AS_ORDER


def test_published_values_spot_check() -> None:
    # NAS 1638 class 6 and AS4059 Table 2 class 6, as published.
    diff = class_limits("differential")
    assert [diff["6"][b] for b in DIFFERENTIAL_BINS] == [16000, 2850, 506, 90, 16]
    cum = class_limits("cumulative")
    assert [cum["6"][s] for s in CUMULATIVE_SIZES] == [50000, 19462, 3462, 612, 106, 16]


def test_cumulative_b_is_sum_of_differential() -> None:
    # model.md sec 8: the rows cross-check (cumulative B = sum of differential bins),
    # to the rounding of the published tables (< 0.5 %).
    diff = class_limits("differential")
    cum = class_limits("cumulative")
    for cls in NAS_ORDER[2:]:
        total = sum(diff[cls][b] for b in DIFFERENTIAL_BINS)
        assert cum[cls][">5"] == pytest.approx(total, rel=5e-3)


@pytest.mark.parametrize("standard", ["NAS1638", "AS4059", "GJB420B"])
def test_every_differential_row_round_trips(standard: str) -> None:
    diff = class_limits("differential")
    for cls in NAS_ORDER:
        result = class_from_counts(standard, dict(diff[cls]))
        assert result.name == cls
        assert result.standard == standard
        assert result.exact


def test_every_cumulative_row_round_trips() -> None:
    cum = class_limits("cumulative")
    for cls in AS_ORDER:
        assert class_from_counts("AS4059", dict(cum[cls])).name == cls
        assert class_from_counts("GJB420B", dict(cum[cls])).name == cls


@pytest.mark.parametrize("basis", ["differential", "cumulative"])
def test_one_above_a_limit_gives_the_next_class(basis: str) -> None:
    table = class_limits(basis)
    order = NAS_ORDER if basis == "differential" else AS_ORDER
    for i, cls in enumerate(order[:-1]):
        for size, limit in table[cls].items():
            result = class_from_counts("AS4059", {size: limit + 1}, basis=basis)
            # the next class whose limit admits the count: order[i + 1], except
            # where the published table repeats a limit (>100 um: 0 for 000-0)
            expected = next(c for c in order[i + 1 :] if table[c][size] >= limit + 1)
            assert result.name == expected
            if table[order[i + 1]][size] > limit:
                assert expected == order[i + 1]


def test_highest_class_over_bins_and_aliases() -> None:
    counts = {"5-15": 100, "15-25": 3000, "25-50": 0, "50-100": 0, ">100": 0}
    assert class_from_counts("NAS1638", counts).name == "7"
    assert class_from_counts("NAS1638", {"6-14": 16000, ">70": 16}).name == "6"
    assert class_from_counts("AS4059", {"A": 50001}).name == "7"
    assert class_from_counts("AS4059", {">4": 50000, ">6 um(c)": 19462}).name == "6"
    assert class_from_counts("NAS1638", {"5-15": 0.0}).name == "00"


def test_levels() -> None:
    assert erosion_level("GJB420B", "6") == 6.0
    assert erosion_level("GJB420B", "00") == -1.0
    assert erosion_level("GJB420B", "000") == -2.0
    assert erosion_level("NAS 1638", "12") == 12.0
    assert erosion_level("sae as4059", "7B-F") == 7.0
    assert erosion_level("ISO4406", "16/15/12") == 6.0
    assert not parse_class("ISO4406", "16/15/12").exact
    assert normalize_standard("iso 4406") == "ISO4406"


# ISO 4406 Table 1 as published: scale number N covers (more than, up to and incl.]
ISO_PUBLISHED = {
    1: (0.01, 0.02),
    7: (0.64, 1.3),
    8: (1.3, 2.5),
    13: (40, 80),
    16: (320, 640),
    17: (640, 1300),
    18: (1300, 2500),
    21: (10000, 20000),
    28: (1300000, 2500000),
}


@pytest.mark.parametrize(("code", "bounds"), sorted(ISO_PUBLISHED.items()))
def test_iso4406_boundaries_as_published(
    code: int, bounds: tuple[float, float]
) -> None:
    lower, upper = bounds
    assert iso4406_range(code) == (lower, upper)
    assert iso4406_scale_number(upper) == code  # "up to and including"
    assert iso4406_scale_number(math.nextafter(lower, math.inf)) == code
    assert iso4406_scale_number(lower) == code - 1  # "more than"


def test_iso4406_scale_is_contiguous() -> None:
    previous_upper = 0.01
    for code in range(1, 29):
        lower, upper = iso4406_range(code)
        assert lower == previous_upper
        assert upper > lower
        previous_upper = upper
    assert iso4406_scale_number(0.0) == 0
    with pytest.raises(InputRangeError, match="count_per_ml"):
        iso4406_scale_number(2_500_001)


def test_iso4406_code_from_counts() -> None:
    assert iso4406_code(2000, 500, 70).name == "18/16/13"
    assert iso4406_code(None, 500, 70).name == "-/16/13"
    with pytest.raises(InputRangeError, match="count_14um"):
        iso4406_code(2000, 500, 600)


def test_conversions() -> None:
    assert convert_class("6", "AS4059", "ISO4406").name == "16/15/12"
    assert convert_class("6", "NAS1638", "GJB420B").name == "6"
    assert convert_class("000", "GJB420B", "NAS1638").name == "00"
    assert not convert_class("000", "GJB420B", "NAS1638").exact
    for cls in AS_ORDER:
        iso = convert_class(cls, "AS4059", "ISO4406")
        assert convert_class(iso.name, "ISO4406", "AS4059").name == cls
    # cleaner than class 000 is class 000; dirtier than 12 is out of range
    assert convert_class("5/3/1", "ISO4406", "GJB420B").name == "000"
    with pytest.raises(InputRangeError, match="class 12"):
        parse_class("ISO4406", "27/26/25")


@pytest.mark.parametrize(
    ("standard", "cls"),
    [
        ("NAS1638", "000"),
        ("NAS1638", "13"),
        ("GJB420B", "-1"),
        ("GJB420B", "6B"),
        ("AS4059", "six"),
        ("ISO4406", "16/17/12"),
        ("ISO4406", "29/15/12"),
        ("ISO4406", "16/15"),
    ],
)
def test_bad_class_raises(standard: str, cls: str) -> None:
    with pytest.raises(InputRangeError, match="contamination_class") as info:
        parse_class(standard, cls)
    assert info.value.name == "contamination_class"
    assert info.value.value == cls


def test_bad_standard_lists_allowed() -> None:
    with pytest.raises(InputRangeError, match=r"GJB420B.*NAS1638.*AS4059.*ISO4406"):
        erosion_level("NAS1639", "6")


@pytest.mark.parametrize("value", [-1, math.nan, math.inf, True, "12"])
def test_bad_counts_raise(value: object) -> None:
    with pytest.raises(InputRangeError, match=r"counts_per_100ml\['5-15'\]"):
        class_from_counts("NAS1638", {"5-15": value})  # type: ignore[dict-item]


def test_bad_count_shapes_raise() -> None:
    with pytest.raises(InputRangeError, match="counts_per_100ml"):
        class_from_counts("NAS1638", {})
    with pytest.raises(InputRangeError, match="size bins"):
        class_from_counts("NAS1638", {"2-5": 10})
    with pytest.raises(InputRangeError, match="one basis"):
        class_from_counts("AS4059", {"5-15": 10, "A": 10})
    with pytest.raises(InputRangeError, match="differential"):
        class_from_counts("NAS1638", {"A": 10})
    with pytest.raises(InputRangeError, match="class 12"):
        class_from_counts("NAS1638", {">100": 1025})
    with pytest.raises(InputRangeError, match="iso4406_code"):
        class_from_counts("ISO4406", {"5-15": 10})


# ------------------------------------------------------- contamination as measured
def test_measured_level_is_class_plus_log2_of_governing_ratio() -> None:
    from engine.contamination import class_limits, measured_level

    nas7 = class_limits("differential")["7"]
    # exactly at the class-7 limits (the README's BV-0042 sample): level 7
    assert measured_level("NAS1638", dict(nas7)) == 7.0
    # 20000 in 5-15 (class 7: 16000 < 20000 <= 32000) governs; 15-25 at 3000 is
    # class 6 (2850 < 3000 <= 5700) and does not
    got = measured_level("NAS1638", {"5-15": 20000, "15-25": 3000})
    assert got == pytest.approx(7 + math.log2(20000 / 32000), abs=1e-12)
    # two bins of the class: the nearer to its limit governs
    got = measured_level("NAS1638", {"5-15": 20000, "15-25": 5000})
    assert got == pytest.approx(7 + math.log2(5000 / 5700), abs=1e-12)
    # cumulative (GJB420B / AS4059 Table 2)
    cum = class_limits("cumulative")
    got = measured_level("GJB420B", {">5": 0.75 * cum["6"][">5"]})
    assert got == pytest.approx(6 + math.log2(0.75), abs=1e-12)
    assert measured_level("NAS1638", {"5-15": 0, ">100": 0}) == -2.0


@pytest.mark.parametrize("k", range(1, 13))
def test_measured_level_lies_within_its_class(k: int) -> None:
    from engine.contamination import class_from_counts, class_limits, measured_level

    table = class_limits("differential")
    lo, hi = table[str(k - 1)]["5-15"], table[str(k)]["5-15"]
    for count in np.linspace(lo * 1.0001, hi, 7):
        level = measured_level("NAS1638", {"5-15": float(count)})
        assert class_from_counts("NAS1638", {"5-15": float(count)}).name == str(k)
        assert k - 1 < level <= k


def test_measured_level_iso4406_and_refusals() -> None:
    from engine.contamination import measured_level

    # ISO 4406 counts per 100 mL at >4, >6, >14 µm(c): continuous, not rounded
    a = measured_level("ISO4406", {">4": 160000, ">6": 80000, ">14": 10000})
    b = measured_level("ISO4406", {">4": 160000, ">6": 90000, ">14": 10000})
    assert 7.5 < a < b < 8.6
    with pytest.raises(InputRangeError):
        measured_level("NAS1638", {"5-15": -1})
    with pytest.raises(InputRangeError):
        measured_level("NAS1638", {"5-15": 1e12})  # beyond class 12
    with pytest.raises(InputRangeError):
        measured_level("NAS1638", {"2-5": 10})  # unknown bin
    with pytest.raises(InputRangeError):
        measured_level("ISO4406", {">6": 100, ">14": 1000})  # not cumulative
