"""The worker's HTTP client and loop, against fake transports and a fake plant (fast)."""

from __future__ import annotations

import httpx
import pytest

from knowledge.types import Decision
from sim.worker import ServiceClient, ServiceError, ServiceUnreachable, Worker, WorkerConfig

DECISION = {
    "action": "move_and_grasp",
    "ring": "red",
    "peg": None,
    "target": [0.45, -0.07, 0.008],
    "obstacle_radius": 0.03,
    "rule": "R2",
    "because": ["gripper is open"],
    "backend": "asp",
    "elapsed_ms": 0.4,
    "order": ["red"],
}


def decision(action: str, ring: str | None = None, **fields) -> Decision:
    """A peg-and-ring decision as the service sends it: every parameter, None unless given."""
    return Decision.from_json({"action": action, "ring": ring, "peg": None, **fields})


def client_with(handler, **options) -> ServiceClient:
    client = ServiceClient("http://service.test", backoff=0.001, max_backoff=0.002, **options)
    client._http = httpx.Client(base_url=client.base_url, transport=httpx.MockTransport(handler))
    return client


def test_client_retries_transport_errors_and_503_then_succeeds():
    answers = iter(["connect", 503, "connect", 200])
    keys = set()

    def handler(request: httpx.Request) -> httpx.Response:
        keys.add(request.headers["Idempotency-Key"])
        answer = next(answers)
        if answer == "connect":
            raise httpx.ConnectError("connection refused", request=request)
        if answer == 503:
            return httpx.Response(503, headers={"Retry-After": "0"}, json={"title": "busy"})
        return httpx.Response(200, json={**DECISION, "position": 3})  # its place in the trace

    client = client_with(handler)
    decision = client.decide("s1", {"robot": {}})
    assert decision.action == "move_and_grasp" and decision.target == (0.45, -0.07, 0.008)
    assert client.retries_used == 3
    assert len(keys) == 1  # every attempt of one observation carries the same key


def test_client_gives_up_after_bounded_retries():
    def handler(request: httpx.Request) -> httpx.Response:
        raise httpx.ConnectError("connection refused", request=request)

    client = client_with(handler, max_retries=3)
    with pytest.raises(ServiceUnreachable, match="4 attempts"):
        client.decide("s1", {})
    assert client.retries_used == 3


def test_client_does_not_retry_a_client_error():
    calls = []

    def handler(request: httpx.Request) -> httpx.Response:
        calls.append(request)
        return httpx.Response(
            422, json={"title": "Inconsistent observation", "detail": "ring red is on_peg"}
        )

    client = client_with(handler)
    with pytest.raises(ServiceError, match="422 Inconsistent observation") as info:
        client.decide("s1", {})
    assert info.value.status == 422 and len(calls) == 1


@pytest.mark.parametrize("name, value", [("timeout", 0), ("max_retries", -1), ("backoff", 0)])
def test_client_rejects_bad_options(name, value):
    with pytest.raises(ValueError, match=name):
        ServiceClient("http://x", **{name: value})


class FakeRun:
    def __init__(self, plant: FakePlant, decision: Decision, steps_to_finish: int):
        self.plant = plant
        self.name, self.ring, self.target = decision.action, decision.ring, decision.target
        self.status = "running"
        self.atomic = False
        self.left = steps_to_finish
        self.retargeted: list = []

    def advance(self, n_steps: int) -> str:
        self.plant.steps += n_steps
        self.left -= n_steps
        if self.left <= 0 and self.status == "running":
            self.status = "done"
        return self.status

    def retarget(self, target) -> bool:
        self.target = target
        self.retargeted.append(target)
        return True

    def pursues(self, decision: Decision) -> bool:
        return (self.name, self.ring) == (decision.action, decision.ring)

    def last_action(self) -> dict:
        return {"name": self.name, "ring": self.ring, "status": self.status}


class FakePlant:
    """Simulated time advances only through runs, as in the scene."""

    def __init__(self):
        self.steps = 0
        self.observed: list = []
        self.runs: list[FakeRun] = []

    @property
    def time(self) -> float:
        return self.steps * 0.01

    def observe(self, last_action):
        self.observed.append(last_action)
        return {"t": self.time}

    def execute(self, decision: Decision) -> FakeRun:
        self.runs.append(FakeRun(self, decision, steps_to_finish=40))
        return self.runs[-1]

    def hold(self) -> FakeRun:
        return self.execute(decision("hold"))

    def clear_view(self) -> FakeRun:
        run = self.execute(decision("hold"))
        run.clears_view = True
        return run


class ScriptedClient:
    """Answers by simulated time: a moving target, then end."""

    retries_used = 0

    def decide(self, session_id: str, observation: dict) -> Decision:
        t = observation["t"]
        if t < 0.25:
            return decision("move_and_grasp", "red", target=[0.5, 0.0, 0.01])
        if t < 0.45:
            return decision("move_and_grasp", "red", target=[0.5, 0.1, 0.01])
        return decision("end", rule="R4")


def test_worker_keeps_running_action_retargets_moved_goal_and_stops_at_end():
    plant = FakePlant()
    worker = Worker(plant, ScriptedClient(), WorkerConfig(control_period=0.1), physics_dt=0.01)
    log = worker.run("s")
    assert log.outcome == "end"
    grasps = [run for run in plant.runs if run.name == "move_and_grasp"]
    assert len(grasps) == 2  # the first finished (done), then R2 started a second
    assert grasps[0].retargeted == [(0.5, 0.1, 0.01)]
    events = [r.event for r in log.records]
    assert events == ["start", "continue", "continue", "retarget", "start", "start"]
    assert plant.observed[1] == {"name": "move_and_grasp", "ring": "red", "status": "running"}
    assert log.retargets == 1


class HoldingClient:
    retries_used = 0

    def decide(self, session_id: str, observation: dict) -> Decision:
        return decision("hold", rule="hold", because=["R2: gripper is closed"])


def test_worker_stops_after_a_bounded_hold():
    plant = FakePlant()
    config = WorkerConfig(control_period=0.1, hold_timeout=0.5)
    log = Worker(plant, HoldingClient(), config, physics_dt=0.01).run("s")
    assert log.outcome == "hold"
    assert plant.time == pytest.approx(0.5)
    assert all(a is None for a in plant.observed)  # hold is not an action that ran


class RejectingClient:
    """Rejects every observation (422, as for a ring perception misses) until ``until``."""

    retries_used = 0

    def __init__(self, until: float = float("inf")):
        self.until = until

    def decide(self, session_id: str, observation: dict) -> Decision:
        if observation["t"] < self.until:
            raise ServiceError(422, {"conflicts": ["last_action names unknown ring red"]})
        return decision("end", rule="R4")


def test_rejected_frames_while_idle_clear_the_view_once_then_hold():
    plant = FakePlant()
    config = WorkerConfig(control_period=0.1, hold_timeout=0.5)
    log = Worker(plant, RejectingClient(), config, physics_dt=0.01).run("s")
    clears = [run for run in plant.runs if getattr(run, "clears_view", False)]
    assert len(clears) == 1 and plant.runs[0] is clears[0]
    assert all(run.name == "hold" for run in plant.runs)
    # the hold timeout counts from the end of the clearing motion (40 steps = 0.4 s)
    assert log.outcome == "rejected" and plant.time == pytest.approx(0.4 + 0.5)
    assert all(a is None for a in plant.observed)  # clearing the view is not a task action


def test_a_clear_view_lets_the_episode_go_on():
    plant = FakePlant()
    config = WorkerConfig(control_period=0.1, hold_timeout=0.5)
    log = Worker(plant, RejectingClient(until=0.45), config, physics_dt=0.01).run("s")
    assert log.outcome == "end" and log.rejected == 5
    assert sum(getattr(run, "clears_view", False) for run in plant.runs) == 1
