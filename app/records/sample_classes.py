"""An oil sample as validated: its contamination class and erosion level,
checked against its standard or derived from its particle counts (422 on bad
input), and the prepared sample ready to store.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any

from app.core.errors import (
    UnprocessableInput,
    field_error,
)
from engine import contamination
from engine.exceptions import InputRangeError

ISO_COUNT_KEYS = {">4": "count_4um", ">6": "count_6um", ">14": "count_14um"}


@dataclass(slots=True)
class Prepared:
    """A validated sample, ready to compare and store."""

    index: int | None
    valve_id: str
    sample_id: str
    sampled_at: datetime
    flight_cycles: int
    contamination_standard: str
    contamination_class: str
    particle_counts_per_100ml: dict[str, float] | None
    level: float
    supersedes: str | None = None
    aircraft_registration: str | None = None
    system: str | None = None
    lab_metadata: dict[str, str] | None = None
    """Extra columns of a lab file, kept with the sample (never used by the model;
    not part of a re-send's identity)."""

    def content(self) -> tuple[Any, ...]:
        """What must match for a re-send to be a no-op."""
        return (
            self.valve_id,
            self.sampled_at,
            self.flight_cycles,
            self.contamination_standard,
            self.contamination_class,
            _counts_key(self.particle_counts_per_100ml),
        )

    def row(self, now: datetime) -> dict[str, Any]:
        """Column values for the insert."""
        return {
            "sample_id": self.sample_id,
            "valve_id": self.valve_id,
            "sampled_at": self.sampled_at,
            "flight_cycles": self.flight_cycles,
            "contamination_standard": self.contamination_standard,
            "contamination_class": self.contamination_class,
            "particle_counts_per_100ml": self.particle_counts_per_100ml,
            "level": self.level,
            "supersedes": self.supersedes,
            "created_by": None,
            "lab_metadata": self.lab_metadata,
            "created_at": now,
        }

    def label(self) -> str:
        """How a message names this sample."""
        where = "" if self.index is None else f" (item {self.index})"
        return (
            f"sample {self.sample_id!r}{where}: {self.flight_cycles} flight cycles, "
            f"sampled {self.sampled_at.isoformat()}"
        )


def _counts_key(counts: dict[str, Any] | None) -> Any:
    if counts is None:
        return None
    return tuple(sorted((k, float(v)) for k, v in counts.items()))


# ------------------------------------------------------------------ validation
def _loc(index: int | None, field: str) -> list[str | int]:
    return [field] if index is None else [index, field]


def _bad(index: int | None, field: str, msg: str) -> UnprocessableInput:
    where = field if index is None else f"item {index} {field}"
    return UnprocessableInput(f"{where}: {msg}", [field_error(_loc(index, field), msg)])


def classify(
    standard: str,
    contamination_class: str | None,
    counts: dict[str, float] | None,
    index: int | None = None,
) -> tuple[str, float]:
    """The class name and erosion level of a sample (422 on bad input).

    With particle counts the level is the continuous one they measure
    (:func:`engine.contamination.measured_level`); with a class only, the class's
    level :math:`k`.
    """
    derived = None
    if counts is not None:
        try:
            if standard == "ISO4406":
                unknown = sorted(set(counts) - set(ISO_COUNT_KEYS))
                if unknown or ">6" not in counts or ">14" not in counts:
                    raise _bad(
                        index,
                        "particle_counts_per_100ml",
                        "ISO4406 takes cumulative counts per 100 mL at '>4' "
                        "(optional), '>6' and '>14' µm(c)",
                    )
                derived = contamination.iso4406_code(
                    counts[">4"] / 100.0 if ">4" in counts else None,
                    counts[">6"] / 100.0,
                    counts[">14"] / 100.0,
                )
            else:
                derived = contamination.class_from_counts(standard, counts)
        except InputRangeError as exc:
            msg = f"{exc.value!r} is not allowed: expected {exc.allowed} (per 100 mL)"
            raise _bad(index, "particle_counts_per_100ml", msg) from None
    given = None
    if contamination_class is not None:
        try:
            given = contamination.parse_class(standard, contamination_class)
        except InputRangeError as exc:
            raise _bad(
                index,
                "contamination_class",
                f"{contamination_class!r} is not a {standard} class: expected "
                f"{exc.allowed}",
            ) from None
    if given is not None and derived is not None:
        if given.level != derived.level or (
            standard == "ISO4406" and given.name != derived.name
        ):
            raise _bad(
                index,
                "contamination_class",
                f"class {given.name!r} disagrees with the particle counts, which give "
                f"class {derived.name!r}",
            )
    chosen = given if given is not None else derived
    assert chosen is not None  # the schema requires one of them
    if counts is not None:
        # the level as measured: continuous, within the class (model.md,
        # "Contamination as measured"); the counts were validated above
        return chosen.name, contamination.measured_level(standard, counts)
    return chosen.name, float(chosen.level)
