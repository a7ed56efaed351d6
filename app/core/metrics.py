"""Prometheus metrics (``GET /metrics``, the text exposition format).

With prometheus-client, on a registry of each application's own:

- ``valve_life_requests_total{method, route, status}`` and
  ``valve_life_request_duration_seconds{method, route}`` (a histogram), by the
  route *template* (``/valves/{valve_id}``, never the id: bounded label values;
  ``unmatched`` for a path no route serves);
- ``valve_life_requests_in_progress`` (requests being answered now);
- ``valve_life_database_errors_total{kind}`` (every error the database driver
  raised, by :func:`app.core.storage.classify`'s kind, ``other`` when it is not a
  storage fault);
- ``valve_life_cache_entries{cache}`` and ``valve_life_cache_bytes{cache}``,
  ``valve_life_background_jobs{kind}`` (type tables and aircraft-duty tables
  being computed), read when scraped.

Several worker processes (``valve-life serve --workers N``) share one
``PROMETHEUS_MULTIPROC_DIR`` (``serve`` makes and empties it), and a scrape of
any worker answers for all of them (prometheus-client's multi-process mode: the
counters and histograms summed, the in-progress gauge summed over live
processes; the scraped gauges are the answering worker's, labelled by ``pid``).
A worker that exits has its files marked dead by the supervisor
(:mod:`app.core.worker_supervisor`), so the in-progress gauge stops counting it.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from typing import ClassVar

from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    generate_latest,
)
from prometheus_client.core import GaugeMetricFamily
from prometheus_client.registry import Collector
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.core.storage import classify

MULTIPROC_ENV = "PROMETHEUS_MULTIPROC_DIR"
METRICS_PATH = "/metrics"
BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0)
"""Latency buckets: from a memoised read to a new type's first picture. [s]"""


def multiprocess() -> bool:
    """Whether the metrics are shared by several worker processes."""
    return bool(os.environ.get(MULTIPROC_ENV))


class Metrics:
    """The service's metrics, on a registry of their own.

    Parameters
    ----------
    gauges : callable
        Returns ``{(name, label value): value}`` for the scraped gauges
        (``("cache_entries", "answers")``, ``("background_jobs", "type_tables")``).
    """

    def __init__(self, gauges: Callable[[], dict[tuple[str, str], float]]) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        mp = multiprocess()
        self.requests = Counter(
            "valve_life_requests",
            "Requests answered, by method, route template and status.",
            ["method", "route", "status"],
            registry=None if mp else self.registry,
        )
        self.latency = Histogram(
            "valve_life_request_duration_seconds",
            "Time to answer a request, by method and route template. [s]",
            ["method", "route"],
            buckets=BUCKETS,
            registry=None if mp else self.registry,
        )
        self.in_progress = Gauge(
            "valve_life_requests_in_progress",
            "Requests being answered now.",
            registry=None if mp else self.registry,
            multiprocess_mode="livesum",
        )
        self.database_errors = Counter(
            "valve_life_database_errors",
            "Errors the database driver raised, by kind.",
            ["kind"],
            registry=None if mp else self.registry,
        )
        if mp:
            from prometheus_client import multiprocess as prometheus_mp

            prometheus_mp.MultiProcessCollector(self.registry)
        self.registry.register(_Scraped(gauges))

    def exposition(self) -> bytes:
        """The text exposition of every metric."""
        return generate_latest(self.registry)

    def database_error(self, exc: BaseException) -> None:
        """Count one database error by its kind."""
        kind = classify(exc) or "other"
        self.database_errors.labels(kind=kind).inc()


class _Scraped(Collector):
    """The gauges read when scraped (this process's caches and jobs)."""

    HELP: ClassVar[dict[str, str]] = {
        "cache_entries": "Entries in an answer cache of this process.",
        "cache_bytes": "Approximate memory an answer cache holds. [bytes]",
        "background_jobs": "Background computations running in this process.",
    }
    LABEL: ClassVar[dict[str, str]] = {
        "cache_entries": "cache",
        "cache_bytes": "cache",
        "background_jobs": "kind",
    }

    def __init__(self, gauges: Callable[[], dict[tuple[str, str], float]]) -> None:
        self._gauges = gauges

    def collect(self) -> Iterator[GaugeMetricFamily]:
        values = self._gauges()
        pid = str(os.getpid())
        for name, help_text in self.HELP.items():
            family = GaugeMetricFamily(
                f"valve_life_{name}", help_text, labels=[self.LABEL[name], "pid"]
            )
            for (metric, label), value in sorted(values.items()):
                if metric == name:
                    family.add_metric([label, pid], value)
            yield family


def route_template(scope: Scope) -> str:
    """The template of the route that answered (``unmatched`` for none)."""
    route = scope.get("route")
    path = getattr(route, "path", None)
    return str(path) if path else "unmatched"


class MetricsMiddleware:
    """Counts and times every request, and answers ``GET /metrics``.

    Parameters
    ----------
    app : ASGI application
        The wrapped application.
    metrics : Metrics
        Where to count.
    """

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        if scope["path"] == METRICS_PATH and scope["method"] == "GET":
            await self._expose(send)
            return
        status = 500
        started = time.perf_counter()

        async def counted(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
            await send(message)

        self.metrics.in_progress.inc()
        try:
            await self.app(scope, receive, counted)
        finally:
            self.metrics.in_progress.dec()
            route = route_template(scope)
            method = scope["method"]
            self.metrics.requests.labels(method, route, str(status)).inc()
            self.metrics.latency.labels(method, route).observe(
                time.perf_counter() - started
            )

    async def _expose(self, send: Send) -> None:
        body = self.metrics.exposition()
        await send(
            {
                "type": "http.response.start",
                "status": 200,
                "headers": [
                    (b"content-type", CONTENT_TYPE_LATEST.encode()),
                    (b"content-length", str(len(body)).encode()),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})
