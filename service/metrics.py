"""Prometheus metrics of one app instance (its own registry, so apps never collide)."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Histogram, generate_latest
from prometheus_client.exposition import CONTENT_TYPE_LATEST

# Decisions take from tens of microseconds (clingo) to seconds (a cold JVM).
_DECISION_BUCKETS = (0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.25, 0.5, 1, 2, 5)
_REQUEST_BUCKETS = (0.001, 0.002, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5)

CONTENT_TYPE = CONTENT_TYPE_LATEST


class Metrics:
    """The service's counters and histograms.

    - ``surgkb_decision_seconds{backend}``: wall time of decisions, deadline included.
    - ``surgkb_decision_timeouts_total{backend}``: decisions past the deadline.
    - ``surgkb_http_requests_total{method, route, status}``: answered requests.
    - ``surgkb_http_request_seconds{method, route}``: request latency.
    """

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        self.decision_seconds = Histogram(
            "surgkb_decision_seconds",
            "Wall time of one decision by backend",
            ["backend"],
            buckets=_DECISION_BUCKETS,
            registry=self.registry,
        )
        self.decision_timeouts = Counter(
            "surgkb_decision_timeouts",
            "Decisions that missed the deadline, by backend",
            ["backend"],
            registry=self.registry,
        )
        self.requests = Counter(
            "surgkb_http_requests",
            "HTTP requests answered, by method, route template and status",
            ["method", "route", "status"],
            registry=self.registry,
        )
        self.request_seconds = Histogram(
            "surgkb_http_request_seconds",
            "HTTP request latency by method and route template",
            ["method", "route"],
            buckets=_REQUEST_BUCKETS,
            registry=self.registry,
        )
        self._request_children: dict[tuple[str, str, int], tuple[Counter, Histogram]] = {}

    def observe_request(self, method: str, route: str, status: int, seconds: float) -> None:
        """Count one answered request."""
        key = (method, route, status)
        children = self._request_children.get(key)
        if children is None:  # ``labels()`` takes a lock and builds the key each call
            children = (
                self.requests.labels(method, route, str(status)),
                self.request_seconds.labels(method, route),
            )
            self._request_children[key] = children
        children[0].inc()
        children[1].observe(seconds)

    def render(self) -> bytes:
        """The Prometheus text exposition of every metric."""
        return generate_latest(self.registry)
