"""Shared helpers of the service tests: apps over shared backends, observations."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from fastapi import FastAPI

from knowledge.backends import create_backend
from knowledge.tasks import get_task
from knowledge.types import Decision, DecisionTimeout, Observation
from service.app import create_app
from service.reasoning import Reasoners
from service.settings import Settings

#: Peg-and-ring's scripted episodes and state space (its task package's modules).
scenarios = get_task("peg_and_ring").module("scenarios")
space = get_task("peg_and_ring").module("space")
full_task = scenarios.full_task

_SHARED: dict[tuple, Reasoners] = {}
_LOCK = threading.Lock()


def shared_reasoners(names: tuple[str, ...] = ("asp",), timeout: float = 10.0) -> Reasoners:
    """One ``Reasoners`` per (names, timeout) for the whole test process (one JVM)."""
    key = (names, timeout)
    with _LOCK:
        if key not in _SHARED:
            reasoners = Reasoners(names, timeout)
            reasoners.start()
            _SHARED[key] = reasoners
        return _SHARED[key]


def make_app(tmp_path: Path, reasoners: Reasoners | None = None, **settings) -> FastAPI:
    """An app on a fresh database in ``tmp_path`` (asp only unless told otherwise)."""
    settings.setdefault("backends", ("asp",))
    config = Settings(db=tmp_path / "service.sqlite3", **settings)
    if reasoners is None:
        reasoners = shared_reasoners(config.backends)
    return create_app(config, reasoners=reasoners)


def observation(**changes) -> dict:
    """The first observation of the scripted task (robot away from start), as JSON."""
    data = full_task(None).steps[0].observation.to_json()
    data.update(changes)
    return data


def start_observation() -> dict:
    """At start, gripper open, nothing ran on a ring yet: R1 chains into R2."""
    return full_task(None).steps[2].observation.to_json()


class SlowBackend:
    """Wraps a backend; while ``slow`` is set, ``decide`` takes until its deadline.

    It stops itself at the deadline the service passed in and raises
    ``DecisionTimeout``, as a backend must (``timeouts`` counts those, ``timed_out``
    is set by the first). A ``stubborn`` one overruns its deadline: it blocks until
    ``release`` is set. ``calls`` counts the decisions that reached the backend and
    ``deadlines`` records what each was given.
    """

    def __init__(self, inner, stubborn: bool = False) -> None:
        self.inner = inner
        self.stubborn = stubborn
        self.release = threading.Event()
        self.name = inner.name
        self.mode = "slow"
        self.slow = threading.Event()
        self.slow.set()
        self.calls = 0
        self.deadlines: list[float | None] = []
        self.timeouts = 0
        self.stuck = threading.Event()  # set once a decision blocks
        self.timed_out = threading.Event()

    def decide(self, observation: Observation, *, deadline: float | None = None) -> Decision:
        self.calls += 1
        self.deadlines.append(deadline)
        if self.slow.is_set():
            self.stuck.set()
            if self.stubborn:
                self.release.wait(timeout=30.0)
            else:
                time.sleep(30.0 if deadline is None else max(0.0, deadline - time.monotonic()))
                self.timeouts += 1
                self.timed_out.set()
                raise DecisionTimeout("stopped at the deadline")
        return self.inner.decide(observation, deadline=deadline)

    def check(self, observation: Observation) -> tuple[str, ...]:
        return self.inner.check(observation)

    def info(self) -> dict:
        return {**self.inner.info(), "mode": self.mode}

    def close(self) -> None:
        self.inner.close()


def slow_reasoners(
    timeout: float, stubborn: bool = False, inline: bool = False
) -> tuple[Reasoners, SlowBackend]:
    """``Reasoners`` serving a slow ``asp`` on its own thread (or inline), and that backend."""
    slow = SlowBackend(create_backend("asp"), stubborn)
    reasoners = Reasoners(
        ("asp",),
        timeout,
        inline=("asp",) if inline else (),
        factory=lambda name, **options: slow,
    )
    reasoners.start()
    return reasoners, slow
