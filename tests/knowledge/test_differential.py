"""The exhaustive differential on the widened 3-ring space (every state, each of 12 ring
orders): asp decides exactly as the backends of the first wave did (de6ed05: decisions,
rules, ``because`` sentences, conflicts) and the independent checker accepts every
decision; warm == cold and owl == asp on seeded samples (a cold decision grounds anew, about
13 ms each: the whole space is 8 minutes; owl's whole space runs in
``surgkb task check knowledge/tasks/peg_and_ring``)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from pegring import TASK, space

from knowledge import harness
from knowledge.asp.backend import AspBackend

REFERENCE = Path(__file__).parent / "data" / "peg_and_ring_de6ed05.sha256"
CHUNK = 256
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


def digests(outcomes: list[dict]) -> list[str]:
    lines = [json.dumps(o, sort_keys=True) for o in outcomes]
    return [
        hashlib.sha256("\n".join(lines[i : i + CHUNK]).encode()).hexdigest()
        for i in range(0, len(lines), CHUNK)
    ]


def test_asp_decides_exactly_as_the_first_wave(asp_outcomes):
    expected = [line for line in REFERENCE.read_text().splitlines() if not line.startswith("#")]
    got = digests(asp_outcomes)
    differing = [i * CHUNK for i, (a, b) in enumerate(zip(got, expected, strict=True)) if a != b]
    assert differing == [], f"outcomes differ in the states starting at {differing[:5]}"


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
