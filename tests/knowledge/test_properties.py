"""Property: on any observation, the decision's preconditions hold or it is rejected."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from knowledge.checker import check_decision, observation_conflicts
from knowledge.types import (
    EXECUTED_ACTIONS,
    RING_ACTIONS,
    STATUSES,
    InconsistentObservation,
    LastAction,
    Observation,
    Peg,
    Ring,
    Robot,
)

COLORS = ("red", "green", "blue", "cyan", "gold")
coordinate = st.floats(-0.7, 0.7, allow_nan=False).map(lambda v: round(v, 4))
vector = st.tuples(coordinate, coordinate, st.floats(0.0, 0.2).map(lambda v: round(v, 4)))
color = st.sampled_from(COLORS)


@st.composite
def observations(draw) -> Observation:
    rings = tuple(
        Ring(c, draw(vector), draw(vector), draw(st.booleans()))
        for c in draw(st.lists(color, min_size=0, max_size=5))
    )
    pegs = tuple(
        Peg(c, draw(vector), draw(st.none() | st.floats(0.02, 0.2)))
        for c in draw(st.lists(color, max_size=6))
    )
    name = draw(st.sampled_from((None, *EXECUTED_ACTIONS)))
    last = None
    if name is not None:
        ring = draw(color) if name in RING_ACTIONS else None
        last = LastAction(name, ring, draw(st.sampled_from(STATUSES)))
    sequence = draw(st.none() | st.lists(color, max_size=5).map(tuple))
    return Observation(
        Robot(draw(st.booleans()), draw(st.sampled_from(("open", "closed")))),
        rings,
        pegs,
        sequence,
        draw(st.none() | st.booleans()),
        last,
    )


def consistent(observations_strategy):
    """Mostly consistent observations: a peg per ring, the rings' permutation as sequence."""

    def fix(obs: Observation) -> Observation:
        colors = list(dict.fromkeys(r.color for r in obs.rings))
        rings = tuple(next(r for r in obs.rings if r.color == c) for c in colors)
        pegs = tuple(Peg(c, (0.6, 0.1 * i, 0.0), 0.1) for i, c in enumerate(colors))
        last = obs.last_action
        if last is not None and last.ring is not None and colors:
            last = LastAction(last.name, colors[COLORS.index(last.ring) % len(colors)], last.status)
        sequence = None if obs.sequence is None else tuple(reversed(colors))
        return Observation(obs.robot, rings, pegs, sequence, obs.tracking, last)

    return observations_strategy.map(fix)


def decide_or_reject(backend, obs: Observation) -> None:
    try:
        decision = backend.decide(obs)
    except InconsistentObservation as exc:
        assert list(exc.conflicts) == observation_conflicts(obs)
        assert exc.conflicts
        return
    assert observation_conflicts(obs) == []
    assert check_decision(obs, decision) == []


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(obs=observations())
def test_any_observation_is_decided_validly_or_rejected(backend, obs):
    decide_or_reject(backend, obs)


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(obs=consistent(observations()))
def test_consistent_observations_get_valid_decisions(backend, obs):
    decide_or_reject(backend, obs)
