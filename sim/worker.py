"""The worker: perceive, ask the reasoning service over HTTP, execute, repeat.

The worker is a separate process from the service and reaches it only through
:class:`ServiceClient` (httpx, timeouts, bounded retries with exponential
backoff). A service that restarts mid-episode is survived: the session lives
on the service's disk, the worker waits for it to come back and re-sends the
observation.

The loop (:class:`Worker`) is time-stepped in *simulated* time: every control
period (default 100 ms simulated) it takes a fresh observation, posts it with
``last_action`` (``running`` while an action runs), and either keeps the
running action, re-targets it (a moved ring: the DMP's goal changes online),
or switches to the new decision. The simulation is paused while the worker
waits for an answer, so the service's latency never changes a trajectory.
"""

from __future__ import annotations

import logging
import os
import time
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import httpx

from knowledge.types import Decision

logger = logging.getLogger(__name__)

RETRYABLE_STATUS = frozenset({502, 503, 504})


class ServiceError(RuntimeError):
    """The service refused a request (a 4xx or 5xx problem answer).

    Attributes
    ----------
    status : int
        HTTP status code.
    problem : dict
        The RFC 9457 problem body (or ``{"detail": text}`` when not JSON).
    """

    def __init__(self, status: int, problem: dict) -> None:
        self.status = status
        self.problem = problem
        title = problem.get("title") or ""
        detail = problem.get("detail") or ""
        facts = problem.get("conflicts") or problem.get("errors") or ""
        super().__init__(f"service answered {status} {title}: {detail} {facts}".strip())


class ServiceUnreachable(ConnectionError):
    """Every retry of a request failed with a transport error or a 5xx answer."""


class ServiceClient:
    """A small, patient client of the surgkb HTTP API.

    Parameters
    ----------
    base_url : str
        E.g. ``"http://127.0.0.1:8000"``.
    timeout : float
        Per-request timeout in seconds (connect, read, write).
    max_retries : int
        Retries after the first attempt for transport errors and 502/503/504.
    backoff : float
        First wait in seconds; doubled after every failure, capped at ``max_backoff``.
        A ``Retry-After`` header from the service is honoured within the same cap.
    token : str or None
        Bearer token when the service requires one; default: the environment's
        ``SURGKB_TOKEN`` (empty or unset: none).
    """

    def __init__(
        self,
        base_url: str,
        timeout: float = 10.0,
        max_retries: int = 12,
        backoff: float = 0.1,
        max_backoff: float = 2.0,
        token: str | None = None,
    ) -> None:
        if timeout <= 0:
            raise ValueError(f"timeout must be positive, got {timeout}")
        if max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, got {max_retries}")
        if backoff <= 0 or max_backoff < backoff:
            raise ValueError(f"backoff must be in (0, max_backoff], got {backoff}, {max_backoff}")
        token = os.environ.get("SURGKB_TOKEN") if token is None else token
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.base_url = base_url.rstrip("/")
        self.max_retries = max_retries
        self.backoff = backoff
        self.max_backoff = max_backoff
        self.retries_used = 0
        # verify=True builds an SSL context from the CA bundle (0.4 s) that http:// never uses
        self._http = httpx.Client(
            base_url=self.base_url,
            timeout=timeout,
            headers=headers,
            verify=not self.base_url.startswith("http://"),
        )

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> ServiceClient:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def request(self, method: str, path: str, json: Any = None) -> httpx.Response:
        """Send a request, retrying transport errors and 502/503/504 with backoff.

        One ``Idempotency-Key`` is sent with every attempt of the same request,
        so a service that supports it can recognise a re-sent observation.

        Raises
        ------
        ServiceError
            For a 4xx answer, or a 5xx that is not retryable.
        ServiceUnreachable
            When the retries are used up.
        """
        headers = {"Idempotency-Key": uuid.uuid4().hex}
        delay = self.backoff
        last_error = "no attempt"
        for attempt in range(self.max_retries + 1):
            if attempt:
                self.retries_used += 1
                time.sleep(delay)
                delay = min(delay * 2.0, self.max_backoff)
            try:
                response = self._http.request(method, path, json=json, headers=headers)
            except httpx.TransportError as exc:
                last_error = f"{type(exc).__name__}: {exc}"
                logger.warning("%s %s failed (%s); retrying", method, path, last_error)
                continue
            if response.status_code in RETRYABLE_STATUS:
                last_error = f"{response.status_code} {response.text[:200]}"
                retry_after = response.headers.get("Retry-After", "")
                if retry_after.replace(".", "", 1).isdigit():
                    delay = min(max(float(retry_after), self.backoff), self.max_backoff)
                logger.warning("%s %s answered %s; retrying", method, path, last_error)
                continue
            if response.status_code >= 400:
                raise ServiceError(response.status_code, _problem(response))
            return response
        raise ServiceUnreachable(
            f"{method} {self.base_url}{path}: {self.max_retries + 1} attempts failed; "
            f"last: {last_error}"
        )

    def create_session(
        self, backend: str, sequence: list[str] | None = None, task: str | None = None
    ) -> str:
        """``POST /v1/sessions`` (for ``task``, default the service's); return its id."""
        body: dict[str, Any] = {"backend": backend}
        if task is not None:
            body["task"] = task
        if sequence is not None:
            body["sequence"] = list(sequence)
        return str(self.request("POST", "/v1/sessions", json=body).json()["id"])

    def decide(self, session_id: str, observation: Mapping) -> Decision:
        """``POST /v1/sessions/{id}/observations``; return the Decision."""
        response = self.request("POST", f"/v1/sessions/{session_id}/observations", json=observation)
        body = response.json()
        # The service adds fields of its own (the decision's place in the trace, links): a
        # Decision keeps its common fields and its parameters, which are identifiers or null.
        common = Decision.__dataclass_fields__
        return Decision.from_json(
            {k: v for k, v in body.items() if k in common or v is None or isinstance(v, str)}
        )

    def trace(self, session_id: str) -> list[dict]:
        """All items of ``GET /v1/sessions/{id}/trace``, following pagination."""
        items: list[dict] = []
        path: str | None = f"/v1/sessions/{session_id}/trace"
        while path:
            page = self.request("GET", path).json()
            items.extend(page.get("items", []))
            path = page.get("next")
        return items


def _problem(response: httpx.Response) -> dict:
    try:
        body = response.json()
    except ValueError:
        return {"detail": response.text[:500]}
    return body if isinstance(body, dict) else {"detail": str(body)}


class ActionRun(Protocol):
    """One executing action, as the executor hands it to the worker."""

    name: str
    ring: str | None
    status: str  # "running" | "done" | "failed"
    target: tuple[float, float, float] | None  # the decision target it pursues
    atomic: bool  # in a gripper operation the reasoner is not asked about

    def advance(self, n_steps: int) -> str:
        """Step the simulation ``n_steps`` physics steps; return the status."""

    def retarget(self, target: tuple[float, float, float]) -> bool:
        """Change the goal online; False when the action can no longer take it."""

    def pursues(self, decision: Decision) -> bool:
        """Whether ``decision`` asks for what this run does."""

    def last_action(self) -> dict:
        """This run as the ``last_action`` of the next observation."""


class Plant(Protocol):
    """What the worker drives: observations out, actions in, simulated time."""

    @property
    def time(self) -> float:
        """Simulated seconds since the episode began."""

    def observe(self, last_action: dict | None) -> dict:
        """A fresh Observation JSON (with ``last_action`` filled in)."""

    def execute(self, decision: Decision) -> ActionRun:
        """Start executing ``decision``; the current run, if any, is abandoned."""

    def hold(self) -> ActionRun:
        """A run that holds the robot still."""

    def clear_view(self) -> ActionRun:
        """A run that takes the arm out of the camera's view, then holds it still."""


@dataclass(frozen=True)
class WorkerConfig:
    """Timing of the worker loop (simulated seconds).

    Attributes
    ----------
    control_period : float
        Simulated time between two observations while an action runs.
    hold_timeout : float
        Consecutive ``hold`` decisions for this long stop the episode.
    max_time : float
        Simulated time budget of an episode.
    retarget_tolerance : float
        A ``move_and_grasp`` target that moved more than this (metres) changes
        the DMP's goal online.
    """

    control_period: float = 0.1
    hold_timeout: float = 3.0
    max_time: float = 120.0
    retarget_tolerance: float = 0.005

    def __post_init__(self) -> None:
        for name in ("control_period", "hold_timeout", "max_time", "retarget_tolerance"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")


@dataclass
class DecisionRecord:
    """One decision as the worker received and used it."""

    time: float
    decision: dict
    latency_ms: float
    event: str  # "start" | "continue" | "retarget" | "hold" | "rejected"
    last_action: dict | None


@dataclass
class WorkerLog:
    """What a worker run did: every decision, why it stopped, retries used."""

    outcome: str = "running"  # "end" | "hold" | "rejected" | "timeout"
    records: list[DecisionRecord] = field(default_factory=list)
    retargets: int = 0
    rejected: int = 0
    retries: int = 0


TickHook = Callable[[ActionRun], None]


class Worker:
    """The closed loop between a :class:`Plant` and the reasoning service.

    Parameters
    ----------
    plant : Plant
        The simulated robot, its perception and its executor.
    client : ServiceClient
        The HTTP client of the service.
    config : WorkerConfig
        Loop timing.
    physics_dt : float
        Simulated seconds per physics step.
    on_tick : callable or None
        Called with the current run after every control period (fault injection).
    on_change : callable or None
        Called with ``(record, observation)`` whenever the action or its ring
        changes, or the goal is re-targeted (camera snapshots for the report).
    """

    def __init__(
        self,
        plant: Plant,
        client: ServiceClient,
        config: WorkerConfig,
        physics_dt: float,
        on_tick: TickHook | None = None,
        on_change: Callable[[DecisionRecord, dict], None] | None = None,
    ) -> None:
        if physics_dt <= 0:
            raise ValueError(f"physics_dt must be positive, got {physics_dt}")
        self.plant = plant
        self.client = client
        self.config = config
        self.steps_per_period = max(1, round(config.control_period / physics_dt))
        self.on_tick = on_tick
        self.on_change = on_change

    def run(self, session_id: str) -> WorkerLog:
        """Run the loop until ``end``, a too-long ``hold``, or the time budget."""
        log = WorkerLog()
        run: ActionRun | None = None
        decision: Decision | None = None
        last_action: dict | None = None
        hold_since: float | None = None
        clearing: ActionRun | None = None  # the arm moving out of view for a rejected frame
        retries_before = self.client.retries_used
        while self.plant.time < self.config.max_time:
            observation = self.plant.observe(last_action)
            started = time.perf_counter()
            try:
                new = self.client.decide(session_id, observation)
                rejected = False
            except ServiceError as exc:
                if exc.status != 422:
                    raise
                # A frame perception got wrong (e.g. a ring half hidden by the hand): the
                # service stored nothing; keep doing what was decided and look again.
                conflicts = exc.problem.get("conflicts") or [str(exc)]
                new = Decision(action="hold", rule="rejected", because=tuple(conflicts))
                rejected = True
            latency_ms = (time.perf_counter() - started) * 1000.0
            if rejected:
                event = "rejected"
                log.rejected += 1
                logger.warning("observation rejected at %.2f s: %s", self.plant.time, new.because)
                if run is None or run.status != "running":
                    # Nothing runs, so the arm may be hiding what perception missed: move it
                    # out of the camera's view once, then hold still and look again.
                    if clearing is None:
                        run = clearing = self.plant.clear_view()
                    else:
                        run = self.plant.hold()
            else:
                clearing = None
                event, run = self._apply(new, run, log)
            changed = not rejected and (
                decision is None
                or (new.action, new.arguments) != (decision.action, decision.arguments)
                or event == "retarget"
            )
            record = DecisionRecord(
                time=round(self.plant.time, 6),
                decision=new.to_json(),
                latency_ms=latency_ms,
                event=event,
                last_action=last_action,
            )
            log.records.append(record)
            if changed and self.on_change is not None:
                self.on_change(record, observation)
            if not rejected:
                decision = new
            if new.action == "end":
                log.outcome = "end"
                break
            if new.action == "hold" and run is clearing and run.status == "running":
                hold_since = None  # the hold timeout counts from when the view is clear
            elif new.action == "hold":
                hold_since = self.plant.time if hold_since is None else hold_since
                if self.plant.time - hold_since >= self.config.hold_timeout:
                    logger.warning("stalled for %.1f s: %s", self.config.hold_timeout, new.because)
                    log.outcome = "rejected" if rejected else "hold"
                    break
            else:
                hold_since = None
            self._advance(run)
            while run.status == "running" and run.atomic and self.plant.time < self.config.max_time:
                self._advance(run)
            if run.name != "hold":
                last_action = run.last_action()
        else:
            log.outcome = "timeout"
        log.retries = self.client.retries_used - retries_before
        return log

    def _advance(self, run: ActionRun) -> None:
        run.advance(self.steps_per_period)
        if self.on_tick is not None:
            self.on_tick(run)

    def _apply(
        self,
        new: Decision,
        run: ActionRun | None,
        log: WorkerLog,
    ) -> tuple[str, ActionRun]:
        """Keep, re-target or replace the running action for decision ``new``."""
        if new.action == "hold":
            if run is not None and run.name == "hold":
                return "hold", run
            return "hold", self.plant.hold()
        same_action = run is not None and run.status == "running" and run.pursues(new)
        if same_action:
            if (
                new.action == "move_and_grasp"
                and new.target is not None
                and run.target is not None
                and _distance(new.target, run.target) > self.config.retarget_tolerance
                and run.retarget(new.target)
            ):
                log.retargets += 1
                return "retarget", run
            return "continue", run
        return "start", self.plant.execute(new)


def _distance(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    return sum((x - y) ** 2 for x, y in zip(a, b, strict=True)) ** 0.5
