"""The backends one service instance serves, each decision under a deadline.

``Reasoners`` builds the configured backends once (a warm JVM, a clingo program) and
gives every decision a deadline, the decision timeout from now, which it passes into
the backend's own seam, ``decide(observation, deadline=...)``: the backend stops by
itself when the deadline passes (clingo cancels its solve, Pellet times out) and raises
``DecisionTimeout``, so nothing here ever interrupts a decision. A backend decides one
observation at a time (clingo Controls and the warm Pellet session are not
thread-safe), in one of two places (``ServedBackend``):

- On its own decision thread, for a backend whose decisions are slow (owl: Pellet in a
  JVM, milliseconds to seconds). A caller waits for the decision until the deadline at
  most: a decision still queued then is cancelled and never runs, so a request that
  waited too long for its turn is answered 503 without the backend deciding it; a
  running one stops itself. A backend that overran its deadline would cost only its own
  requests.
- Inline, in the calling thread, the event loop included, for a backend whose decisions
  are fast (asp: about 1 ms of CPU at 3 rings, tens of ms at the 64 rings an observation
  may have), where handing the decision to another thread and back costs as much CPU as
  the decision itself (each hand-off wakes a thread, often on the other core). Deciding
  on the loop is safe because the call returns by its deadline: clingo's solve stops at
  it, and grounding, which nothing stops, is bounded by the 64 rings. The backend's turn
  is a lock: the loop takes it only when it is free and no thread waits for it, and
  otherwise waits for its turn on a thread, as the session routes (on FastAPI's thread
  pool) do, at most until the deadline.

``decide`` blocks (for the session routes and ``/ready``); ``decide_async`` and
``decide_all_async`` are for the event loop, so ``/v1/decide`` and ``/v1/compare`` cost
no request thread.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager

from knowledge.backends import ReasoningBackend, create_backend
from knowledge.tasks import get_task
from knowledge.types import DEFAULT_TASK, BackendUnavailable, Decision, DecisionTimeout, Observation

logger = logging.getLogger(__name__)

BackendFactory = Callable[..., ReasoningBackend]

#: Backends served inline by default: clingo decides in about a millisecond.
INLINE_BACKENDS = ("asp",)


class NotServed(LookupError):
    """The backend exists but this instance does not serve it."""


def _left(deadline: float) -> float:
    return max(0.0, deadline - time.monotonic())


class ServedBackend:
    """One backend's decisions, one at a time, on its own thread or inline.

    ``deadline`` values are ``time.monotonic()`` seconds. Every method raises
    ``DecisionTimeout`` when the deadline passes before the decision ends (waiting
    for its turn included), and the backend's own errors otherwise.

    Parameters
    ----------
    name : str
    backend : ReasoningBackend
    inline : bool
        Decide in the calling thread instead of the backend's own (module docstring).
    """

    def __init__(self, name: str, backend: ReasoningBackend, inline: bool) -> None:
        self.name = name
        self.backend = backend
        self.inline = inline
        # Inline: the turn, held by the running decision; threads waiting for it go first.
        self._turn = threading.Lock()
        self._waiting = 0
        self._waiting_lock = threading.Lock()
        # Threaded: one thread, so its decisions run one at a time, in arrival order.
        self._thread = (
            None if inline else ThreadPoolExecutor(1, thread_name_prefix=f"decide-{name}")
        )

    def submit(self, observation: Observation, deadline: float) -> Future:
        """Queue a decision on the backend's thread; the future holds the Decision."""
        return self._thread.submit(self.backend.decide, observation, deadline=deadline)

    def decide(self, observation: Observation, deadline: float) -> Decision:
        """The decision; blocks the calling thread, which must not be the event loop."""
        if not self.inline:
            future = self.submit(observation, deadline)
            try:
                return future.result(timeout=_left(deadline))
            except TimeoutError:  # the wait's, or the backend's DecisionTimeout
                future.cancel()
                raise DecisionTimeout from None
        with self._waiting_lock:
            self._waiting += 1
        try:
            if not self._turn.acquire(timeout=_left(deadline)):
                raise DecisionTimeout
        finally:
            with self._waiting_lock:
                self._waiting -= 1
        try:
            return self._inline(observation, deadline)
        finally:
            self._turn.release()

    async def decide_async(self, observation: Observation, deadline: float) -> Decision:
        """The decision, for the event loop: on the loop when inline and the turn is free."""
        if not self.inline:
            return await self.result(self.submit(observation, deadline), deadline)
        # First come, first served: threads already waiting for the turn go first.
        if self._waiting == 0 and self._turn.acquire(blocking=False):
            try:
                return self._inline(observation, deadline)
            finally:
                self._turn.release()
        return await asyncio.to_thread(self.decide, observation, deadline)

    def _inline(self, observation: Observation, deadline: float) -> Decision:
        decision = self.backend.decide(observation, deadline=deadline)
        if time.monotonic() > deadline:  # late, as a threaded caller would have given up
            raise DecisionTimeout
        return decision

    @staticmethod
    async def result(future: Future, deadline: float) -> Decision:
        """Await a submitted decision until ``deadline``; a queued one is cancelled then."""
        try:
            return await asyncio.wait_for(asyncio.wrap_future(future), _left(deadline))
        except TimeoutError:  # the wait's, or the backend's DecisionTimeout
            future.cancel()
            raise DecisionTimeout from None

    def close(self) -> None:
        """Stop the decision thread (after its running decision) and close the backend."""
        if self._thread is not None:
            self._thread.shutdown(wait=False, cancel_futures=True)
        self.backend.close()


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
        self._served: dict[str, ServedBackend] = {}
        self._errors: dict[str, BackendUnavailable] = {}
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
                    self._served[name] = ServedBackend(name, backend, name in self.inline)
                    logger.info(
                        "backend %s ready",
                        name,
                        extra={
                            "startup_ms": round(1e3 * (time.perf_counter() - started), 1),
                            "inline": name in self.inline,
                        },
                    )

    def close(self) -> None:
        """Stop the decision threads and close the backends."""
        with self._lock:
            served, self._served = self._served, {}
            self._errors.clear()
        for one in served.values():
            one.close()

    def served(self, name: str) -> ServedBackend:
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
        with self._missed(name):
            return served.decide(observation, self._deadline())

    async def decide_async(self, name: str, observation: Observation) -> Decision:
        """``decide`` for the event loop: holds no thread (see the module docstring)."""
        served = await self._served_async(name)
        with self._missed(name):
            return await served.decide_async(observation, self._deadline())

    async def decide_all_async(self, observation: Observation) -> dict[str, Decision]:
        """Every served backend's decision, within one deadline.

        The threaded backends decide in parallel with the inline ones.
        """
        served = {name: await self._served_async(name) for name in self.names}
        deadline = self._deadline()
        threaded = {
            n: one.submit(observation, deadline) for n, one in served.items() if not one.inline
        }
        decisions: dict[str, Decision] = {}
        try:
            for name, one in served.items():
                with self._missed(name):
                    if one.inline:
                        decisions[name] = await one.decide_async(observation, deadline)
                    else:
                        decisions[name] = await ServedBackend.result(threaded[name], deadline)
        finally:
            for future in threaded.values():
                future.cancel()  # those still queued after an error never run
        return decisions

    async def _served_async(self, name: str) -> ServedBackend:
        if name in self._served:
            return self._served[name]
        # Building a backend (a JVM) must not stall the event loop.
        return await asyncio.to_thread(self.served, name)

    def _deadline(self) -> float:
        return time.monotonic() + self.timeout

    @contextmanager
    def _missed(self, name: str) -> Iterator[None]:
        """A missed deadline leaves as a ``DecisionTimeout`` whose ``.backend`` is ``name``."""
        try:
            yield
        except DecisionTimeout:
            logger.warning("backend %s missed the %.3g s deadline", name, self.timeout)
            error = DecisionTimeout(f"backend {name} did not decide within {self.timeout:g} s")
            error.backend = name
            raise error from None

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
                reasons[name] = (
                    None if ok else f"probe decided {decision.action}, not {step.action}"
                )
        return reasons
