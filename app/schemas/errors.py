"""The error envelope, for the OpenAPI document."""

from __future__ import annotations

from pydantic import BaseModel, Field


class FieldErrorModel(BaseModel):
    """One invalid input."""

    loc: list[str | int] = Field(
        description="Where: field path; for a batch it starts with the item's index."
    )
    msg: str = Field(description="What is wrong with it.")
    line: int | None = Field(
        default=None, description="Lab CSV file only: the line (the header is 1)."
    )
    sample_id: str | None = Field(
        default=None, description="Lab CSV file only: the row's sample id."
    )
    column: str | None = Field(
        default=None, description="Lab CSV file only: the column as the file names it."
    )


class ErrorEnvelope(BaseModel):
    """Body of every 4xx and 5xx response."""

    error: str = Field(description="Error class, e.g. ValveNotFound, SampleConflict.")
    detail: str = Field(description="What a maintenance engineer needs to fix it.")
    fields: list[FieldErrorModel] = Field(
        default_factory=list, description="The invalid inputs, where validation failed."
    )


def error_responses(*codes: int) -> dict[int | str, dict[str, object]]:
    """``responses=`` for a route: the envelope for each status code."""
    text = {
        401: "Missing or wrong bearer key (writes only, when keys are configured).",
        403: "The key's roles do not allow this write (the detail names the role).",
        404: "Unknown valve, valve type, aircraft or record.",
        409: "Conflicts with stored data.",
        413: "Request body or batch too large.",
        422: "Invalid input.",
        503: "The valve type is still computing its tables: retry after Retry-After s.",
    }
    return {
        c: {"model": ErrorEnvelope, "description": text.get(c, "Error")} for c in codes
    }
