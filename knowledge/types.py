"""Observation and Decision: the plain values that cross the knowledge layer's seam.

Frozen dataclasses with strict JSON parsing. ``Observation.from_json`` checks the
*schema* (types, identifiers, finite numbers, unknown keys) and reports every
problem at once as ``InvalidObservation.errors``; the cross-references between
facts (a ring without a peg of its color, an unknown color in ``sequence``...)
are the reasoners' job and surface as ``InconsistentObservation.conflicts``.

Positions are metres in the robot base frame. For ordering the rings, both
backends and the checker scale them to integer millimetres with
:func:`to_millimetres` (round half to even) and compare the squared xy distance
to the base, ties broken by color name.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

ACTIONS = ("move_to_start", "move_and_grasp", "carry_and_leave", "drop", "end", "hold")
STATUSES = ("running", "done", "failed")
GRIPPER_STATES = ("open", "closed")
IDENTIFIER = re.compile(r"^[a-z][a-z0-9_]{0,31}$")
MAX_RINGS = 64
#: Actions that a robot executes and an observation can report as ``last_action``.
EXECUTED_ACTIONS = ACTIONS[:-1]
#: Executed actions that concern one ring (``last_action.ring`` required); the others take none.
RING_ACTIONS = ("move_and_grasp", "carry_and_leave", "drop")
#: Largest accepted coordinate magnitude (metres); keeps squared millimetre distances in 32 bits.
MAX_COORDINATE = 10.0
#: Obstacle radius (metres) around the pegs for each gesture (DESIGN.md, R2 and R3).
GRASP_OBSTACLE_RADIUS = 0.03
CARRY_OBSTACLE_RADIUS = 0.08
#: Release pose above a peg: its top plus this clearance (metres).
RELEASE_CLEARANCE = 0.02
#: Peg height assumed when perception did not measure it (metres).
DEFAULT_PEG_HEIGHT = 0.10

Vector = tuple[float, float, float]


class InvalidObservation(ValueError):
    """The observation JSON does not match the schema.

    ``errors`` lists every problem as ``{"field": "rings[0].color", "message": "..."}``.
    """

    def __init__(self, errors: list[dict[str, str]]):
        self.errors = list(errors)
        summary = "; ".join(f"{e['field']}: {e['message']}" for e in self.errors)
        super().__init__(f"invalid observation: {summary}")


class InconsistentObservation(ValueError):
    """The observation's facts contradict each other; ``conflicts`` names them."""

    def __init__(self, conflicts: Sequence[str]):
        self.conflicts = tuple(conflicts)
        super().__init__("inconsistent observation: " + "; ".join(self.conflicts))


class BackendUnavailable(RuntimeError):
    """A reasoning backend cannot be built here; ``hint`` says how to fix it."""

    def __init__(self, message: str, hint: str = ""):
        self.hint = hint
        super().__init__(f"{message} ({hint})" if hint else message)


class DecisionTimeout(TimeoutError):
    """A decision did not end before its deadline; the backend stopped it and stays usable."""


def seconds_left(deadline: float | None) -> float | None:
    """Seconds until ``deadline``, a ``time.monotonic()`` instant; None when there is none.

    Raises
    ------
    DecisionTimeout
        once the deadline has passed: a backend checks before each step it cannot stop.
    """
    if deadline is None:
        return None
    left = deadline - time.monotonic()
    if left <= 0.0:
        raise DecisionTimeout("the decision's deadline passed")
    return left


def to_millimetres(point: Sequence[float]) -> tuple[int, ...]:
    """Scale metres to integer millimetres, rounding half to even.

    Parameters
    ----------
    point : sequence of float, shape (n,)

    Returns
    -------
    tuple of int, shape (n,)
    """
    return tuple(round(float(v) * 1000.0) for v in point)


@dataclass(frozen=True)
class Robot:
    ee_at_start: bool
    gripper: str


@dataclass(frozen=True)
class Ring:
    color: str
    position: Vector
    grasp_point: Vector
    on_peg: bool


@dataclass(frozen=True)
class Peg:
    color: str
    position: Vector
    height: float | None = None

    def release_point(self) -> Vector:
        """Where a carried ring is released: above the peg top by ``RELEASE_CLEARANCE``."""
        height = DEFAULT_PEG_HEIGHT if self.height is None else self.height
        x, y, z = self.position
        return (x, y, z + height + RELEASE_CLEARANCE)


@dataclass(frozen=True)
class LastAction:
    name: str
    ring: str | None
    status: str


class _Fields:
    """Collects schema errors while reading one JSON document."""

    def __init__(self) -> None:
        self.errors: list[dict[str, str]] = []

    def error(self, path: str, message: str) -> None:
        self.errors.append({"field": path, "message": message})

    def mapping(self, value: Any, path: str, required: set[str], optional: set[str]) -> bool:
        if not isinstance(value, Mapping):
            self.error(path, f"must be an object, got {_kind(value)}")
            return False
        for key in value:
            if key not in required and key not in optional:
                self.error(_join(path, str(key)), "unknown field")
        for key in sorted(required):
            if key not in value:
                self.error(_join(path, key), "is required")
        return True

    def boolean(self, value: Any, path: str) -> bool | None:
        if not isinstance(value, bool):
            self.error(path, f"must be a boolean, got {_kind(value)}")
            return None
        return value

    def identifier(self, value: Any, path: str) -> str | None:
        if not isinstance(value, str):
            self.error(path, f"must be a string, got {_kind(value)}")
            return None
        if not IDENTIFIER.fullmatch(value):
            self.error(path, f"must match {IDENTIFIER.pattern}, got {value!r}")
            return None
        return value

    def choice(self, value: Any, path: str, choices: Sequence[str]) -> str | None:
        if not isinstance(value, str) or value not in choices:
            self.error(path, f"must be one of {list(choices)}, got {value!r}")
            return None
        return value

    def number(self, value: Any, path: str, limit: float = MAX_COORDINATE) -> float | None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.error(path, f"must be a number, got {_kind(value)}")
            return None
        number = float(value)
        if not math.isfinite(number) or abs(number) > limit:
            self.error(path, f"must be finite with magnitude at most {limit}, got {value!r}")
            return None
        return number

    def vector(self, value: Any, path: str) -> Vector | None:
        if not isinstance(value, list | tuple) or len(value) != 3:
            self.error(path, "must be a list of 3 numbers")
            return None
        numbers = [self.number(v, f"{path}[{i}]") for i, v in enumerate(value)]
        if any(n is None for n in numbers):
            return None
        return (numbers[0], numbers[1], numbers[2])

    def array(self, value: Any, path: str, limit: int) -> list | None:
        if not isinstance(value, list | tuple):
            self.error(path, f"must be a list, got {_kind(value)}")
            return None
        if len(value) > limit:
            self.error(path, f"at most {limit} entries allowed, got {len(value)}")
            return None
        return list(value)


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    return {int: "number", float: "number", str: "string", list: "list", dict: "object"}.get(
        type(value), type(value).__name__
    )


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _parse_robot(f: _Fields, value: Any) -> Robot | None:
    if not f.mapping(value, "robot", {"ee_at_start", "gripper"}, set()):
        return None
    ee = (
        f.boolean(value.get("ee_at_start"), "robot.ee_at_start") if "ee_at_start" in value else None
    )
    gripper = (
        f.choice(value.get("gripper"), "robot.gripper", GRIPPER_STATES)
        if "gripper" in value
        else None
    )
    if ee is None or gripper is None:
        return None
    return Robot(ee_at_start=ee, gripper=gripper)


def _parse_ring(f: _Fields, value: Any, path: str) -> Ring | None:
    if not f.mapping(value, path, {"color", "position", "on_peg"}, {"grasp_point"}):
        return None
    color = f.identifier(value["color"], f"{path}.color") if "color" in value else None
    position = f.vector(value["position"], f"{path}.position") if "position" in value else None
    on_peg = f.boolean(value["on_peg"], f"{path}.on_peg") if "on_peg" in value else None
    grasp = position
    if value.get("grasp_point") is not None:
        grasp = f.vector(value["grasp_point"], f"{path}.grasp_point")
    if color is None or position is None or on_peg is None or grasp is None:
        return None
    return Ring(color=color, position=position, grasp_point=grasp, on_peg=on_peg)


def _parse_peg(f: _Fields, value: Any, path: str) -> Peg | None:
    if not f.mapping(value, path, {"color", "position"}, {"height"}):
        return None
    color = f.identifier(value["color"], f"{path}.color") if "color" in value else None
    position = f.vector(value["position"], f"{path}.position") if "position" in value else None
    height = None
    height_ok = True
    if value.get("height") is not None:
        height = f.number(value["height"], f"{path}.height")
        height_ok = height is not None
        if height is not None and height <= 0.0:
            f.error(f"{path}.height", f"must be positive, got {height!r}")
            height_ok = False
    if color is None or position is None or not height_ok:
        return None
    return Peg(color=color, position=position, height=height)


def _parse_last_action(f: _Fields, value: Any) -> LastAction | None:
    path = "last_action"
    if not f.mapping(value, path, {"name", "status"}, {"ring"}):
        return None
    name = (
        f.choice(value.get("name"), f"{path}.name", EXECUTED_ACTIONS) if "name" in value else None
    )
    status = (
        f.choice(value.get("status"), f"{path}.status", STATUSES) if "status" in value else None
    )
    ring = None
    ring_ok = True
    if value.get("ring") is not None:
        ring = f.identifier(value["ring"], f"{path}.ring")
        ring_ok = ring is not None
    if name in RING_ACTIONS and ring is None and ring_ok:
        f.error(f"{path}.ring", f"is required for {name}")
        ring_ok = False
    elif name is not None and name not in RING_ACTIONS and ring is not None:
        f.error(f"{path}.ring", f"must be null for {name}")
        ring_ok = False
    if name is None or status is None or not ring_ok:
        return None
    return LastAction(name=name, ring=ring, status=status)


def _items(f: _Fields, data: Mapping, key: str, parse) -> tuple | None:
    if key not in data:
        return None
    values = f.array(data[key], key, MAX_RINGS)
    if values is None:
        return None
    parsed = tuple(parse(f, v, f"{key}[{i}]") for i, v in enumerate(values))
    return None if any(p is None for p in parsed) else parsed


#: Instance attribute (not a dataclass field) of an Observation made by ``from_json``.
_PARSED = "_parsed_by_from_json"


@dataclass(frozen=True)
class Observation:
    """One snapshot of the task: robot, rings, pegs, and what ran last.

    ``sequence`` is the ring order to follow (None: the reasoner orders the rings,
    nearest to the base first); ``tracking`` says whether the carried ring is seen in
    the gripper (None when nothing is carried); ``last_action`` is None before anything ran.
    """

    robot: Robot
    rings: tuple[Ring, ...]
    pegs: tuple[Peg, ...]
    sequence: tuple[str, ...] | None = None
    tracking: bool | None = None
    last_action: LastAction | None = None

    @classmethod
    def from_json(cls, data: Mapping) -> Observation:
        """Parse the Observation JSON of DESIGN.md strictly.

        Raises
        ------
        InvalidObservation
            listing every schema problem, with dotted/indexed field paths.
        """
        f = _Fields()
        if not f.mapping(
            data, "", {"robot", "rings", "pegs"}, {"sequence", "tracking", "last_action"}
        ):
            raise InvalidObservation(f.errors)
        robot = _parse_robot(f, data["robot"]) if "robot" in data else None
        rings = _items(f, data, "rings", _parse_ring)
        pegs = _items(f, data, "pegs", _parse_peg)
        sequence = None
        if data.get("sequence") is not None:
            values = f.array(data["sequence"], "sequence", MAX_RINGS)
            if values is not None:
                colors = [f.identifier(v, f"sequence[{i}]") for i, v in enumerate(values)]
                sequence = tuple(colors) if all(c is not None for c in colors) else None
        tracking = None
        if data.get("tracking") is not None:
            tracking = f.boolean(data["tracking"], "tracking")
        last_action = None
        if data.get("last_action") is not None:
            last_action = _parse_last_action(f, data["last_action"])
        if f.errors:
            raise InvalidObservation(f.errors)
        observation = cls(
            robot=robot,
            rings=rings,
            pegs=pegs,
            sequence=sequence,
            tracking=tracking,
            last_action=last_action,
        )
        # not a field: copies made with ``replace`` are checked again
        object.__setattr__(observation, _PARSED, True)
        return observation

    def to_json(self) -> dict:
        """The Observation JSON; ``Observation.from_json(o.to_json()) == o``."""
        return {
            "robot": {"ee_at_start": self.robot.ee_at_start, "gripper": self.robot.gripper},
            "rings": [
                {
                    "color": r.color,
                    "position": list(r.position),
                    "grasp_point": list(r.grasp_point),
                    "on_peg": r.on_peg,
                }
                for r in self.rings
            ],
            "pegs": [
                {"color": p.color, "position": list(p.position), "height": p.height}
                for p in self.pegs
            ],
            "sequence": None if self.sequence is None else list(self.sequence),
            "tracking": self.tracking,
            "last_action": None
            if self.last_action is None
            else {
                "name": self.last_action.name,
                "ring": self.last_action.ring,
                "status": self.last_action.status,
            },
        }

    def validated(self) -> Observation:
        """This observation if it passes ``from_json``'s checks (for values built in code).

        One that ``from_json`` made has passed them (its values cannot change since).

        Raises
        ------
        InvalidObservation
            e.g. for a color that is not an identifier.
        """
        if self.__dict__.get(_PARSED):
            return self
        return Observation.from_json(self.to_json())

    def with_sequence(self, sequence: Sequence[str] | None) -> Observation:
        """A copy with ``sequence`` replaced (e.g. by the order a session fixed)."""
        return replace(self, sequence=None if sequence is None else tuple(sequence))


def _optional_vector(value: Any, name: str) -> Vector | None:
    if value is None:
        return None
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise ValueError(f"{name} must be a list of 3 numbers or null, got {value!r}")
    return (float(value[0]), float(value[1]), float(value[2]))


@dataclass(frozen=True)
class Decision:
    """The next action and why.

    ``rule`` names the rule that fired ("R0", "R2", "R3", "R4", "R5", "drop", or "hold");
    ``because`` lists the preconditions that held (for ``hold``: per rule, the one that
    failed); ``order`` is the ring order used when the decision needed one (rule "R2").
    """

    action: str
    ring: str | None = None
    peg: str | None = None
    target: Vector | None = None
    obstacle_radius: float | None = None
    rule: str | None = None
    because: tuple[str, ...] = ()
    backend: str = ""
    elapsed_ms: float = 0.0
    order: tuple[str, ...] | None = field(default=None)

    def __post_init__(self) -> None:
        if self.action not in ACTIONS:
            raise ValueError(f"action must be one of {list(ACTIONS)}, got {self.action!r}")

    def same_choice(self, other: Decision) -> bool:
        """Whether two decisions choose the same thing (ignoring because/latency/backend)."""
        return (
            self.action == other.action
            and self.ring == other.ring
            and self.peg == other.peg
            and self.target == other.target
            and self.obstacle_radius == other.obstacle_radius
            and self.rule == other.rule
        )

    def to_json(self) -> dict:
        return {
            "action": self.action,
            "ring": self.ring,
            "peg": self.peg,
            "target": None if self.target is None else list(self.target),
            "obstacle_radius": self.obstacle_radius,
            "rule": self.rule,
            "because": list(self.because),
            "backend": self.backend,
            "elapsed_ms": self.elapsed_ms,
            "order": None if self.order is None else list(self.order),
        }

    @classmethod
    def from_json(cls, data: Mapping) -> Decision:
        """Parse a Decision JSON (as written by ``to_json``); ValueError naming the field."""
        if not isinstance(data, Mapping):
            raise ValueError(f"decision must be an object, got {_kind(data)}")
        unknown = set(data) - {f.name for f in cls.__dataclass_fields__.values()}
        if unknown:
            raise ValueError(f"decision has unknown fields {sorted(unknown)}")
        if "action" not in data:
            raise ValueError("decision.action is required")
        radius = data.get("obstacle_radius")
        order = data.get("order")
        return cls(
            action=data["action"],
            ring=data.get("ring"),
            peg=data.get("peg"),
            target=_optional_vector(data.get("target"), "decision.target"),
            obstacle_radius=None if radius is None else float(radius),
            rule=data.get("rule"),
            because=tuple(data.get("because") or ()),
            backend=data.get("backend", ""),
            elapsed_ms=float(data.get("elapsed_ms", 0.0)),
            order=None if order is None else tuple(order),
        )
