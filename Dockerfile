# valve-life service image: python:3.11-slim, non-root, migrations then serve.
#
#   docker build -t valve-life .
#   docker run -p 8000:8000 -e VALVE_LIFE_API_KEYS=change-me -v valve-life:/data valve-life
#
# Without VALVE_LIFE_API_KEYS the service refuses to bind 0.0.0.0 (writes would be
# open to anyone); pass `valve-life serve --host 0.0.0.0 --insecure` as the command
# to run it open on purpose. For PostgreSQL set VALVE_LIFE_DATABASE_URL to
# postgresql+psycopg://user:password@host:5432/db (several replicas may share it).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin valvelife \
    && mkdir -p /data \
    && chown valvelife:valvelife /data

WORKDIR /app

# The pinned dependencies first (requirements/lock.txt, the versions CI tested;
# `bash scripts/lock` re-resolves them), for the layer cache; then the package
# (engine + app) without resolving anything again.
COPY requirements/lock.txt ./requirements/lock.txt
RUN pip install -r requirements/lock.txt
COPY pyproject.toml README.md ./
COPY engine ./engine
COPY app ./app
RUN pip install --no-deps .

# The wheel carries engine/ and app/ only; the Alembic migrations stay a top-level
# directory (the project's layout) and are found through VALVE_LIFE_MIGRATIONS_DIR.
COPY alembic.ini ./
COPY migrations ./migrations

ENV VALVE_LIFE_DATABASE_URL=sqlite:////data/valve-life.db \
    VALVE_LIFE_MIGRATIONS_DIR=/app/migrations

USER valvelife
# The compiled model and integrator (numba), compiled once here into an on-disk
# cache the service user owns: a started container loads it, never compiles.
ENV NUMBA_CACHE_DIR=/home/valvelife/.cache/numba
RUN python -c "from engine.compiled import warm_up; warm_up()"
VOLUME ["/data"]
EXPOSE 8000

# Readiness, not liveness: /health is 503 while the type tables load ("warming")
# and when the database file, its -wal or -shm was deleted or replaced, or the
# schema moved; the start period covers the tables' first computation.
HEALTHCHECK --interval=30s --timeout=5s --start-period=180s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=4).status == 200 else 1)"]

# Migrate, creating the database on the first start only: --create writes a marker
# (/data/valve-life.db.created) beside it, and refuses to start an empty database
# where that marker says one was (deleted: restore it) or beside a stray -wal/-shm.
CMD ["valve-life", "serve", "--host", "0.0.0.0", "--port", "8000", "--create"]
