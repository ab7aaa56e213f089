"""The backends one service instance serves, each decision run under a deadline.

``Reasoners`` builds the configured backends once (a warm JVM, a clingo
program). ``decide`` runs the decision on the calling (request) thread and arms
a ``Watchdog``: past the deadline the watchdog calls the backend's
``interrupt()``, the backend abandons the stuck work and the call raises
``DecisionTimeout``. (Handing every decision to another thread and waiting
there cost about 0.5 ms per request on this 2-core machine; one watchdog
thread that only wakes at deadlines costs nothing per request.) ``submit`` and
``wait`` run ``decide`` on a worker pool, for ``/v1/compare``, whose backends
decide in parallel.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout

from knowledge.backends import ReasoningBackend, create_backend
from knowledge.types import BackendUnavailable, Decision, DecisionTimeout, Observation

logger = logging.getLogger(__name__)

BackendFactory = Callable[..., ReasoningBackend]

# How long past the deadline ``wait`` still waits for an interrupted decision.
_GRACE = 1.0

# A tiny consistent observation: R0 (move to start) must come back.
_PROBE = {
    "robot": {"ee_at_start": False, "gripper": "open"},
    "rings": [{"color": "red", "position": [0.4, 0.0, 0.02], "on_peg": False}],
    "pegs": [{"color": "red", "position": [0.5, 0.1, 0.0]}],
}


class NotServed(LookupError):
    """The backend exists but this instance does not serve it."""


class _Alarm:
    __slots__ = ("callback", "deadline", "fired")

    def __init__(self, deadline: float, callback: Callable[[], None]) -> None:
        self.deadline = deadline
        self.callback: Callable[[], None] | None = callback
        self.fired = False


class Watchdog:
    """One daemon thread that calls ``callback`` when an alarm's deadline passes.

    ``arm`` and ``disarm`` only touch a heap under a lock; the thread is woken
    only when a new alarm is the earliest one, so an alarm that is disarmed in
    time costs no thread switch.
    """

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, _Alarm]] = []
        self._order = itertools.count()
        self._condition = threading.Condition()
        self._thread: threading.Thread | None = None

    def arm(self, deadline: float, callback: Callable[[], None]) -> _Alarm:
        """Call ``callback`` at ``deadline`` (``time.monotonic()``) unless disarmed."""
        alarm = _Alarm(deadline, callback)
        with self._condition:
            heapq.heappush(self._heap, (deadline, next(self._order), alarm))
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="deadline", daemon=True)
                self._thread.start()
            elif self._heap[0][2] is alarm:
                self._condition.notify()
        return alarm

    def disarm(self, alarm: _Alarm) -> bool:
        """Cancel ``alarm``; True when it had already fired."""
        with self._condition:
            alarm.callback = None
            return alarm.fired

    def _run(self) -> None:
        with self._condition:
            while True:
                now = time.monotonic()
                while self._heap and self._heap[0][0] <= now:
                    alarm = heapq.heappop(self._heap)[2]
                    if alarm.callback is not None:
                        alarm.fired = True
                        try:
                            alarm.callback()
                        except Exception:
                            logger.exception("interrupting a decision failed")
                timeout = self._heap[0][0] - now if self._heap else None
                self._condition.wait(timeout)


class Reasoners:
    """The served backends, their deadline and the pool for parallel decisions.

    Parameters
    ----------
    names : iterable of str
        Backends to serve (keys of ``knowledge.backends.BACKENDS``).
    timeout : float
        Deadline of one decision, seconds.
    options : callable, optional
        ``options(name) -> dict`` of keyword options for the factory.
    factory : callable, optional
        ``factory(name, **options) -> ReasoningBackend``; default ``create_backend``.
    workers : int
        Threads of the pool behind ``submit`` (``/v1/compare``'s parallel decisions).
    """

    def __init__(
        self,
        names: Iterable[str],
        timeout: float,
        *,
        options: Callable[[str], dict] | None = None,
        factory: BackendFactory = create_backend,
        workers: int = 32,
    ) -> None:
        if timeout <= 0:
            raise ValueError(f"timeout must be positive, got {timeout!r}")
        self.names = tuple(names)
        self.timeout = float(timeout)
        self._options = options or (lambda name: {})
        self._factory = factory
        self._workers = workers
        self._backends: dict[str, ReasoningBackend] = {}
        self._errors: dict[str, BackendUnavailable] = {}
        self._executor: ThreadPoolExecutor | None = None
        self._watchdog = Watchdog()
        self._turns = {name: threading.Lock() for name in self.names}
        self._lock = threading.Lock()

    def start(self) -> None:
        """Build every backend (errors are kept and reported per backend)."""
        with self._lock:
            if self._executor is None:
                self._executor = ThreadPoolExecutor(self._workers, thread_name_prefix="decide")
            for name in self.names:
                if name in self._backends or name in self._errors:
                    continue
                started = time.perf_counter()
                try:
                    self._backends[name] = self._factory(name, **self._options(name))
                except BackendUnavailable as exc:
                    logger.warning("backend %s unavailable: %s", name, exc)
                    self._errors[name] = exc
                except Exception as exc:  # a broken backend must not take the others down
                    logger.exception("backend %s failed to start", name)
                    self._errors[name] = BackendUnavailable(
                        f"backend {name!r} failed to start: {type(exc).__name__}: {exc}"
                    )
                else:
                    logger.info(
                        "backend %s ready",
                        name,
                        extra={"startup_ms": round(1e3 * (time.perf_counter() - started), 1)},
                    )

    def close(self) -> None:
        """Close the backends and stop the pool."""
        with self._lock:
            backends, self._backends = self._backends, {}
            executor, self._executor = self._executor, None
            self._errors.clear()
        for backend in backends.values():
            backend.close()
        if executor is not None:
            executor.shutdown(wait=False, cancel_futures=True)

    def get(self, name: str) -> ReasoningBackend:
        """The backend ``name``; ``NotServed`` or ``BackendUnavailable`` otherwise."""
        if name not in self.names:
            raise NotServed(f"backend {name!r} is not served here; served: {list(self.names)}")
        if name not in self._backends and name not in self._errors:
            self.start()
        if name in self._errors:
            raise self._errors[name]
        return self._backends[name]

    def decide(
        self, name: str, observation: Observation, deadline: float | None = None
    ) -> Decision:
        """Backend ``name``'s decision, on this thread, by ``deadline`` (default: timeout).

        Calls to one backend are serialised here: ``interrupt()`` names no
        call, so only the decision whose deadline passed may be running when
        the watchdog interrupts. A call still waiting for its turn at the
        deadline gives up without interrupting anyone.
        """
        backend = self.get(name)
        if deadline is None:
            deadline = time.monotonic() + self.timeout
        turn = self._turns[name]
        if not turn.acquire(timeout=max(0.0, deadline - time.monotonic())):
            raise self._timeout(name)
        try:
            alarm = self._watchdog.arm(deadline, backend.interrupt)
            try:
                decision = backend.decide(observation)
            except DecisionTimeout:
                self._watchdog.disarm(alarm)
                raise self._timeout(name) from None
            if self._watchdog.disarm(alarm):
                raise self._timeout(name)
            return decision
        finally:
            turn.release()

    def _timeout(self, name: str) -> DecisionTimeout:
        logger.warning("backend %s missed the %.3g s deadline", name, self.timeout)
        return DecisionTimeout(f"backend {name} did not decide within {self.timeout:g} s")

    def submit(self, name: str, observation: Observation, deadline: float) -> Future:
        """``decide`` on the worker pool; the future holds the Decision."""
        self.get(name)
        if self._executor is None:
            raise BackendUnavailable("the service is shutting down")
        return self._executor.submit(self.decide, name, observation, deadline)

    def wait(self, name: str, future: Future, deadline: float) -> Decision:
        """The result of ``submit``; a backend ignoring ``interrupt()`` times out too."""
        try:
            return future.result(timeout=max(0.0, deadline - time.monotonic()) + _GRACE)
        except FutureTimeout:
            raise self._timeout(name) from None

    def describe(self) -> list[dict]:
        """One ``{name, available, mode, version, ...}`` per served backend."""
        described = []
        for name in self.names:
            try:
                backend = self.get(name)
            except BackendUnavailable as exc:
                described.append({"name": name, "available": False, "detail": str(exc)})
                continue
            described.append({**backend.info(), "name": name, "available": True})
        return described

    def readiness(self) -> dict[str, str | None]:
        """Per backend: None when it decided the probe in time, else the reason."""
        probe = Observation.from_json(_PROBE)
        reasons: dict[str, str | None] = {}
        for name in self.names:
            try:
                decision = self.decide(name, probe)
            except Exception as exc:  # any failure means "not ready", with its reason
                reasons[name] = f"{type(exc).__name__}: {exc}"
            else:
                ok = decision.action == "move_to_start"
                reasons[name] = None if ok else f"probe decided {decision.action}, not R0"
        return reasons
