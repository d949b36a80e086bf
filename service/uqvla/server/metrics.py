"""Prometheus metrics, one registry per service instance (no import-time singletons)."""

from __future__ import annotations

from prometheus_client import (
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    Info,
    generate_latest,
)

from uqvla.server.engine import BatchObserver

LATENCY_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30)
SCORE_BUCKETS = (1e-4, 1e-3, 1e-2, 0.03, 0.1, 0.3, 1, 3, 10, 30, 100, 1000)


class ServiceMetrics(BatchObserver):
    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        r = self.registry
        self.requests = Counter(
            "uqvla_requests_total",
            "Requests answered",
            ["transport", "endpoint", "code"],
            registry=r,
        )
        self.latency = Histogram(
            "uqvla_request_latency_seconds",
            "Request latency",
            ["transport", "endpoint", "code"],
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.queue_depth = Gauge("uqvla_queue_depth", "Observations waiting", registry=r)
        self.batch_size = Histogram(
            "uqvla_batch_size",
            "Observations per ensemble pass",
            buckets=(1, 2, 4, 8, 16, 32, 64, 128, 256),
            registry=r,
        )
        self.compute = Histogram(
            "uqvla_batch_compute_seconds", "Ensemble pass time", buckets=LATENCY_BUCKETS, registry=r
        )
        self.scores = Histogram(
            "uqvla_score",
            "Per-observation uncertainty scores",
            ["estimator"],
            buckets=SCORE_BUCKETS,
            registry=r,
        )
        self.alarms = Counter(
            "uqvla_alarms_total", "Failure alarms raised", ["task_id"], registry=r
        )
        self.version = Info("uqvla_ensemble", "Serving ensemble version", registry=r)
        self.reloads = Counter("uqvla_reloads_total", "Reload attempts", ["outcome"], registry=r)

    def observe_request(self, transport: str, endpoint: str, code: str, seconds: float) -> None:
        self.requests.labels(transport, endpoint, code).inc()
        self.latency.labels(transport, endpoint, code).observe(seconds)

    def on_batch(self, size: int, compute_s: float, queue_depth: int) -> None:
        self.batch_size.observe(size)
        self.compute.observe(compute_s)
        self.queue_depth.set(queue_depth)

    def on_queue_depth(self, depth: int) -> None:
        self.queue_depth.set(depth)

    def observe_scores(self, rows: list[dict[str, float]]) -> None:
        for row in rows:
            for est, val in row.items():
                self.scores.labels(est).observe(val)

    def render(self) -> bytes:
        return generate_latest(self.registry)
