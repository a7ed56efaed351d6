"""Service settings, read from environment variables prefixed ``VALVE_LIFE_``.

Nothing is read at import time: :func:`get_settings` builds (and caches) the settings
the first time it is asked, and :func:`app.main.create_app` accepts explicit settings,
so tests and the command line never depend on the process environment by accident.
"""

from __future__ import annotations

from functools import cached_property, lru_cache
from typing import Annotated, Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from app.core.security import ApiKey, parse_keys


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
            "Comma-separated bearer keys allowed to write: 'name:roles:secret' "
            "(roles lab, shop, records, admin joined by '+') or a bare secret (an "
            "admin key). Empty: the service runs open (writes need no key) and "
            "says so at start-up."
        ),
    )
    max_body_bytes: int = Field(
        default=16 * 1024 * 1024, gt=0, description="Largest request body. [bytes]"
    )
    max_batch_samples: int = Field(
        default=50_000, gt=0, description="Most oil samples in one batch. [1]"
    )
    max_concurrent_batches: int = Field(
        default=2,
        ge=1,
        le=64,
        description=(
            "Batches (oil samples, lab files, measurements, counter imports) read "
            "and stored at once per worker; another waits for a slot up to "
            "batch_wait_s, then answers 503. Bounds the memory that several large "
            "files hold at once (a 50,000-row batch holds about 50 MB). [1]"
        ),
    )
    batch_wait_s: float = Field(
        default=30.0,
        gt=0,
        le=600,
        description="How long a batch waits for a free batch slot. [s]",
    )
    sqlite_busy_timeout_ms: int = Field(
        default=5_000,
        ge=0,
        description=(
            "SQLite busy timeout: how long a writer waits for the write lock before "
            "the answer is a 503 (shorter than any client's timeout). [ms]"
        ),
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
    result_cache_bytes: int = Field(
        default=64 * 1024 * 1024,
        ge=0,
        description="Most memory the memoised answers and pictures may hold. [bytes]",
    )
    max_header_bytes: int = Field(
        default=16 * 1024,
        ge=1024,
        description="Largest request line plus headers; beyond it a 431. [bytes]",
    )
    max_headers: int = Field(
        default=100, ge=10, description="Most request headers; beyond it a 431. [1]"
    )
    header_timeout_s: float = Field(
        default=10.0,
        gt=0,
        description="Time a client has to send a request's headers. [s]",
    )
    body_timeout_s: float = Field(
        default=30.0,
        gt=0,
        description="Time a client has to send a whole request body (408). [s]",
    )
    keyless_max_body_bytes: int = Field(
        default=64 * 1024,
        gt=0,
        description=(
            "Largest body of a request that needs no key (the calculators: "
            "/service-life, /simulations/*, /erosion-rate; a few hundred bytes "
            "each); beyond it a 413. [bytes]"
        ),
    )
    keyless_body_timeout_s: float = Field(
        default=5.0,
        gt=0,
        description="Time a keyless request has to send its whole body (408). [s]",
    )
    max_keyless_receiving: int = Field(
        default=16,
        gt=0,
        description=(
            "Keyless requests receiving their body at once per worker; more are a "
            "503 at once. Requests still receiving a body never count against "
            "max_concurrent_requests, so they never take a read's or a keyed "
            "write's slot. [1]"
        ),
    )
    keyless_rate_per_minute: int = Field(
        default=0,
        ge=0,
        description=(
            "Keyless requests with a body each client address may send per minute "
            "per worker, with a burst of as many (429 beyond); 0: no limit. [1/min]"
        ),
    )
    access_log: bool = Field(
        default=False,
        description=(
            "One log line per request (logger valve_life.access: client, method, "
            "path with secret query values as ***, status, time, request id)."
        ),
    )
    request_log_format: Literal["text", "json"] = Field(
        default="text",
        description=(
            "Log lines as text or as one JSON object a line (with the request id "
            "of the request they belong to)."
        ),
    )
    keep_alive_timeout_s: float = Field(
        default=5.0, gt=0, description="Idle keep-alive connection lifetime. [s]"
    )
    max_connections: int = Field(
        default=1000,
        gt=0,
        description="Open connections per worker before uvicorn answers 503. [1]",
    )
    max_concurrent_requests: int = Field(
        default=64,
        gt=0,
        description=(
            "Requests in progress per worker before a 503 (the health probes are "
            "exempt). [1]"
        ),
    )
    max_concurrent_writes: int = Field(
        default=4,
        gt=0,
        description=(
            "Write requests running at once per worker; more wait (up to "
            "write_wait_s), so writers never hold every thread. [1]"
        ),
    )
    write_wait_s: float = Field(
        default=5.0,
        ge=0,
        description="How long a write waits for a writer slot before a 503. [s]",
    )
    max_concurrent_renders: int = Field(
        default=2,
        gt=0,
        description=(
            "Pictures drawn at once per worker, in threads of their own; more "
            "requests wait without holding a thread. [1]"
        ),
    )
    pg_lock_timeout_ms: int = Field(
        default=5_000, ge=0, description="PostgreSQL lock_timeout (0: none). [ms]"
    )
    pg_statement_timeout_ms: int = Field(
        default=30_000,
        ge=0,
        description="PostgreSQL statement_timeout (0: none). [ms]",
    )
    min_free_disk_bytes: int = Field(
        default=64 * 1024 * 1024,
        ge=0,
        description="/health is 503 when the SQLite file's disk has less free. [bytes]",
    )
    retry_after_s: int = Field(
        default=2,
        ge=1,
        description="Retry-After of a 503 (storage fault, overload). [s]",
    )

    lab_timezone: str = Field(
        default="UTC",
        description=(
            "IANA zone of lab-file (CSV) dates written without one, e.g. "
            "Europe/Berlin; echoed in the batch answer."
        ),
    )
    lab_date_order: Literal["iso", "day-first", "month-first"] = Field(
        default="iso",
        description=(
            "How lab-file dates like 05.02.2026 are read: iso (refused, never "
            "guessed), day-first (5 February) or month-first (2 May)."
        ),
    )
    lab_column_aliases: dict[str, str] = Field(
        default_factory=dict,
        description=(
            'Lab-file column names -> API fields, a JSON object: {"Probe-Nr": '
            '"sample_id", "Zyklen": "flight_cycles"}; added to the built-in ones.'
        ),
    )
    max_cycles_per_day: float = Field(
        default=40.0,
        gt=0.0,
        description=(
            "Flight cycles per day above which a counter reading (or a record's "
            "aircraft count) contradicts the aircraft's other dated readings "
            "(409)."
        ),
    )
    max_cycles_per_day_by_aircraft_type: dict[str, float] = Field(
        default_factory=dict,
        description=(
            'Per aircraft type, a JSON object: {"ATR72": 14, "A320": 10}; other '
            "types use max_cycles_per_day."
        ),
    )
    type_calibration_draws: int = Field(
        default=64,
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
    type_measurement_units: int = Field(
        default=20,
        ge=2,
        le=1000,
        description=(
            "Perturbed units of a new valve type's measurement tables ("
            "each unit costs one simulation per clearance of the grid)."
        ),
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

    @field_validator("api_keys")
    @classmethod
    def _check_keys(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        parse_keys(value)  # a bad entry fails at start-up, naming the entry
        return value

    @cached_property
    def keys(self) -> tuple[ApiKey, ...]:
        """The configured keys with their names and roles (app.core.security)."""
        return parse_keys(self.api_keys)

    @property
    def database_backend(self) -> str:
        """``"sqlite"`` or ``"postgresql"``, from the URL."""
        return "sqlite" if self.database_url.startswith("sqlite") else "postgresql"


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """Settings from the environment, built once per process."""
    return Settings()
