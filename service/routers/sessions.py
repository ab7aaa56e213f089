"""Sessions: an episode's observations, decided in order, recorded in a trace."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Header, Query, Response, status
from fastapi.responses import JSONResponse

from knowledge.types import Decision
from service.deps import DeciderDep, SettingsDep, StoreDep, TaskModelsDep
from service.episode import (
    RetryState,
    after_answer,
    apply_retry_budget,
    fixed_order,
    next_retry_state,
    with_session_order,
)
from service.observations import TaskModels
from service.problems import ProblemError, invalid_request, problem_responses
from service.rdf import TURTLE_MEDIA_TYPE, trace_to_turtle
from service.schemas import (
    ObservationJSON,
    SessionDecisionOut,
    SessionIn,
    SessionOut,
    TraceItem,
    TracePage,
)
from service.store import SessionRecord, Store

router = APIRouter(prefix="/sessions", tags=["sessions"])

IdempotencyKey = Annotated[
    str | None,
    Header(
        max_length=128,
        description="a retried request with the same key is answered from the trace, "
        "not decided again",
    ),
]


def _session_or_404(store: Store, session_id: str) -> SessionRecord:
    session = store.get_session(session_id)
    if session is None:
        raise ProblemError(404, f"no session {session_id}")
    return session


def _session_out(
    store: Store, session: SessionRecord, budget: int, models: TaskModels
) -> SessionOut:
    last = session.last_decision
    task = models.tasks.get(session.task)  # None: stored, but no longer installed
    final = task.vocabulary.final_action if task is not None else None
    state = "new" if last is None else "ended" if last["action"] == final else "active"
    retry = RetryState.from_json(session.retry)
    return SessionOut(
        id=session.id,
        backend=session.backend,
        task=session.task,
        status=state,
        sequence=session.sequence,
        order=session.ring_order,
        current_action=last,
        counts={
            "observations": session.observation_count,
            "by_action": store.action_counts(session.id),
        },
        retry={
            "action": retry.action,
            "arguments": dict(retry.arguments),
            "failures": retry.failures,
            "budget": budget,
        },
        created_at=session.created_at,
        updated_at=session.updated_at,
    )


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    summary="Start a session",
    responses={
        201: {
            "headers": {
                "Location": {"description": "the session's URL", "schema": {"type": "string"}}
            }
        },
        **problem_responses(400, 404, 413, 422, 503),
    },
)
def create_session(
    body: SessionIn,
    response: Response,
    store: StoreDep,
    decider: DeciderDep,
    settings: SettingsDep,
    models: TaskModelsDep,
) -> SessionOut:
    """A session decides one task's observations with one backend; `sequence` fixes the
    order from the start."""
    decider.require(body.backend)
    task = models.task(body.task)
    if body.sequence is not None and task.vocabulary.sequence is None:
        raise invalid_request(
            [{"field": "sequence", "message": f"task {body.task} has no sequence"}]
        )
    session = store.create_session(
        str(body.backend), body.task, body.sequence, RetryState().to_json()
    )
    response.headers["Location"] = f"/v1/sessions/{session.id}"
    return _session_out(store, session, settings.retry_budget, models)


@router.get("/{session_id}", summary="A session's state", responses=problem_responses(404))
def get_session(
    session_id: str, store: StoreDep, settings: SettingsDep, models: TaskModelsDep
) -> SessionOut:
    """Backend, status, the latest decision, the fixed order and counts."""
    return _session_out(store, _session_or_404(store, session_id), settings.retry_budget, models)


@router.delete(
    "/{session_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    summary="Delete a session and its trace",
    responses=problem_responses(404),
)
def delete_session(session_id: str, store: StoreDep) -> Response:
    with store.session_lock(session_id):
        if not store.delete_session(session_id):
            raise ProblemError(404, f"no session {session_id}")
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.post(
    "/{session_id}/observations",
    summary="Decide on the session's next observation",
    response_model=SessionDecisionOut,
    responses=problem_responses(400, 404, 413, 422, 503),
)
def post_observation(
    session_id: str,
    body: ObservationJSON,
    store: StoreDep,
    decider: DeciderDep,
    settings: SettingsDep,
    models: TaskModelsDep,
    idempotency_key: IdempotencyKey = None,
) -> JSONResponse:
    """The decision, recorded with the observation in the session's trace.

    Observations without a `sequence` get the session's fixed ring order. After
    `SURGKB_RETRY_BUDGET` (3) consecutive failures of one action on one ring the
    decision is `hold` until an observation shows progress. A rejected
    observation changes nothing stored.
    """
    with store.session_lock(session_id):
        session = _session_or_404(store, session_id)
        observation = models.to_domain(session.task, body)
        if idempotency_key is not None:
            earlier = store.find_by_key(session_id, idempotency_key)
            if earlier is not None:
                return JSONResponse({**earlier.decision, "position": earlier.position})
        prepared = with_session_order(observation, session.ring_order)
        decision: Decision = decider.decide(session.backend, prepared)
        retry = next_retry_state(RetryState.from_json(session.retry), prepared)
        decision = apply_retry_budget(decision, retry, settings.retry_budget)
        retry = after_answer(retry, decision)
        position = store.record(
            session,
            prepared.to_json(),
            decision.to_json(),
            fixed_order(session.ring_order, decision),
            retry.to_json(),
            key=idempotency_key,
        )
    # The decision's JSON has the documented shape; see routers/decisions.py.
    return JSONResponse({**decision.to_json(), "position": position})


@router.get(
    "/{session_id}/trace",
    summary="The session's observations and decisions, in order",
    responses={
        200: {
            "content": {
                TURTLE_MEDIA_TYPE: {
                    "schema": {"type": "string"},
                    "example": "@prefix pr: <...> .\n<urn:surgkb:session:...> a pr:Episode .",
                }
            },
            "description": "A page of the trace (JSON), or the whole episode as RDF "
            "(`format=turtle`).",
        },
        **problem_responses(404, 422),
    },
)
def get_trace(
    session_id: str,
    store: StoreDep,
    models: TaskModelsDep,
    offset: Annotated[int, Query(ge=0, le=2**31)] = 0,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    format: Annotated[
        Literal["json", "turtle"], Query(description="`turtle`: the whole episode as RDF")
    ] = "json",
) -> TracePage:
    session = _session_or_404(store, session_id)
    if format == "turtle":
        entries = store.trace(session_id)
        task = models.task(session.task)
        return Response(trace_to_turtle(task, session, entries), media_type=TURTLE_MEDIA_TYPE)
    entries = store.trace(session_id, offset, limit)
    total = session.observation_count
    following = offset + len(entries)
    return TracePage(
        items=[
            TraceItem(
                position=e.position,
                observation=e.observation,
                decision=e.decision,
                rule=e.rule,
                elapsed_ms=e.elapsed_ms,
                recorded_at=e.recorded_at,
            )
            for e in entries
        ],
        offset=offset,
        limit=limit,
        total=total,
        next=(
            f"/v1/sessions/{session_id}/trace?offset={following}&limit={limit}"
            if following < total
            else None
        ),
    )
