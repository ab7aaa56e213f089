"""What a session adds to a stateless decision: the fixed ring order and a retry budget.

Pure functions over plain values, so the session route only reads the stored
state, calls them around the backend's decision, and writes the new state.

- Ring order: the session keeps the order of its first decision that used one
  (``Decision.order``, R1's classification) or the ``sequence`` it was created
  with, and injects it into every later observation that names none.
- Retry budget: a *failed outcome* is an observation whose ``last_action`` is
  ``failed`` after one that did not report that same failure (a worker posting
  the same failed snapshot twice counts once). After ``budget`` consecutive
  failed outcomes of one action on one ring, a decision that would retry that
  action on that ring becomes ``hold`` until an observation shows progress: an
  action done, another action started, or one more ring on its peg.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

from knowledge.types import Decision, Observation


@dataclass(frozen=True)
class RetryState:
    """The failure streak of one session."""

    action: str | None = None
    ring: str | None = None
    failures: int = 0
    failure_reported: bool = False  # the latest observation reported this failure
    rings_on_peg: int = 0

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RetryState:
        return cls(**data)


def with_session_order(observation: Observation, order: list[str] | None) -> Observation:
    """``observation`` with the session's ring order, unless it names its own."""
    if observation.sequence is not None or order is None:
        return observation
    return observation.with_sequence(order)


def fixed_order(order: list[str] | None, decision: Decision) -> list[str] | None:
    """The session's order after ``decision``: kept once fixed, else the decision's."""
    if order is not None or decision.order is None:
        return order
    return list(decision.order)


def next_retry_state(state: RetryState, observation: Observation) -> RetryState:
    """Count the failed outcome ``observation`` reports, or reset on progress."""
    on_peg = sum(ring.on_peg for ring in observation.rings)
    last = observation.last_action
    if last is None or on_peg > state.rings_on_peg or last.status == "done":
        return RetryState(rings_on_peg=on_peg)
    same_action = (last.name, last.ring) == (state.action, state.ring)
    if last.status == "running":
        if same_action:  # the retry is under way
            return replace(state, failure_reported=False, rings_on_peg=on_peg)
        return RetryState(rings_on_peg=on_peg)
    if same_action and state.failure_reported:  # the same failure, posted again
        return replace(state, rings_on_peg=on_peg)
    failures = state.failures + 1 if same_action else 1
    return RetryState(last.name, last.ring, failures, True, on_peg)


def apply_retry_budget(decision: Decision, state: RetryState, budget: int) -> Decision:
    """``hold`` instead of retrying an action that failed ``budget`` times in a row."""
    retrying = (decision.action, decision.ring) == (state.action, state.ring)
    if state.failures < budget or not retrying:
        return decision
    target = f"{state.action}({state.ring})" if state.ring else str(state.action)
    return replace(
        decision,
        action="hold",
        ring=None,
        peg=None,
        target=None,
        obstacle_radius=None,
        rule="hold",
        because=(
            f"retry budget: {target} failed {state.failures} consecutive times (budget {budget})",
            f"{decision.rule} would retry {target}; holding until an observation shows progress",
        ),
    )
