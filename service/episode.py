"""What a session adds to a stateless decision: the fixed ring order and a retry budget.

Pure functions over plain values, so the session route only reads the stored
state, calls them around the backend's decision, and writes the new state.

- Ring order: the session keeps the order of its first decision that used one
  (``Decision.order``, R1's classification) or the ``sequence`` it was created
  with, and injects it into every later observation that names none.
- Retry budget: a *failed outcome* is an observation whose ``last_action`` is
  ``failed`` after one that did not report that same failure (a worker posting
  the same failed snapshot twice counts once). After ``budget`` consecutive
  failed outcomes of one action with the same references (peg-and-ring: on one
  ring; ring-transfer: by one arm on one ring), a decision that would retry it
  becomes ``hold`` until an observation shows progress: an action done, another
  action started, or more of the task's progress (peg-and-ring: rings on their
  pegs). A failed report after the session answered the last one with that retry is
  a new failure even if no observation saw the retry running: a retry can fail
  within one control period (no collision-free pose), and each such failure counts.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

from knowledge.tasks import get_task
from knowledge.types import Decision, Observation


@dataclass(frozen=True)
class RetryState:
    """The failure streak of one session: the failing action with its references (the
    last action's ring, arm...), and the task's progress when it was last seen."""

    action: str | None = None
    arguments: tuple[tuple[str, str], ...] = ()
    failures: int = 0
    failure_reported: bool = False  # the latest observation reported this failure
    progress: int = 0

    def to_json(self) -> dict[str, Any]:
        return {**asdict(self), "arguments": dict(self.arguments)}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RetryState:
        data = dict(data)
        if "ring" in data:  # stored by the first wave: one ring, rings on their pegs
            ring = data.pop("ring")
            data["arguments"] = {} if ring is None else {"ring": ring}
            data["progress"] = data.pop("rings_on_peg", 0)
        data["arguments"] = tuple(sorted((data.get("arguments") or {}).items()))
        return cls(**data)


def with_session_order(observation: Observation, order: list[str] | None) -> Observation:
    """``observation`` with the session's order, unless it names its own (or its task has
    no sequence)."""
    vocabulary = get_task(observation.task).vocabulary
    if (
        vocabulary.sequence is None
        or order is None
        or getattr(observation, vocabulary.sequence) is not None
    ):
        return observation
    return observation.with_sequence(order)


def fixed_order(order: list[str] | None, decision: Decision) -> list[str] | None:
    """The session's order after ``decision``: kept once fixed, else the decision's."""
    if order is not None or decision.order is None:
        return order
    return list(decision.order)


def _last_action(observation: Observation):
    vocabulary = get_task(observation.task).vocabulary
    part = vocabulary.last_action
    if part is None:
        return None, ()
    last = getattr(observation, part.name)
    if last is None:
        return None, ()
    references = tuple(
        sorted(
            (f.name, getattr(last, f.name))
            for f in part.fields
            if f.type == "ref" and getattr(last, f.name) is not None
        )
    )
    return last, references


def next_retry_state(state: RetryState, observation: Observation) -> RetryState:
    """Count the failed outcome ``observation`` reports, or reset on progress."""
    progress = get_task(observation.task).vocabulary.progress(observation)
    last, references = _last_action(observation)
    if last is None or progress > state.progress or last.status == "done":
        return RetryState(progress=progress)
    same_action = (last.name, references) == (state.action, state.arguments)
    if last.status == "running":
        if same_action:  # the retry is under way
            return replace(state, failure_reported=False, progress=progress)
        return RetryState(progress=progress)
    if same_action and state.failure_reported:  # the same failure, posted again
        return replace(state, progress=progress)
    failures = state.failures + 1 if same_action else 1
    return RetryState(last.name, references, failures, True, progress)


def _retries(decision: Decision, state: RetryState) -> bool:
    """Whether ``decision`` starts the failing action of ``state`` again."""
    parameters = dict(decision.arguments)
    return decision.action == state.action and all(
        parameters.get(name) == value for name, value in state.arguments
    )


def after_answer(state: RetryState, decision: Decision) -> RetryState:
    """The streak once ``decision`` is the answer: the worker starts a retry it is told to,
    so the next failed report is that retry's outcome, not the same failure again."""
    if state.failure_reported and _retries(decision, state):
        return replace(state, failure_reported=False)
    return state


def apply_retry_budget(decision: Decision, state: RetryState, budget: int) -> Decision:
    """``hold`` instead of retrying an action that failed ``budget`` times in a row."""
    if state.failures < budget or not _retries(decision, state):
        return decision
    values = ",".join(value for _, value in state.arguments)
    target = f"{state.action}({values})" if values else str(state.action)
    return decision.holding(
        (
            f"retry budget: {target} failed {state.failures} consecutive times (budget {budget})",
            f"{decision.rule} would retry {target}; holding until an observation shows progress",
        )
    )
