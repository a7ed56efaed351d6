"""Health probes."""

from typing import Literal

from pydantic import BaseModel, Field


class Live(BaseModel):
    """Liveness: the process answers."""

    status: Literal["ok"]


class Health(BaseModel):
    """Readiness: the database answers."""

    status: Literal["ok"]
    version: str
    database: Literal["sqlite", "postgresql"]
    auth: Literal["bearer", "open"] = Field(description="Whether writes need a key.")
