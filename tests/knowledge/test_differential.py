"""The exhaustive differential on the widened 3-ring space (every state, each of 12 ring
orders): asp decides exactly as the backends of the first wave did (de6ed05: decisions,
rules, ``because`` sentences, conflicts) except in the states where R2's added alternative
(the README's reading: a move_and_grasp of a ring already on its peg goes on with the next
ring) replaces the first wave's hold, and the independent checker accepts every decision;
warm == cold and owl == asp on seeded samples (a cold decision grounds anew, about 13 ms
each: the whole space is 8 minutes; owl's whole space runs in
``surgkb task check knowledge/tasks/peg_and_ring``)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from pegring import TASK, checker, space

from knowledge import harness
from knowledge.asp.backend import AspBackend

REFERENCE = Path(__file__).parent / "data" / "peg_and_ring_de6ed05.sha256"
CHUNK = 256
#: the states of the space where R2's added alternative applies (de6ed05 held in all)
READING_COVERS = 864
OWL_SAMPLE = 300
COLD_SAMPLE = 1000


@pytest.fixture(scope="module")
def states():
    found = harness.space_states(TASK, None)
    assert len(found) == space.EXHAUSTIVE_STATES == 39168
    return found


@pytest.fixture(scope="module")
def asp_outcomes(asp_backend, states):
    return [harness.outcome(asp_backend, s) for s in states]


@pytest.fixture(scope="module")
def covered(states):
    """Per state, whether R2's added alternative applies there."""
    return [covered_by_the_reading(s) for s in states]


def digests(outcomes: list[dict]) -> list[str]:
    lines = [json.dumps(o, sort_keys=True) for o in outcomes]
    return [
        hashlib.sha256("\n".join(lines[i : i + CHUNK]).encode()).hexdigest()
        for i in range(0, len(lines), CHUNK)
    ]


def covered_by_the_reading(state) -> bool:
    """A move_and_grasp running or failed of a ring that is on its peg, the gripper open and
    a next ring left, in a consistent observation: where R2's added alternative fires."""
    last = state.last_action
    return (
        last is not None
        and last.name == "move_and_grasp"
        and last.status in ("running", "failed")
        and any(r.color == last.ring and r.on_peg for r in state.rings)
        and state.robot.gripper == "open"
        and not checker.conflicts(state)
        and checker.next_ring(state) is not None
    )


def test_asp_decides_exactly_as_the_first_wave_outside_the_reading_of_r2(asp_outcomes, covered):
    assert sum(covered) == READING_COVERS
    expected = [line for line in REFERENCE.read_text().splitlines() if not line.startswith("#")]
    got = digests([o for o, c in zip(asp_outcomes, covered, strict=True) if not c])
    differing = [i * CHUNK for i, (a, b) in enumerate(zip(got, expected, strict=True)) if a != b]
    assert differing == [], f"outcomes differ in the uncovered states from {differing[:5]}"


def test_where_the_reading_of_r2_applies_the_next_ring_is_grasped(states, asp_outcomes, covered):
    for state, got, applies in zip(states, asp_outcomes, covered, strict=True):
        if applies:
            ring = state.last_action.ring
            assert (got["action"], got["rule"], got["ring"]) == (
                "move_and_grasp",
                "R2",
                checker.next_ring(state),
            ), state.to_json()
            assert f"ring {ring} is on its peg already" in got["because"]


def test_asp_decisions_pass_the_independent_checker(states, asp_outcomes, capsys):
    problems = [
        (s.to_json(), o, p)
        for s, o in zip(states, asp_outcomes, strict=True)
        if (p := harness.checker_problems(TASK, s, o))
    ]
    rejected = sum("conflicts" in o for o in asp_outcomes)
    with capsys.disabled():
        print(f"\nasp: {len(states)} states checked, {rejected} rejected as inconsistent")
    assert problems == [], problems[:3]
    assert {o["action"] for o in asp_outcomes if "action" in o} == {
        "move_to_start",
        "move_and_grasp",
        "carry_and_leave",
        "drop",
        "end",
        "hold",
    }


def test_asp_warm_equals_cold_on_a_seeded_sample(states, asp_outcomes):
    cold = AspBackend("cold")
    picked = np.random.default_rng(13).choice(len(states), COLD_SAMPLE, replace=False)
    assert [i for i in picked if harness.outcome(cold, states[i]) != asp_outcomes[i]] == []


def test_owl_agrees_with_asp_on_a_seeded_sample(owl_backend, states, asp_outcomes, capsys):
    rng = np.random.default_rng(12)
    picked = sorted(rng.choice(len(states), OWL_SAMPLE, replace=False))
    differ = [i for i in picked if harness.outcome(owl_backend, states[i]) != asp_outcomes[i]]
    with capsys.disabled():
        print(f"\nasp vs owl: {len(picked)} sampled states compared, {len(differ)} disagree")
    assert differ == [], [states[i].to_json() for i in differ[:3]]
