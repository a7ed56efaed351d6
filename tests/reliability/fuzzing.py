"""Run schemathesis' engine (every phase, every check, fixed seed) and collect the
failures in a readable form."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import schemathesis
from schemathesis import engine as st_engine
from schemathesis.engine import events
from schemathesis.specs.openapi.checks import is_unexpected_http_status_case

SEED = 20261213

# positive_data_acceptance allows a schema-valid request to be refused with these
# statuses; 422 is added for the rules a JSON Schema cannot state (a class that
# exists in its standard, a clearance inside the valve type's range, a pulse no
# longer than the run, a parameter name of the model) and checked precisely by
# validator_accepts_schema_valid_input below.
ACCEPTANCE_STATUSES = ["2xx", "3xx", "401", "403", "404", "409", "422", "429", "5xx"]
VALIDATOR_DETAIL = re.compile(r"^\d+ invalid inputs?: ")
CUSTOM_VALIDATOR_PREFIXES = ("Value error, ", "Assertion failed, ")


@schemathesis.check
def validator_accepts_schema_valid_input(
    ctx: schemathesis.CheckContext, response: schemathesis.Response, case: Any
) -> bool | None:
    """A schema-valid request must pass the request validator's own constraints.

    A 422 for a request the schema admits is fine when a rule the schema cannot
    express refused it: a service rule (a class in its standard, a clearance in
    the type's range) or a custom validator ("Value error, ..."). A built-in
    type or constraint error of the validator ("Input should be a valid
    integer", "String should match pattern") means the documented schema and
    the validator disagree: the bug behind lax or over-strict fields.
    """
    meta = case.meta
    if meta is None or not meta.generation.mode.is_positive:
        return None
    if is_unexpected_http_status_case(case) or response.status_code != 422:
        return None
    if case.media_type and "csv" in case.media_type:
        return None  # any string is schema-valid CSV text
    try:
        body = response.json()
    except ValueError:
        return None
    detail = body.get("detail", "") if isinstance(body, dict) else ""
    if not (isinstance(detail, str) and VALIDATOR_DETAIL.match(detail)):
        return None  # a service rule
    builtin = [
        f
        for f in body.get("fields", [])
        if not str(f.get("msg", "")).startswith(CUSTOM_VALIDATOR_PREFIXES)
    ]
    if builtin:
        raise AssertionError(
            f"a schema-valid request was refused by the validator: {builtin[:3]}"
        )
    return None


def config(
    headers: dict[str, str], max_time: int, max_examples: int
) -> schemathesis.Config:
    """All phases (examples, coverage, fuzzing, stateful), all checks, fixed seed."""
    return schemathesis.Config.from_dict(
        {
            "seed": SEED,
            "max-time": max_time,
            "headers": headers,
            "generation": {"max-examples": max_examples},
            "checks": {
                "enabled": True,
                "positive_data_acceptance": {"expected-statuses": ACCEPTANCE_STATUSES},
            },
        }
    )


@dataclass
class Report:
    """What a run did."""

    cases: int = 0
    failures: dict[tuple[str, str, str], str] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)
    stop_reason: str = ""
    operations: set[str] = field(default_factory=set)

    @property
    def clean(self) -> bool:
        """No failure and no engine error."""
        return not self.failures and not self.errors

    def describe(self) -> str:
        """Every distinct failure with a reproduction."""
        lines = [f"{len(self.failures)} distinct failures in {self.cases} cases:"]
        lines += [f"- {k[0]} [{k[1]}] {k[2]}: {v}" for k, v in self.failures.items()]
        lines += [f"- engine error: {e}" for e in self.errors]
        return "\n".join(lines)


def _repro(case: Any) -> str:
    parts = [f"{case.method} {case.formatted_path}"]
    if case.query:
        parts.append(f"query={case.query}")
    body = getattr(case, "body", None)
    if body is not None and type(body).__name__ != "NotSet":
        parts.append(f"body={str(body)[:400]}")
    return " ".join(parts)


def run(schema: Any) -> Report:
    """Execute every phase and record cases and failures."""
    report = Report()
    for event in st_engine.from_schema(schema).execute():
        if isinstance(event, events.ScenarioFinished | events.FuzzScenarioFinished):
            recorder = event.recorder
            report.cases += len(recorder.cases)
            for node in recorder.cases.values():
                report.operations.add(node.value.operation.label)
            for case_id, checks in recorder.checks.items():
                for check in checks:
                    if check.status.value != "failure":
                        continue
                    info = check.failure_info
                    title = info.failure.title if info else ""
                    key = (recorder.label, check.name, title)
                    if key in report.failures:
                        continue
                    message = info.failure.message if info else ""
                    case = recorder.cases[case_id].value
                    report.failures[key] = f"{message[:600]} -- {_repro(case)}"
        elif isinstance(event, events.NonFatalError):
            report.errors.append(f"{event.label}: {event.value!r}"[:600])
        elif isinstance(event, events.FatalError):
            report.errors.append(f"fatal: {event.exception!r}"[:600])
        elif isinstance(event, events.EngineFinished):
            report.stop_reason = str(event.stop_reason)
    return report
