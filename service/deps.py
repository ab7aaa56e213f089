"""The app's shared resources as FastAPI dependencies (``Annotated`` aliases).

The dependencies are ``async def`` because they never block: FastAPI would run
a plain ``def`` dependency on its thread pool, one thread hop per dependency.
"""

from __future__ import annotations

import hmac
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from knowledge.types import Decision, DecisionTimeout, Observation
from service.metrics import Metrics
from service.observations import TaskModels
from service.problems import ProblemError, invalid_request
from service.reasoning import NotServed, Reasoners
from service.settings import Settings
from service.store import Store


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_store(request: Request) -> Store:
    return request.app.state.store


async def get_reasoners(request: Request) -> Reasoners:
    return request.app.state.reasoners


async def get_metrics(request: Request) -> Metrics:
    return request.app.state.metrics


async def get_task_models(request: Request) -> TaskModels:
    return request.app.state.task_models


SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[Store, Depends(get_store)]
ReasonersDep = Annotated[Reasoners, Depends(get_reasoners)]
MetricsDep = Annotated[Metrics, Depends(get_metrics)]
TaskModelsDep = Annotated[TaskModels, Depends(get_task_models)]


class Decider:
    """Decisions of the served backends, timed into the app's metrics.

    A backend this instance does not serve is the client's mistake: a 422
    naming the ``backend`` field.
    """

    def __init__(self, reasoners: Reasoners, metrics: Metrics) -> None:
        self.reasoners = reasoners
        self.metrics = metrics

    def require(self, backend: str) -> None:
        """Check that ``backend`` is served (422) and available (503)."""
        with self._measured(backend, None):
            self.reasoners.get(str(backend))

    def decide(self, backend: str, observation: Observation) -> Decision:
        """Backend ``backend``'s decision on ``observation``, within the deadline (blocks)."""
        with self._measured(backend, time.perf_counter()):
            return self.reasoners.decide(str(backend), observation)

    async def decide_async(self, backend: str, observation: Observation) -> Decision:
        """``decide`` on the event loop."""
        with self._measured(backend, time.perf_counter()):
            return await self.reasoners.decide_async(str(backend), observation)

    async def decide_all(self, observation: Observation) -> dict[str, Decision]:
        """Every served backend's decision, in parallel, within one deadline."""
        with self._measured("", None):
            decisions = await self.reasoners.decide_all_async(observation)
        for name, decision in decisions.items():
            self.metrics.decision_seconds.labels(name).observe(decision.elapsed_ms / 1e3)
        return decisions

    @contextmanager
    def _measured(self, backend: str, started: float | None) -> Iterator[None]:
        """Time a decision into the metrics; a backend not served is a 422."""
        try:
            yield
        except NotServed as exc:
            raise invalid_request([{"field": "backend", "message": str(exc)}]) from None
        except DecisionTimeout as exc:
            late = getattr(exc, "backend", None) or str(backend)
            self.metrics.decision_timeouts.labels(late).inc()
            raise
        if started is not None:
            elapsed = time.perf_counter() - started
            self.metrics.decision_seconds.labels(str(backend)).observe(elapsed)


async def get_decider(request: Request) -> Decider:
    # Built once per app (``create_app``): one dependency to solve per request, not three.
    return request.app.state.decider


DeciderDep = Annotated[Decider, Depends(get_decider)]

_bearer = HTTPBearer(auto_error=False, description="the value of SURGKB_TOKEN")


async def require_token(
    settings: SettingsDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """401 unless the request carries ``Authorization: Bearer <SURGKB_TOKEN>``."""
    expected = settings.token.get_secret_value().encode() if settings.token else b""
    given = credentials.credentials.encode() if credentials is not None else b""
    if not expected or not hmac.compare_digest(given, expected):
        raise ProblemError(
            401,
            "this endpoint needs 'Authorization: Bearer <token>'"
            if credentials is None
            else "the bearer token is not valid",
            headers={"WWW-Authenticate": 'Bearer realm="surgkb"'},
        )
