"""The backends one service instance serves, each decision run under a deadline.

``Reasoners`` builds the configured backends once (a warm JVM, a clingo
program) and gives each its own decision thread (a ``BackendWorker``) fed by a
queue, so a backend only ever runs one decision and ``interrupt()``, which
names no call, always hits the decision whose deadline passed. A caller waits
for its decision at most until the deadline: a decision still queued then is
cancelled, a running one is interrupted (the backend abandons it), and the call
raises ``DecisionTimeout`` at once either way. ``decide`` blocks (for the
session routes, which run on FastAPI's thread pool); ``decide_async`` and
``decide_all_async`` await on the event loop, so ``/v1/decide`` and
``/v1/compare`` cost no request thread at all.
"""

from __future__ import annotations

import asyncio
import logging
import queue
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout

from knowledge.backends import ReasoningBackend, create_backend
from knowledge.types import BackendUnavailable, Decision, DecisionTimeout, Observation

logger = logging.getLogger(__name__)

BackendFactory = Callable[..., ReasoningBackend]

# A tiny consistent observation: R0 (move to start) must come back.
_PROBE = {
    "robot": {"ee_at_start": False, "gripper": "open"},
    "rings": [{"color": "red", "position": [0.4, 0.0, 0.02], "on_peg": False}],
    "pegs": [{"color": "red", "position": [0.5, 0.1, 0.0]}],
}


class NotServed(LookupError):
    """The backend exists but this instance does not serve it."""


class BackendWorker:
    """One thread that runs one backend's decisions in the order they arrive.

    Parameters
    ----------
    name : str
    backend : ReasoningBackend
    """

    def __init__(self, name: str, backend: ReasoningBackend) -> None:
        self.name = name
        self.backend = backend
        self._jobs: queue.SimpleQueue[tuple[Future, Observation] | None] = queue.SimpleQueue()
        self._running: Future | None = None
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name=f"decide-{name}", daemon=True)
        self._thread.start()

    def submit(self, observation: Observation) -> Future:
        """Queue a decision; the future holds the Decision (or the backend's error)."""
        future: Future = Future()
        self._jobs.put((future, observation))
        return future

    def abandon(self, future: Future) -> None:
        """Give up ``future``: cancel it while queued, interrupt it while running."""
        with self._lock:
            if not future.cancel() and self._running is future:
                self.backend.interrupt()

    def stop(self) -> None:
        """Let the thread finish the running decision and exit."""
        self._jobs.put(None)

    def _run(self) -> None:
        while (job := self._jobs.get()) is not None:
            future, observation = job
            with self._lock:
                if not future.set_running_or_notify_cancel():
                    continue  # abandoned while queued
                self._running = future
            try:
                decision = self.backend.decide(observation)
            except BaseException as exc:  # handed to the waiting request
                outcome: tuple[Decision | None, BaseException | None] = (None, exc)
            else:
                outcome = (decision, None)
            with self._lock:
                self._running = None
            decision, error = outcome
            if error is not None:
                future.set_exception(error)
            else:
                future.set_result(decision)


class Reasoners:
    """The served backends, one decision thread each, and the decision deadline.

    Parameters
    ----------
    names : iterable of str
        Backends to serve (keys of ``knowledge.backends.BACKENDS``).
    timeout : float
        Deadline of one decision, seconds, queueing included.
    options : callable, optional
        ``options(name) -> dict`` of keyword options for the factory.
    factory : callable, optional
        ``factory(name, **options) -> ReasoningBackend``; default ``create_backend``.
    """

    def __init__(
        self,
        names: Iterable[str],
        timeout: float,
        *,
        options: Callable[[str], dict] | None = None,
        factory: BackendFactory = create_backend,
    ) -> None:
        if timeout <= 0:
            raise ValueError(f"timeout must be positive, got {timeout!r}")
        self.names = tuple(names)
        self.timeout = float(timeout)
        self._options = options or (lambda name: {})
        self._factory = factory
        self._workers: dict[str, BackendWorker] = {}
        self._errors: dict[str, BackendUnavailable] = {}
        self._lock = threading.Lock()

    def start(self) -> None:
        """Build every backend (errors are kept and reported per backend)."""
        with self._lock:
            for name in self.names:
                if name in self._workers or name in self._errors:
                    continue
                started = time.perf_counter()
                try:
                    backend = self._factory(name, **self._options(name))
                except BackendUnavailable as exc:
                    logger.warning("backend %s unavailable: %s", name, exc)
                    self._errors[name] = exc
                except Exception as exc:  # a broken backend must not take the others down
                    logger.exception("backend %s failed to start", name)
                    self._errors[name] = BackendUnavailable(
                        f"backend {name!r} failed to start: {type(exc).__name__}: {exc}"
                    )
                else:
                    self._workers[name] = BackendWorker(name, backend)
                    logger.info(
                        "backend %s ready",
                        name,
                        extra={"startup_ms": round(1e3 * (time.perf_counter() - started), 1)},
                    )

    def close(self) -> None:
        """Stop the decision threads and close the backends."""
        with self._lock:
            workers, self._workers = self._workers, {}
            self._errors.clear()
        for worker in workers.values():
            worker.stop()
            worker.backend.close()

    def worker(self, name: str) -> BackendWorker:
        """The worker of backend ``name``; ``NotServed`` or ``BackendUnavailable`` otherwise."""
        if name not in self.names:
            raise NotServed(f"backend {name!r} is not served here; served: {list(self.names)}")
        if name not in self._workers and name not in self._errors:
            self.start()
        if name in self._errors:
            raise self._errors[name]
        return self._workers[name]

    def get(self, name: str) -> ReasoningBackend:
        """The backend ``name`` (see ``worker``)."""
        return self.worker(name).backend

    def decide(self, name: str, observation: Observation) -> Decision:
        """Backend ``name``'s decision within the deadline; blocks the calling thread."""
        worker = self.worker(name)
        future = worker.submit(observation)
        try:
            return future.result(timeout=self.timeout)
        except FutureTimeout:
            worker.abandon(future)
            raise self._timeout(name) from None

    async def decide_async(self, name: str, observation: Observation) -> Decision:
        """``decide`` for the event loop: awaits, holds no thread."""
        worker = await self._worker_async(name)
        future = worker.submit(observation)
        try:
            async with asyncio.timeout(self.timeout) as deadline:
                return await asyncio.wrap_future(future)
        except TimeoutError:
            if not deadline.expired():
                raise  # the backend's own error (DecisionTimeout is a TimeoutError)
            worker.abandon(future)
            raise self._timeout(name) from None

    async def decide_all_async(self, observation: Observation) -> dict[str, Decision]:
        """Every served backend's decision, in parallel, within one deadline."""
        workers = {name: await self._worker_async(name) for name in self.names}
        return await self._gather(workers, observation)

    async def _worker_async(self, name: str) -> BackendWorker:
        if name in self._workers:
            return self._workers[name]
        # Building a backend (a JVM) must not stall the event loop.
        return await asyncio.to_thread(self.worker, name)

    async def _gather(
        self, workers: dict[str, BackendWorker], observation: Observation
    ) -> dict[str, Decision]:
        futures = {name: worker.submit(observation) for name, worker in workers.items()}
        waiting = {name: asyncio.wrap_future(future) for name, future in futures.items()}
        _, pending = await asyncio.wait(waiting.values(), timeout=self.timeout)
        late = [name for name in futures if waiting[name] in pending]
        for name in late:
            workers[name].abandon(futures[name])
        if late:
            raise self._timeout(late[0])
        return {name: waiting[name].result() for name in futures}

    def _timeout(self, name: str) -> DecisionTimeout:
        """The error of a missed deadline; ``.backend`` names the backend."""
        logger.warning("backend %s missed the %.3g s deadline", name, self.timeout)
        error = DecisionTimeout(f"backend {name} did not decide within {self.timeout:g} s")
        error.backend = name
        return error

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
