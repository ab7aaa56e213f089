"""Stateless decisions: ``POST /v1/decide`` and ``POST /v1/compare``."""

from __future__ import annotations

from fastapi import APIRouter

from service.deps import DeciderDep
from service.problems import problem_responses
from service.schemas import CompareIn, CompareOut, DecideIn, DecisionOut

router = APIRouter(tags=["decisions"])

_ERRORS = problem_responses(400, 413, 422, 503)


# These routes are `async def`: they await the backend's decision thread, so a
# slow decision holds no thread of the server.
@router.post("/decide", summary="The next action for one observation", responses=_ERRORS)
async def decide(body: DecideIn, decider: DeciderDep) -> DecisionOut:
    """Ask one backend; nothing is stored."""
    observation = body.observation.to_domain("observation")
    decision = await decider.decide_async(body.backend, observation)
    return DecisionOut(**decision.to_json())


@router.post(
    "/compare", summary="Every served backend's decision on one observation", responses=_ERRORS
)
async def compare(body: CompareIn, decider: DeciderDep) -> CompareOut:
    """The backends decide in parallel; `agree` says whether they chose the same."""
    observation = body.observation.to_domain("observation")
    decisions = await decider.decide_all(observation)
    first = next(iter(decisions.values()))
    return CompareOut(
        decisions={name: DecisionOut(**d.to_json()) for name, d in decisions.items()},
        agree=all(first.same_choice(d) for d in decisions.values()),
        elapsed_ms={name: d.elapsed_ms for name, d in decisions.items()},
    )
