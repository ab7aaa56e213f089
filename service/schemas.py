"""Request and response models of the HTTP API (pydantic, documented in OpenAPI).

They mirror ``knowledge.types`` field for field and convert to those plain values
at the route boundary (``ObservationIn.to_domain``). The request is validated once,
by pydantic; the conversion builds the domain values directly, and a test checks
that it agrees with the knowledge layer's own parser (``Observation.from_json``).
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    StrictBool,
    WithJsonSchema,
    field_validator,
)

from knowledge.backends import BACKENDS
from knowledge.types import (
    EXECUTED_ACTIONS,
    IDENTIFIER,
    MAX_COORDINATE,
    MAX_RINGS,
    RING_ACTIONS,
    LastAction,
    Observation,
    Peg,
    Ring,
    Robot,
)

BackendName = enum.StrEnum("BackendName", {name: name for name in BACKENDS})
BackendName.__doc__ = "A reasoning backend (the served ones are listed by GET /v1/backends)."

Identifier = Annotated[
    str,
    Strict(),
    Field(pattern=IDENTIFIER.pattern, examples=["red"], description="a color identifier"),
]
Coordinate = Annotated[
    float, Strict(), Field(ge=-MAX_COORDINATE, le=MAX_COORDINATE, allow_inf_nan=False)
]


def _triple_schema(item: dict) -> WithJsonSchema:
    # An array of three numbers; plain `items`, which every OpenAPI tool reads
    # (schemathesis rejects pydantic's `prefixItems` inside `anyOf`).
    return WithJsonSchema(
        {
            "type": "array",
            "items": {"type": "number", **item},
            "minItems": 3,
            "maxItems": 3,
            "description": "metres in the robot base frame",
            "examples": [[0.45, -0.1, 0.02]],
        }
    )


Vector3 = Annotated[
    tuple[Coordinate, Coordinate, Coordinate],
    _triple_schema({"minimum": -MAX_COORDINATE, "maximum": MAX_COORDINATE}),
]
Vector3Out = Annotated[tuple[float, float, float], _triple_schema({})]
Colors = Annotated[list[Identifier], Field(max_length=MAX_RINGS)]

_FORBID = ConfigDict(extra="forbid")
_PLAIN_ACTIONS = tuple(name for name in EXECUTED_ACTIONS if name not in RING_ACTIONS)


class RobotIn(BaseModel):
    model_config = _FORBID
    ee_at_start: StrictBool = Field(description="end-effector at its start pose")
    gripper: Literal["open", "closed"]


class RingIn(BaseModel):
    model_config = _FORBID
    color: Identifier
    position: Vector3
    grasp_point: Vector3 | None = Field(None, description="where to grasp; default `position`")
    on_peg: StrictBool


class PegIn(BaseModel):
    model_config = _FORBID
    color: Identifier
    position: Vector3
    height: (
        Annotated[float, Strict(), Field(gt=0, le=MAX_COORDINATE, allow_inf_nan=False)] | None
    ) = Field(None, description="peg height in metres, for the release pose")


class RingActionIn(BaseModel):
    """A last action that concerns one ring."""

    model_config = _FORBID
    name: Literal[RING_ACTIONS]  # type: ignore[valid-type]
    ring: Identifier
    status: Literal["running", "done", "failed"]


class PlainActionIn(BaseModel):
    """A last action that concerns no ring."""

    model_config = _FORBID
    name: Literal[_PLAIN_ACTIONS]  # type: ignore[valid-type]
    ring: None = None
    status: Literal["running", "done", "failed"]


LastActionIn = Annotated[RingActionIn | PlainActionIn, Field(discriminator="name")]


class ObservationIn(BaseModel):
    """One snapshot of the task (DESIGN.md, "Observation (request) — v1")."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "robot": {"ee_at_start": True, "gripper": "open"},
                    "rings": [
                        {
                            "color": "red",
                            "position": [0.45, -0.10, 0.02],
                            "grasp_point": [0.40, -0.10, 0.02],
                            "on_peg": False,
                        }
                    ],
                    "pegs": [{"color": "red", "position": [0.55, 0.15, 0.0], "height": 0.10}],
                    "sequence": None,
                    "tracking": None,
                    "last_action": None,
                }
            ]
        },
    )
    robot: RobotIn
    rings: Annotated[list[RingIn], Field(max_length=MAX_RINGS)]
    pegs: Annotated[list[PegIn], Field(max_length=MAX_RINGS)]
    sequence: Colors | None = Field(None, description="ring order to follow; default: nearest")
    tracking: StrictBool | None = Field(None, description="carried ring seen in the gripper")
    last_action: LastActionIn | None = None

    def to_domain(self) -> Observation:
        """The ``knowledge.types.Observation`` of this (already validated) request."""
        last = self.last_action
        return Observation(
            robot=Robot(ee_at_start=self.robot.ee_at_start, gripper=self.robot.gripper),
            rings=tuple(
                Ring(
                    color=r.color,
                    position=r.position,
                    grasp_point=r.position if r.grasp_point is None else r.grasp_point,
                    on_peg=r.on_peg,
                )
                for r in self.rings
            ),
            pegs=tuple(Peg(color=p.color, position=p.position, height=p.height) for p in self.pegs),
            sequence=None if self.sequence is None else tuple(self.sequence),
            tracking=self.tracking,
            last_action=None
            if last is None
            else LastAction(name=last.name, ring=last.ring, status=last.status),
        )


def public_location(location: Sequence[str | int]) -> list[str | int]:
    """Drop the union tags pydantic inserts after ``last_action`` in error locations."""
    cleaned: list[str | int] = []
    for part in location:
        if cleaned and cleaned[-1] == "last_action" and part in EXECUTED_ACTIONS:
            continue
        cleaned.append(part)
    return cleaned


class DecisionOut(BaseModel):
    """The next action and why (DESIGN.md, "Decision (response) — v1")."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "action": "carry_and_leave",
                    "ring": "red",
                    "peg": "red",
                    "target": [0.55, 0.15, 0.12],
                    "obstacle_radius": 0.08,
                    "rule": "R3",
                    "because": ["last action move_and_grasp(red) is done", "gripper is closed"],
                    "backend": "asp",
                    "elapsed_ms": 0.4,
                    "order": ["red", "blue", "green"],
                }
            ]
        }
    )
    action: Literal["move_to_start", "move_and_grasp", "carry_and_leave", "drop", "end", "hold"]
    ring: str | None
    peg: str | None
    target: Vector3Out | None
    obstacle_radius: float | None
    rule: str | None
    because: list[str]
    backend: str
    elapsed_ms: float
    order: list[str] | None = Field(description="ring order the decision used, if any")


class DecideIn(BaseModel):
    model_config = _FORBID
    backend: BackendName  # type: ignore[valid-type]
    observation: ObservationIn


class CompareIn(BaseModel):
    model_config = _FORBID
    observation: ObservationIn


class CompareOut(BaseModel):
    decisions: dict[str, DecisionOut] = Field(description="one decision per served backend")
    agree: bool = Field(description="all decisions make the same choice (action, ring, ...)")
    elapsed_ms: dict[str, float] = Field(description="each backend's reasoning time")


class SessionIn(BaseModel):
    model_config = _FORBID
    backend: BackendName  # type: ignore[valid-type]
    sequence: Colors | None = Field(
        None,
        description="ring order for the whole session; default: fixed by the first decision",
        json_schema_extra={"uniqueItems": True},
    )

    @field_validator("sequence")
    @classmethod
    def _distinct(cls, value: list[str] | None) -> list[str] | None:
        if value is not None and len(set(value)) != len(value):
            raise ValueError("sequence must not repeat a color")
        return value


class SessionDecisionOut(DecisionOut):
    position: int = Field(ge=0, description="index of this decision in the session's trace")


class SessionCounts(BaseModel):
    observations: int = Field(ge=0)
    by_action: dict[str, int] = Field(description="decisions per action")


class RetryOut(BaseModel):
    action: str | None = Field(description="action whose failures are being counted")
    ring: str | None
    failures: int = Field(ge=0, description="consecutive failed outcomes")
    budget: int = Field(ge=1, description="failures after which the session holds")


class SessionOut(BaseModel):
    id: str
    backend: str
    status: Literal["new", "active", "ended"] = Field(
        description="new: no observation yet; ended: the last decision was `end`"
    )
    sequence: list[str] | None = Field(description="the order the session was created with")
    order: list[str] | None = Field(description="the ring order fixed for the session")
    current_action: DecisionOut | None = Field(description="the latest decision")
    counts: SessionCounts
    retry: RetryOut
    created_at: str
    updated_at: str


class TraceItem(BaseModel):
    position: int = Field(ge=0)
    observation: ObservationIn = Field(description="as the reasoner saw it (order injected)")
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
