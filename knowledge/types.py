"""Observation and Decision: the plain values that cross the knowledge layer's seam.

Both are task-generic. An observation is an instance of its task's frozen dataclass,
made from the task's vocabulary (``knowledge/tasks/<task>/vocabulary.toml``): its
attributes are the observation's parts (``observation.<part>[0].<field>``) and
:meth:`Observation.from_json` parses JSON strictly, reporting every schema problem at
once as ``InvalidObservation.errors``. The cross-references between facts (a ring
without a peg of its color, an unknown color in ``sequence``...) are the reasoners' job
and surface as ``InconsistentObservation.conflicts``.

A :class:`Decision` carries the action, its parameters as the task's vocabulary declares
them (``[decision.params]``), readable as attributes, the gesture's target and obstacle
radius, the rule that fired and why.

Positions are metres in the robot base frame. Distances compared by the rules are
computed on integer millimetres, :func:`to_millimetres` (round half to even).
"""

from __future__ import annotations

import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar

#: The task of an observation or decision that names none (every client of the first wave).
DEFAULT_TASK = "peg_and_ring"
#: Decision fields every task has; the others are the task's parameters.
_DECISION_FIELDS = (
    "action",
    "target",
    "obstacle_radius",
    "rule",
    "because",
    "backend",
    "elapsed_ms",
    "order",
)
_NAME = re.compile(r"^[a-z][a-z0-9_]{0,31}$")

Vector = tuple[float, float, float]


class InvalidObservation(ValueError):
    """The observation JSON does not match the task's schema.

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


class UnknownTask(LookupError):
    """No installed task has this name; ``known`` lists the installed ones."""

    def __init__(self, name: str, known: Sequence[str]):
        self.name = name
        self.known = tuple(known)
        super().__init__(f"unknown task {name!r}; installed: {', '.join(self.known) or 'none'}")


class TaskFileError(ValueError):
    """A task package file is wrong: ``path``, ``line`` (or None) and ``reason``."""

    def __init__(self, path: str | Path, line: int | None, reason: str):
        self.path = Path(path)
        self.line = line
        self.reason = reason
        where = f"{self.path}:{line}" if line is not None else str(self.path)
        super().__init__(f"{where}: {reason}")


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


def _restore(task: str, data: dict) -> Observation:
    return Observation.from_json(data, task=task)


class Observation:
    """Base of every task's observation (a frozen dataclass made from its vocabulary).

    ``task`` names the task; the instance attributes are the observation's parts.
    """

    task: ClassVar[str] = ""

    @classmethod
    def from_json(cls, data: Any, task: str | None = None) -> Observation:
        """Parse Observation JSON strictly, for ``task`` (default: the JSON's ``"task"``,
        else this class's task, else peg-and-ring).

        Raises
        ------
        InvalidObservation
            listing every schema problem, with dotted/indexed field paths.
        UnknownTask
            when the task is not installed.
        """
        from knowledge.tasks import get_task

        named = data.get("task") if isinstance(data, Mapping) else None
        name = task or cls.task or (named if isinstance(named, str) else None) or DEFAULT_TASK
        return get_task(name).vocabulary.parse(data)

    def to_json(self) -> dict:
        """The Observation JSON; ``Observation.from_json(o.to_json(), o.task) == o``."""
        from knowledge.tasks import get_task

        return get_task(self.task).vocabulary.to_json(self)

    def validated(self) -> Observation:
        """This observation if it passes ``from_json``'s checks (for values built in code).

        One that ``from_json`` made has passed them (its values cannot change since).

        Raises
        ------
        InvalidObservation
            e.g. for a color that is not an identifier.
        """
        if self.__dict__.get("_parsed"):
            return self
        return Observation.from_json(self.to_json(), task=self.task)

    def updated(self, **parts: Any) -> Observation:
        """A copy with some parts replaced by their JSON, checked as by ``from_json``
        (``observation.updated(tracking=False, last_action=None)``)."""
        return Observation.from_json({**self.to_json(), **parts}, task=self.task)

    def with_sequence(self, sequence: Sequence[str] | None) -> Observation:
        """A copy with the order to follow (its task's list of references) replaced."""
        from knowledge.tasks import get_task

        part = get_task(self.task).vocabulary.sequence
        if part is None:
            raise ValueError(f"task {self.task} has no sequence to follow")
        return replace(self, **{part: None if sequence is None else tuple(sequence)})

    def __reduce__(self):
        return (_restore, (self.task, self.to_json()))


def _optional_vector(value: Any, name: str) -> Vector | None:
    if value is None:
        return None
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise ValueError(f"{name} must be a list of 3 numbers or null, got {value!r}")
    return (float(value[0]), float(value[1]), float(value[2]))


@dataclass(frozen=True)
class Decision:
    """The next action and why.

    ``arguments`` are the action's parameters in the task's order (``(("block", "b1"),
    ("bin", None))`` in the toy block-sorting task), also readable as attributes
    (``decision.block``); ``rule`` names the rule that fired (``"hold"`` when none did);
    ``because`` lists the preconditions that held (for ``hold``: per rule, the one that
    failed); ``order`` is the order the decision fixed, when its rule reports one.
    """

    action: str
    arguments: tuple[tuple[str, str | None], ...] = ()
    target: Vector | None = None
    obstacle_radius: float | None = None
    rule: str | None = None
    because: tuple[str, ...] = ()
    backend: str = ""
    elapsed_ms: float = 0.0
    order: tuple[str, ...] | None = field(default=None)

    def __post_init__(self) -> None:
        if not isinstance(self.action, str) or not _NAME.fullmatch(self.action):
            raise ValueError(f"action must be an identifier, got {self.action!r}")

    def __getattr__(self, name: str) -> str | None:
        # only reached for names that are not dataclass fields: the task's parameters
        for key, value in self.__dict__.get("arguments", ()):
            if key == name:
                return value
        raise AttributeError(f"this decision has no parameter {name!r}")

    def same_choice(self, other: Decision) -> bool:
        """Whether two decisions choose the same thing (ignoring because/latency/backend)."""
        return (
            self.action == other.action
            and self.arguments == other.arguments
            and self.target == other.target
            and self.obstacle_radius == other.obstacle_radius
            and self.rule == other.rule
        )

    def holding(self, because: Sequence[str]) -> Decision:
        """``hold`` instead of this decision, for ``because`` (its parameters cleared)."""
        return replace(
            self,
            action="hold",
            arguments=tuple((name, None) for name, _ in self.arguments),
            target=None,
            obstacle_radius=None,
            rule="hold",
            because=tuple(because),
            order=None,
        )

    def to_json(self) -> dict:
        return {
            "action": self.action,
            **dict(self.arguments),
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
        """Parse a Decision JSON (as written by ``to_json``); ValueError naming the field.

        Every key besides the common ones is a parameter of the action (an identifier
        or null), in the order the JSON lists them.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"decision must be an object, got {type(data).__name__}")
        if "action" not in data:
            raise ValueError("decision.action is required")
        arguments = []
        for key, value in data.items():
            if key in _DECISION_FIELDS:
                continue
            if not isinstance(key, str) or not _NAME.fullmatch(key):
                raise ValueError(f"decision has an unknown field {key!r}")
            if value is not None and (not isinstance(value, str) or not _NAME.fullmatch(value)):
                raise ValueError(f"decision.{key} must be an identifier or null, got {value!r}")
            arguments.append((key, value))
        radius = data.get("obstacle_radius")
        order = data.get("order")
        return cls(
            action=data["action"],
            arguments=tuple(arguments),
            target=_optional_vector(data.get("target"), "decision.target"),
            obstacle_radius=None if radius is None else float(radius),
            rule=data.get("rule"),
            because=tuple(data.get("because") or ()),
            backend=data.get("backend", ""),
            elapsed_ms=float(data.get("elapsed_ms", 0.0)),
            order=None if order is None else tuple(order),
        )
