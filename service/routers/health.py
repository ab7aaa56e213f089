"""Liveness, readiness and metrics (never behind the bearer token)."""

from __future__ import annotations

from fastapi import APIRouter, Response

from service.deps import MetricsDep, ReasonersDep
from service.metrics import CONTENT_TYPE
from service.problems import NOT_READY, ProblemError, problem_responses, retry_after
from service.schemas import Health, Readiness

router = APIRouter(tags=["operations"])


@router.get("/health", summary="The process is alive")
def health() -> Health:
    return Health(status="ok")


@router.get(
    "/ready",
    summary="Every served backend can decide",
    responses={
        503: {
            **problem_responses(503)[503],
            "description": "A backend cannot decide; `backends` names each one's reason.",
        }
    },
)
def ready(reasoners: ReasonersDep) -> Readiness:
    """Each served backend decides a probe observation within the deadline."""
    reasons = reasoners.readiness()
    failing = {name: reason for name, reason in reasons.items() if reason is not None}
    if failing:
        raise ProblemError(
            503,
            "; ".join(f"{name}: {reason}" for name, reason in failing.items()),
            type_=NOT_READY,
            title="Not ready",
            headers=retry_after(5),
            backends=failing,
        )
    return Readiness(status="ready", backends=dict.fromkeys(reasons, "ready"))


@router.get(
    "/metrics",
    summary="Prometheus metrics",
    response_class=Response,
    responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}}}},
)
def metrics(metrics: MetricsDep) -> Response:
    """Decision latency per backend, request counts by status, in the text format."""
    return Response(metrics.render(), media_type=CONTENT_TYPE)
