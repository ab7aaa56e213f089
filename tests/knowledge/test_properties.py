"""Property: on any observation, the decision's preconditions hold or it is rejected."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pegring import checker, scenarios, space

from knowledge.types import InconsistentObservation, Observation

COLORS = ("red", "green", "blue", "cyan", "gold")
coordinate = st.floats(-0.7, 0.7, allow_nan=False).map(lambda v: round(v, 4))
vector = st.tuples(coordinate, coordinate, st.floats(0.0, 0.2).map(lambda v: round(v, 4))).map(list)
color = st.sampled_from(COLORS)


@st.composite
def observations(draw) -> dict:
    rings = [
        {
            "color": c,
            "position": draw(vector),
            "grasp_point": draw(vector),
            "on_peg": draw(st.booleans()),
        }
        for c in draw(st.lists(color, min_size=0, max_size=5))
    ]
    pegs = [
        {"color": c, "position": draw(vector), "height": draw(st.none() | st.floats(0.02, 0.2))}
        for c in draw(st.lists(color, max_size=6))
    ]
    name = draw(st.sampled_from((None, *space.EXECUTED)))
    last = None
    if name is not None:
        ring = draw(color) if name in space.RING_ACTIONS else None
        last = {"name": name, "ring": ring, "status": draw(st.sampled_from(space.STATUSES))}
    return {
        "robot": {
            "ee_at_start": draw(st.booleans()),
            "gripper": draw(st.sampled_from(("open", "closed"))),
        },
        "rings": rings,
        "pegs": pegs,
        "sequence": draw(st.none() | st.lists(color, max_size=5)),
        "tracking": draw(st.none() | st.booleans()),
        "last_action": last,
    }


def consistent(data: dict) -> dict:
    """Mostly consistent: a peg per ring, the rings' permutation as sequence."""
    colors = list(dict.fromkeys(r["color"] for r in data["rings"]))
    rings = [next(r for r in data["rings"] if r["color"] == c) for c in colors]
    pegs = [scenarios.peg(c, (0.6, 0.1 * i, 0.0)) for i, c in enumerate(colors)]
    last = data["last_action"]
    if last is not None and last["ring"] is not None and colors:
        last = {**last, "ring": colors[COLORS.index(last["ring"]) % len(colors)]}
    sequence = None if data["sequence"] is None else list(reversed(colors))
    return {**data, "rings": rings, "pegs": pegs, "sequence": sequence, "last_action": last}


def decide_or_reject(backend, data: dict) -> None:
    obs = Observation.from_json(data)
    try:
        decision = backend.decide(obs)
    except InconsistentObservation as exc:
        assert list(exc.conflicts) == checker.observation_conflicts(obs)
        assert exc.conflicts
        return
    assert checker.observation_conflicts(obs) == []
    assert checker.check_decision(obs, decision) == []


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=observations())
def test_any_observation_is_decided_validly_or_rejected(backend, data):
    decide_or_reject(backend, data)


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=observations().map(consistent))
def test_consistent_observations_get_valid_decisions(backend, data):
    decide_or_reject(backend, data)
