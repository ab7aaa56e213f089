"""Stateless decisions: ``POST /v1/decide`` and ``POST /v1/compare``."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from service.deps import DeciderDep, TaskModelsDep
from service.problems import problem_responses
from service.schemas import CompareIn, CompareOut, DecideIn, DecisionOut

router = APIRouter(tags=["decisions"])

_ERRORS = problem_responses(400, 404, 413, 422, 503)


# These routes are `async def`: they await a threaded backend's decision thread,
# so a slow decision holds no thread of the server, and run an inline backend's
# decision on the loop itself (`service.reasoning`). They answer with the decision's
# JSON directly: it has the documented shape already (`response_model` documents
# it; schemathesis checks the answers against it), and building a pydantic model
# of it for FastAPI to validate and serialize again took more time than the
# route's own work.
@router.post(
    "/decide",
    summary="The next action for one observation",
    response_model=DecisionOut,
    responses=_ERRORS,
)
async def decide(body: DecideIn, decider: DeciderDep, models: TaskModelsDep) -> JSONResponse:
    """Ask one backend about an observation of `task` (default peg_and_ring); nothing is stored."""
    observation = models.to_domain(body.task, body.observation, ("observation",))
    decision = await decider.decide_async(body.backend, observation)
    return JSONResponse(decision.to_json())


@router.post(
    "/compare",
    summary="Every served backend's decision on one observation",
    response_model=CompareOut,
    responses=_ERRORS,
)
async def compare(body: CompareIn, decider: DeciderDep, models: TaskModelsDep) -> JSONResponse:
    """The backends decide in parallel; `agree` says whether they chose the same."""
    observation = models.to_domain(body.task, body.observation, ("observation",))
    decisions = await decider.decide_all(observation)
    first = next(iter(decisions.values()))
    return JSONResponse(
        {
            "decisions": {name: d.to_json() for name, d in decisions.items()},
            "agree": all(first.same_choice(d) for d in decisions.values()),
            "elapsed_ms": {name: d.elapsed_ms for name, d in decisions.items()},
        }
    )
