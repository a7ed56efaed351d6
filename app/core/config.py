"""Service settings, read from environment variables prefixed ``VALVE_LIFE_``.

Nothing is read at import time: :func:`get_settings` builds (and caches) the settings
the first time it is asked, and :func:`app.main.create_app` accepts explicit settings,
so tests and the command line never depend on the process environment by accident.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Annotated

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict


class Settings(BaseSettings):
    """valve-life service settings.

    Every field is read from ``VALVE_LIFE_<FIELD NAME>`` (for example
    ``VALVE_LIFE_DATABASE_URL``).
    """

    model_config = SettingsConfigDict(env_prefix="VALVE_LIFE_", extra="ignore")

    database_url: str = Field(
        default="sqlite:///./valve-life.db",
        description=(
            "SQLAlchemy URL: sqlite:///path.db (embedded default) or "
            "postgresql+psycopg://user:password@host:port/db (scale-out)."
        ),
    )
    api_keys: Annotated[tuple[str, ...], NoDecode] = Field(
        default=(),
        description=(
            "Comma-separated bearer keys allowed to write. Empty: the service runs "
            "open (writes need no key) and says so at start-up."
        ),
    )
    max_body_bytes: int = Field(
        default=16 * 1024 * 1024, gt=0, description="Largest request body. [bytes]"
    )
    max_batch_samples: int = Field(
        default=50_000, gt=0, description="Most oil samples in one batch. [1]"
    )
    sqlite_busy_timeout_ms: int = Field(
        default=30_000, ge=0, description="SQLite busy timeout. [ms]"
    )
    db_pool_size: int = Field(
        default=8, gt=0, description="Connections kept in the pool per process. [1]"
    )
    migrations_dir: str | None = Field(
        default=None,
        description=(
            "Directory of the Alembic migrations (holding env.py). Default: the "
            "repository's top-level migrations/ next to the app package, then "
            "./migrations."
        ),
    )
    threads: int = Field(
        default=8,
        gt=0,
        description="Threads per worker that run the sync routes (a capped pool). [1]",
    )
    warm_up: bool = Field(
        default=False,
        description=(
            "Serving tune-up: at start-up compute (or load) every preset's "
            "threshold and erosion rate in the background, so no request waits "
            "for them, and freeze the start-up heap out of the GC. `valve-life "
            "serve` turns it on."
        ),
    )
    result_cache_size: int = Field(
        default=4096,
        ge=0,
        description="Remaining-life and clearance answers memoised per process. [1]",
    )
    type_calibration_draws: int = Field(
        default=32,
        ge=1,
        le=4096,
        description=(
            "Calibration draws (rows) of a new valve type's threshold distribution."
        ),
    )
    type_unit_draws: int = Field(
        default=16,
        ge=1,
        le=4096,
        description="Unit-to-unit draws per calibration draw of that distribution.",
    )
    type_lease_s: float = Field(
        default=30.0,
        gt=0,
        le=3600,
        description=(
            "Seconds a replica's claim on computing a new type lasts without "
            "renewal (renewed every third of it); after that another replica or "
            "a restart takes the computation over."
        ),
    )

    @field_validator("api_keys", mode="before")
    @classmethod
    def _split_keys(cls, value: object) -> object:
        if isinstance(value, str):
            return tuple(k.strip() for k in value.split(",") if k.strip())
        return value

    @property
    def database_backend(self) -> str:
        """``"sqlite"`` or ``"postgresql"``, from the URL."""
        return "sqlite" if self.database_url.startswith("sqlite") else "postgresql"


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """Settings from the environment, built once per process."""
    return Settings()
