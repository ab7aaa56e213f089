"""Exhaustive differential test: asp and owl on every 3-ring observation, checked independently."""

from __future__ import annotations

import pytest

from knowledge.checker import check_decision, observation_conflicts
from knowledge.scenarios import exhaustive_observations
from knowledge.types import Decision, InconsistentObservation

EXPECTED_STATES = 2 * 2 * 3 * 34 * 8 * 2


def outcome(backend, observation) -> Decision | tuple[str, ...]:
    """The decision, or the conflicts when the observation is rejected."""
    try:
        return backend.decide(observation)
    except InconsistentObservation as exc:
        return exc.conflicts


@pytest.fixture(scope="module")
def asp_outcomes(asp_backend):
    return [(obs, outcome(asp_backend, obs)) for obs in exhaustive_observations()]


def test_asp_decisions_pass_the_independent_checker(asp_outcomes, capsys):
    assert len(asp_outcomes) == EXPECTED_STATES
    rejected = 0
    for obs, result in asp_outcomes:
        if isinstance(result, tuple):
            rejected += 1
            assert list(result) == observation_conflicts(obs)
        else:
            assert check_decision(obs, result) == [], (obs, result)
    with capsys.disabled():
        print(f"\nasp: {len(asp_outcomes)} states checked, {rejected} rejected as inconsistent")
    actions = {r.action for _, r in asp_outcomes if isinstance(r, Decision)}
    assert actions == {"move_to_start", "move_and_grasp", "carry_and_leave", "drop", "end", "hold"}


def test_owl_agrees_with_asp_on_every_state(asp_outcomes, owl_backend, capsys):
    disagreements = []
    for obs, expected in asp_outcomes:
        got = outcome(owl_backend, obs)
        if isinstance(expected, tuple) or isinstance(got, tuple):
            same = got == expected
        else:
            same = (got.action, got.ring, got.peg) == (expected.action, expected.ring, expected.peg)
            same = same and got.same_choice(expected) and got.order == expected.order
            same = same and check_decision(obs, got) == []
        if not same:
            disagreements.append((obs.to_json(), expected, got))
    with capsys.disabled():
        print(f"\nasp vs owl: {len(asp_outcomes)} states compared, {len(disagreements)} disagree")
    assert disagreements == [], disagreements[:3]
