"""The backends one service instance serves, each decision run under a deadline.

``Reasoners`` builds the configured backends once (a warm JVM, a clingo
program) and runs each backend's decisions one at a time, so ``interrupt()``,
which names no call, only ever hits the decision whose deadline passed. A
backend is served in one of two ways:

- On its own decision thread (``BackendWorker``), fed by a queue: for a
  backend whose decisions are slow (owl: Pellet in a JVM, milliseconds to
  seconds). A caller waits at most until the deadline: a decision still queued
  then is cancelled, a running one is interrupted (the backend abandons it), and
  the call raises ``DecisionTimeout`` at once either way, so a backend that
  ignores the interrupt costs only its own requests.
- Inline (``InlineBackend``), in the calling thread, the event loop included:
  for a backend whose decisions are fast and bounded (asp: about 1 ms of CPU
  at 3 rings, tens of ms at the 64 rings an observation may have), where
  handing the decision to another thread and back costs as much CPU as the
  decision itself (each hand-off wakes a thread, often on the other core). One
  ``Watchdog`` thread interrupts an inline decision when its deadline passes;
  it sleeps until the earliest deadline that can pass, so it wakes at most once
  per deadline period, never once per decision. The call raises
  ``DecisionTimeout`` when the backend has stopped, so only a backend that
  stops promptly when interrupted may be inline (clingo's solve does; its
  grounding, which an interrupt does not stop, is bounded by the 64 rings).

``decide`` blocks (for the session routes, which run on FastAPI's thread pool);
``decide_async`` and ``decide_all_async`` are for the event loop, so
``/v1/decide`` and ``/v1/compare`` cost no request thread: they await a
threaded backend's decision and run an inline backend's on the loop (or, while
a thread of the pool holds or waits for its turn, wait for the turn on a
thread, never on the loop).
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
from knowledge.tasks import get_task
from knowledge.types import DEFAULT_TASK, BackendUnavailable, Decision, DecisionTimeout, Observation

logger = logging.getLogger(__name__)

BackendFactory = Callable[..., ReasoningBackend]

#: Backends served inline by default: clingo decides in about a millisecond.
INLINE_BACKENDS = ("asp",)



class NotServed(LookupError):
    """The backend exists but this instance does not serve it."""


class DeadlineMissed(Exception):
    """An inline decision did not end before its deadline (it waited or was interrupted)."""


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


class InlineBackend:
    """One backend's decisions run in the calling threads, one at a time.

    A decision holds the backend's turn while it runs; ``deadline`` values are
    ``time.monotonic()`` seconds. The ``watchdog`` interrupts the running
    decision once its deadline has passed (``interrupt_if_late``).

    Parameters
    ----------
    name : str
    backend : ReasoningBackend
    watchdog : Watchdog
    """

    def __init__(self, name: str, backend: ReasoningBackend, watchdog: Watchdog) -> None:
        self.name = name
        self.backend = backend
        self._watchdog = watchdog
        self._turn = threading.Lock()
        # Guards the running decision's deadline against the watchdog's interrupt.
        self._state = threading.Lock()
        self._deadline: float | None = None
        self._interrupted = False
        self._waiting = 0

    def decide(
        self, observation: Observation, deadline: float, *, wait: bool = True
    ) -> Decision | None:
        """The backend's decision, made in this thread.

        With ``wait`` false the call does not wait for its turn: it returns None
        when another decision runs or a thread waits for its turn (the event
        loop, which must not block, then waits on a thread). Raises
        ``DeadlineMissed`` when the deadline passes before the turn comes or
        before the decision ends; the backend's own errors otherwise.
        """
        if not self._take_turn(deadline, wait):
            return None
        try:
            with self._state:
                self._deadline, self._interrupted = deadline, False
            self._watchdog.started(deadline)
            try:
                decision = self.backend.decide(observation)
            except BaseException:
                if self._finish():
                    raise DeadlineMissed from None
                raise
            if self._finish():
                raise DeadlineMissed
            return decision
        finally:
            self._turn.release()

    def interrupt_if_late(self, now: float) -> float | None:
        """Interrupt the running decision if its deadline passed; else that deadline."""
        with self._state:
            if self._deadline is None or self._interrupted:
                return None
            if now < self._deadline:
                return self._deadline
            self._interrupted = True
            self.backend.interrupt()
            return None

    def _take_turn(self, deadline: float, wait: bool) -> bool:
        if not wait:  # first come first served: threads already waiting go first
            return self._waiting == 0 and self._turn.acquire(blocking=False)
        with self._state:
            self._waiting += 1
        try:
            if not self._turn.acquire(timeout=max(0.0, deadline - time.monotonic())):
                raise DeadlineMissed
        finally:
            with self._state:
                self._waiting -= 1
        return True

    def _finish(self) -> bool:
        """End the running decision; True when it missed its deadline."""
        with self._state:
            late = self._interrupted or time.monotonic() >= self._deadline
            self._deadline = None
        return late


class Watchdog:
    """One thread that interrupts the inline decisions whose deadline passed.

    It sleeps until the earliest deadline of a running decision, or for one
    ``period`` (the decision timeout) when none runs: a decision that starts
    later has a later deadline. Only a decision whose deadline is earlier than
    the planned wake-up (one that waited long for its turn) wakes it early.

    Parameters
    ----------
    period : float
        Seconds; the decision timeout.
    """

    def __init__(self, period: float) -> None:
        self.period = period
        self._backends: list[InlineBackend] = []
        self._lock = threading.Lock()
        self._wake_at = float("inf")
        self._wake = threading.Event()
        self._stopped = False
        self._thread: threading.Thread | None = None

    def watch(self, backend: InlineBackend) -> None:
        """Watch ``backend``'s decisions (starts the thread on first use)."""
        with self._lock:
            self._backends.append(backend)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="watchdog", daemon=True)
                self._thread.start()

    def started(self, deadline: float) -> None:
        """A decision with ``deadline`` started; wake up earlier if it needs."""
        with self._lock:
            if deadline < self._wake_at:
                self._wake.set()

    def stop(self) -> None:
        """End the thread."""
        with self._lock:
            self._stopped = True
            self._wake.set()

    def _run(self) -> None:
        while True:
            with self._lock:
                if self._stopped:
                    return
                now = time.monotonic()
                wake_at = now + self.period
                for backend in self._backends:
                    deadline = backend.interrupt_if_late(now)
                    if deadline is not None:
                        wake_at = min(wake_at, deadline)
                self._wake_at = wake_at
                self._wake.clear()
            self._wake.wait(wake_at - now)


Served = BackendWorker | InlineBackend


class Reasoners:
    """The served backends, each on its own thread or inline, and the decision deadline.

    Parameters
    ----------
    names : iterable of str
        Backends to serve (keys of ``knowledge.backends.BACKENDS``).
    timeout : float
        Deadline of one decision, seconds, queueing included.
    inline : iterable of str, optional
        Backends (among ``names``) decided in the calling thread; the others get a
        thread each. Default ``INLINE_BACKENDS``.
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
        inline: Iterable[str] = INLINE_BACKENDS,
        options: Callable[[str], dict] | None = None,
        factory: BackendFactory = create_backend,
    ) -> None:
        if not 0 < timeout <= threading.TIMEOUT_MAX:
            raise ValueError(
                f"timeout must be positive and at most {threading.TIMEOUT_MAX:g} s, got {timeout!r}"
            )
        self.names = tuple(names)
        self.timeout = float(timeout)
        self.inline = frozenset(inline) & frozenset(self.names)
        self._options = options or (lambda name: {})
        self._factory = factory
        self._served: dict[str, Served] = {}
        self._errors: dict[str, BackendUnavailable] = {}
        self._watchdog = Watchdog(self.timeout)
        self._lock = threading.Lock()

    def start(self) -> None:
        """Build every backend (errors are kept and reported per backend)."""
        with self._lock:
            for name in self.names:
                if name in self._served or name in self._errors:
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
                    self._served[name] = self._serve(name, backend)
                    logger.info(
                        "backend %s ready",
                        name,
                        extra={
                            "startup_ms": round(1e3 * (time.perf_counter() - started), 1),
                            "inline": name in self.inline,
                        },
                    )

    def _serve(self, name: str, backend: ReasoningBackend) -> Served:
        if name not in self.inline:
            return BackendWorker(name, backend)
        served = InlineBackend(name, backend, self._watchdog)
        self._watchdog.watch(served)
        return served

    def close(self) -> None:
        """Stop the decision and watchdog threads and close the backends."""
        with self._lock:
            served, self._served = self._served, {}
            self._errors.clear()
            watchdog, self._watchdog = self._watchdog, Watchdog(self.timeout)
        watchdog.stop()
        for one in served.values():
            if isinstance(one, BackendWorker):
                one.stop()
            one.backend.close()

    def served(self, name: str) -> Served:
        """How backend ``name`` is served; ``NotServed`` or ``BackendUnavailable`` otherwise."""
        if name not in self.names:
            raise NotServed(f"backend {name!r} is not served here; served: {list(self.names)}")
        if name not in self._served and name not in self._errors:
            self.start()
        if name in self._errors:
            raise self._errors[name]
        return self._served[name]

    def get(self, name: str) -> ReasoningBackend:
        """The backend ``name`` (see ``served``)."""
        return self.served(name).backend

    def decide(self, name: str, observation: Observation) -> Decision:
        """Backend ``name``'s decision within the deadline; blocks the calling thread."""
        served = self.served(name)
        if isinstance(served, InlineBackend):
            return self._inline(served, observation, time.monotonic() + self.timeout)
        future = served.submit(observation)
        try:
            return future.result(timeout=self.timeout)
        except FutureTimeout:
            served.abandon(future)
            raise self._timeout(name) from None

    async def decide_async(self, name: str, observation: Observation) -> Decision:
        """``decide`` for the event loop: holds no thread (see the module docstring)."""
        served = await self._served_async(name)
        if isinstance(served, InlineBackend):
            return await self._inline_async(served, observation, time.monotonic() + self.timeout)
        future = served.submit(observation)
        try:
            async with asyncio.timeout(self.timeout) as deadline:
                return await asyncio.wrap_future(future)
        except TimeoutError:
            if not deadline.expired():
                raise  # the backend's own error (DecisionTimeout is a TimeoutError)
            served.abandon(future)
            raise self._timeout(name) from None

    async def decide_all_async(self, observation: Observation) -> dict[str, Decision]:
        """Every served backend's decision, within one deadline.

        The threaded backends decide in parallel with the inline ones.
        """
        served = {name: await self._served_async(name) for name in self.names}
        deadline = time.monotonic() + self.timeout
        threaded = {n: s for n, s in served.items() if isinstance(s, BackendWorker)}
        futures = {name: worker.submit(observation) for name, worker in threaded.items()}
        decisions: dict[str, Decision] = {}
        try:
            for name, one in served.items():
                if isinstance(one, InlineBackend):
                    decisions[name] = await self._inline_async(one, observation, deadline)
        except BaseException:
            for name, future in futures.items():
                threaded[name].abandon(future)
            raise
        if futures:
            waiting = {name: asyncio.wrap_future(future) for name, future in futures.items()}
            left = max(0.0, deadline - time.monotonic())
            _, pending = await asyncio.wait(waiting.values(), timeout=left)
            late = [name for name in futures if waiting[name] in pending]
            for name in late:
                threaded[name].abandon(futures[name])
            if late:
                raise self._timeout(late[0])
            decisions.update({name: waiting[name].result() for name in futures})
        return {name: decisions[name] for name in self.names}

    async def _served_async(self, name: str) -> Served:
        if name in self._served:
            return self._served[name]
        # Building a backend (a JVM) must not stall the event loop.
        return await asyncio.to_thread(self.served, name)

    def _inline(self, served: InlineBackend, observation: Observation, deadline: float) -> Decision:
        try:
            return served.decide(observation, deadline)
        except DeadlineMissed:
            raise self._timeout(served.name) from None

    async def _inline_async(
        self, served: InlineBackend, observation: Observation, deadline: float
    ) -> Decision:
        try:
            decision = served.decide(observation, deadline, wait=False)
        except DeadlineMissed:
            raise self._timeout(served.name) from None
        if decision is None:  # not the loop's turn: wait for it on a thread
            decision = await asyncio.to_thread(self._inline, served, observation, deadline)
        return decision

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
        """Per backend: None when it decided the probe in time, else the reason. The probe
        is the first step of the default task's first scripted episode."""
        step = get_task(DEFAULT_TASK).module("scenarios").episodes()[0].steps[0]
        reasons: dict[str, str | None] = {}
        for name in self.names:
            try:
                decision = self.decide(name, step.observation)
            except Exception as exc:  # any failure means "not ready", with its reason
                reasons[name] = f"{type(exc).__name__}: {exc}"
            else:
                ok = decision.action == step.action
                reasons[name] = None if ok else f"probe decided {decision.action}, not {step.action}"
        return reasons
