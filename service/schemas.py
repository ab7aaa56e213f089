"""Request and response models of the HTTP API (pydantic, documented in OpenAPI).

An observation's model is its task's, made from the task's vocabulary
(``service.observations``): the requests below carry it as JSON, which the routes
validate with the model of the task the request names (or its session has) and
convert to the knowledge layer's values; the app's OpenAPI document shows each
installed task's schema there.
"""

from __future__ import annotations

import enum
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    WithJsonSchema,
    field_validator,
)

from knowledge.backends import BACKENDS
from knowledge.types import DEFAULT_TASK
from knowledge.vocabulary import IDENTIFIER, MAX_ITEMS

BackendName = enum.StrEnum("BackendName", {name: name for name in BACKENDS})
BackendName.__doc__ = "A reasoning backend (the served ones are listed by GET /v1/backends)."

Identifier = Annotated[
    str,
    Strict(),
    Field(pattern=IDENTIFIER.pattern, description="an identifier"),
]
TaskName = Annotated[
    str,
    Strict(),
    Field(
        pattern=IDENTIFIER.pattern,
        description="an installed task (`GET /v1/tasks`)",
        examples=[DEFAULT_TASK],
    ),
]
Vector3Out = Annotated[
    tuple[float, float, float],
    WithJsonSchema(
        {
            "type": "array",
            "items": {"type": "number"},
            "minItems": 3,
            "maxItems": 3,
            "description": "metres in the robot base frame",
        }
    ),
]
Identifiers = Annotated[list[Identifier], Field(max_length=MAX_ITEMS)]
#: The schema of an observation of any installed task; the app's OpenAPI document
#: replaces it by the installed tasks' own (``service.observations``).
ObservationJSON = Annotated[
    dict[str, Any], Field(description="an observation of the task (`GET /v1/tasks/{task}`)")
]

_FORBID = ConfigDict(extra="forbid")


class DecisionOut(BaseModel):
    """The next action and why (DESIGN.md, "Decision (response) - v1"); the action's
    parameters are the task's (`GET /v1/tasks/{task}`)."""

    model_config = ConfigDict(
        extra="allow",
        json_schema_extra={
            "additionalProperties": {"anyOf": [{"type": "string"}, {"type": "null"}]},
        },
    )
    action: Identifier = Field(description="one of the task's actions, or `hold`")
    target: Vector3Out | None
    obstacle_radius: float | None
    rule: str | None
    because: list[str]
    backend: str
    elapsed_ms: float
    order: list[str] | None = Field(description="the order the decision fixed, if any")


class DecideIn(BaseModel):
    model_config = _FORBID
    backend: BackendName  # type: ignore[valid-type]
    task: TaskName = DEFAULT_TASK
    observation: ObservationJSON


class CompareIn(BaseModel):
    model_config = _FORBID
    task: TaskName = DEFAULT_TASK
    observation: ObservationJSON


class CompareOut(BaseModel):
    decisions: dict[str, DecisionOut] = Field(description="one decision per served backend")
    agree: bool = Field(description="all decisions make the same choice (action and parameters)")
    elapsed_ms: dict[str, float] = Field(description="each backend's reasoning time")


class SessionIn(BaseModel):
    model_config = _FORBID
    backend: BackendName  # type: ignore[valid-type]
    task: TaskName = Field(DEFAULT_TASK, description="the session's task, for all its observations")
    sequence: Identifiers | None = Field(
        None,
        description="the task's order for the whole session; default: fixed by the first decision",
        json_schema_extra={"uniqueItems": True},
    )

    @field_validator("sequence")
    @classmethod
    def _distinct(cls, value: list[str] | None) -> list[str] | None:
        if value is not None and len(set(value)) != len(value):
            raise ValueError("sequence must not repeat an identifier")
        return value


class SessionDecisionOut(DecisionOut):
    position: int = Field(ge=0, description="index of this decision in the session's trace")


class SessionCounts(BaseModel):
    observations: int = Field(ge=0)
    by_action: dict[str, int] = Field(description="decisions per action")


class RetryOut(BaseModel):
    action: str | None = Field(description="action whose failures are being counted")
    arguments: dict[str, str] = Field(description="its parameters, as the task names them")
    failures: int = Field(ge=0, description="consecutive failed outcomes")
    budget: int = Field(ge=1, description="failures after which the session holds")


class SessionOut(BaseModel):
    id: str
    backend: str
    task: str
    status: Literal["new", "active", "ended"] = Field(
        description="new: no observation yet; ended: the last decision was the task's final action"
    )
    sequence: list[str] | None = Field(description="the order the session was created with")
    order: list[str] | None = Field(description="the task's order fixed for the session")
    current_action: DecisionOut | None = Field(description="the latest decision")
    counts: SessionCounts
    retry: RetryOut
    created_at: str
    updated_at: str


class TraceItem(BaseModel):
    position: int = Field(ge=0)
    observation: ObservationJSON = Field(description="as the reasoner saw it (order injected)")
    decision: DecisionOut
    rule: str | None
    elapsed_ms: float
    recorded_at: str


class TracePage(BaseModel):
    items: list[TraceItem]
    offset: int = Field(ge=0)
    limit: int = Field(ge=1)
    total: int = Field(ge=0)
    next: str | None = Field(description="path of the next page, null on the last")


class BackendInfo(BaseModel):
    model_config = ConfigDict(extra="allow")
    name: str
    available: bool
    mode: str | None = None
    version: str | None = None
    detail: str | None = Field(None, description="why the backend is unavailable")


class Health(BaseModel):
    status: Literal["ok"]


class Readiness(BaseModel):
    status: Literal["ready"]
    backends: dict[str, str] = Field(description="backend -> `ready`")


class TaskSummary(BaseModel):
    name: str
    version: str
    title: str
    description: str
    rules: int = Field(ge=1, description="rules of its rule source")
    actions: list[str] = Field(description="its actions, `hold` last")


class TaskOut(TaskSummary):
    observation_schema: dict = Field(description="JSON Schema of its observations")
    parameters: dict[str, str] = Field(
        description="the Decision's parameters: name -> the list they name"
    )
    rules_text: str = Field(description="its rule source (rules.kb), as written")
