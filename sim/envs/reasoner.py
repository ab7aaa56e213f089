"""The task's reasoner and checker in-process: the one place in ``sim/`` that calls them.

Everywhere else the simulation reaches the reasoner over HTTP (``sim.worker``). A Gymnasium
environment that hands out the expert's action with every observation, thousands of times per
second of learning, cannot afford a service round trip and a session per environment, so
``sim.envs`` builds a backend with the public knowledge API (``create_backend``) and keeps
the two things a service session adds to a stateless decision for peg-and-ring here too: the
ring order fixed at its first decision that used one, injected into every later observation
that names none (``service.episode`` does the same on the server).

:func:`task_checker` is the single import of the task's precondition checker: the judge of
which choices a task-level environment accepts.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from types import ModuleType
from typing import Any

from knowledge.tasks import get_task
from knowledge.types import Decision, InconsistentObservation, InvalidObservation, Observation
from sim.worker import ServiceError

TASK = "peg_and_ring"
"""The task package both environments play (``knowledge/tasks/peg_and_ring/``)."""


def task_checker() -> ModuleType:
    """The task package's independent precondition checker (``check_decision``,
    ``observation_conflicts``, ``ring_order``, ``release_point`` and the obstacle radii)."""
    return get_task(TASK).module("checker")


class ReasonerSession:
    """One episode's decisions from an in-process backend, with the order fixed as a session does.

    Parameters
    ----------
    backend : ReasoningBackend
        From ``knowledge.backends.create_backend``; shared by sessions, never closed here.
    """

    def __init__(self, backend: Any) -> None:
        self.backend = backend
        self.order: tuple[str, ...] | None = None

    def observation(self, data: Mapping) -> Observation:
        """Parse an Observation JSON and give it the session's order unless it names its own.

        Raises
        ------
        InvalidObservation
            listing every schema problem.
        """
        observation = Observation.from_json(data, task=TASK)
        if observation.sequence is None and self.order is not None:
            observation = observation.with_sequence(self.order)
        return observation

    def fix_order(self, decision: Decision) -> None:
        """Keep the first order a decision used (R1's classification) for the whole episode."""
        if self.order is None and decision.order is not None:
            self.order = tuple(decision.order)

    def decide(self, observation: Observation) -> Decision:
        """The backend's decision on ``observation`` (give it the session's order first).

        Raises
        ------
        InconsistentObservation
            naming the conflicting facts.
        """
        return self.backend.decide(observation)


class InProcessClient:
    """:class:`sim.worker.ServiceClient`'s session calls answered in-process.

    The :class:`~sim.worker.Worker` then runs its loop unchanged against an in-process
    reasoner: an observation the backend rejects is a 422 :class:`~sim.worker.ServiceError`
    with the conflicts, as the service answers it.
    """

    def __init__(self, backend: Any) -> None:
        self.backend = backend
        self.retries_used = 0
        self.sessions: dict[str, ReasonerSession] = {}
        self._ids = itertools.count()

    def create_session(self, backend: str, sequence: list[str] | None = None) -> str:
        if backend != self.backend.name:
            raise ValueError(f"backend must be {self.backend.name!r}, got {backend!r}")
        session_id = f"in-process-{next(self._ids)}"
        session = ReasonerSession(self.backend)
        session.order = None if sequence is None else tuple(sequence)
        self.sessions[session_id] = session
        return session_id

    def decide(self, session_id: str, observation: Mapping) -> Decision:
        session = self.sessions[session_id]
        try:
            decision = session.decide(session.observation(observation))
        except InconsistentObservation as exc:
            raise ServiceError(
                422, {"title": "Inconsistent observation", "conflicts": list(exc.conflicts)}
            ) from exc
        except InvalidObservation as exc:
            raise ServiceError(422, {"title": "Invalid observation", "errors": exc.errors}) from exc
        session.fix_order(decision)
        return decision

    def close(self) -> None:
        self.sessions.clear()
