"""Ring transfer (TASKS.md, task 2) on both backends: the scripted traces, the hand-overs
and extractions they must contain, its state space swept against the hand-written
checker, owl against asp on seeded samples and on random 4-ring layouts, inconsistent
and hostile observations."""

from __future__ import annotations

import copy
import itertools

import numpy as np
import pytest

from knowledge import harness
from knowledge.bench import consistent_sample
from knowledge.tasks import get_task
from knowledge.types import InconsistentObservation, InvalidObservation, Observation

TASK = get_task("ring_transfer")
SCENARIOS = TASK.module("scenarios")
SPACE = TASK.module("space")
CHECKER = TASK.module("checker")
EPISODES = {e.name: e for e in SCENARIOS.episodes()}
#: (size, decide every K-th state by asp and the checker, owl on N of those): a stride of
#: about 4,000 and 2,300 states; the whole spaces run through `surgkb task check`.
SWEEPS = [(2, 40, 40), (3, 500, 20)]


def decisions(backend, episode):
    return [backend.decide(step.observation) for step in episode.steps]


@pytest.mark.parametrize("name", list(EPISODES))
def test_every_scripted_step_is_decided_as_written_and_passes_the_checker(backend, name):
    for i, step in enumerate(EPISODES[name].steps):
        decision = backend.decide(step.observation)
        got = {"action": decision.action, **{k: getattr(decision, k) for k in step.expect}}
        assert got == {"action": step.action, **step.expect}, f"step {i}"
        assert CHECKER.check(step.observation, decision) == [], f"step {i}"


def _needs_handover(color: str) -> bool:
    """The arm that grasps ``color`` on its grey peg does not reach its target peg."""
    return SCENARIOS.grasping_arm(color) not in SCENARIOS.reach_of(SCENARIOS.TARGETS[color][:2])


@pytest.mark.parametrize("name", [n for n in EPISODES if n.startswith("full task")])
def test_the_full_task_extracts_every_ring_once_and_hands_over_exactly_those_out_of_reach(
    backend, name
):
    episode = EPISODES[name]
    trace = decisions(backend, episode)
    colors = [r.color for r in episode.steps[0].observation.rings]
    extracted = [d.ring for d in trace if d.action == "extract" and d.rule == "Q3"]
    assert sorted(dict.fromkeys(extracted)) == sorted(colors)
    handovers = [d for d in trace if d.action == "handover"]
    assert {d.ring for d in handovers} == {c for c in colors if _needs_handover(c)}
    for d in handovers:
        assert d.to_arm != d.arm and {d.arm, d.to_arm} == {"left", "right"}
        assert d.to_json()["to_arm"] == d.to_arm
    placed = [d.peg for d in trace if d.action == "carry_and_leave"]
    assert set(placed) == {f"{c}_peg" for c in colors}
    first = trace[2]
    assert first.action == "move_and_grasp" and first.rule == "Q2"
    grasped = list(dict.fromkeys(d.ring for d in trace if d.action == "move_and_grasp"))
    assert grasped == list(first.order)
    assert trace[-1].action == "end"


def test_the_scripts_cover_rings_with_and_without_a_hand_over():
    colors = {r.color for e in EPISODES.values() for r in e.steps[0].observation.rings}
    assert {_needs_handover(c) for c in colors} == {True, False}
    sizes = {len(e.steps[0].observation.rings) for e in EPISODES.values()}
    assert {2, 3, 4} <= sizes


def test_a_ring_dropped_during_a_hand_over_is_grasped_again_by_an_arm_that_reaches_it(backend):
    episode = EPISODES["drop during hand-over, re-grasped by the arm that reaches it"]
    trace = decisions(backend, episode)
    at = next(i for i, d in enumerate(trace) if d.action == "drop")
    assert trace[at - 1].action == "handover"
    regrasp = next(d for d in trace[at:] if d.action == "move_and_grasp")
    fallen = next(r for r in episode.steps[at + 2].observation.rings if r.color == regrasp.ring)
    assert regrasp.ring == trace[at].ring and regrasp.arm in fallen.reach


def test_a_ring_that_falls_onto_its_target_peg_while_approached_again_is_left_there(backend):
    episode = EPISODES["a dropped ring falls onto its target peg while re-grasped"]
    trace = decisions(backend, episode)
    fell = next(
        i
        for i, (step, d) in enumerate(zip(episode.steps, trace, strict=True))
        if step.observation.last_action is not None
        and step.observation.last_action.name == "move_and_grasp"
        and d.ring != step.observation.last_action.ring
    )
    assert [(d.action, d.ring) for d in trace[fell - 1 : fell + 1]] == [
        ("move_and_grasp", "blue"),
        ("move_and_grasp", "green"),
    ]
    assert trace[fell].rule == "Q2" and "ring blue is placed already" in trace[fell].because
    assert trace[-1].action == "end"


def test_the_space_sizes_are_what_the_axes_multiply_to():
    for size, documented in ((2, 160_800), (3, 1_164_000)):
        # none; move_to_start and end x status; 4 ring actions x arm x ring x status; hand-overs
        last_actions = 1 + 2 * 3 + 4 * 2 * size * 3 + 2 * size * 3
        grippers, at_start, tracking, places, sequence = 4, 4, 3, 5**size, 2
        expected = grippers * at_start * tracking * last_actions * places * sequence
        assert len(SPACE.StateSpace(size)) == expected == documented
    space = SPACE.StateSpace(2)
    assert list(itertools.islice(SPACE.exhaustive(2), 1000, 1003)) == space[1000:1003]
    assert space[-1] == space[len(space) - 1]
    with pytest.raises(IndexError):
        space[len(space)]


@pytest.mark.parametrize(("size", "every", "owl_sample"), SWEEPS)
def test_a_stride_of_the_space_passes_the_checker_and_owl_agrees_on_a_seeded_sample(
    asp_backend, owl_backend, capsys, size, every, owl_sample
):
    result = harness.sweep(
        TASK,
        size,
        every=every,
        owl_sample=owl_sample,
        seed=size,
        backends={"asp": asp_backend, "owl": owl_backend},
    )
    with capsys.disabled():
        print(f"\nring_transfer, {size} rings: {result.count} states; every {every}th:")
        print(f"  asp vs checker {result.checked.as_dict()}")
        print(f"  asp vs owl {result.compared.as_dict()}")
    assert result.checked.states in (result.count // every, result.count // every + 1)
    assert [c for c in result.checked.checker if c] == [] and not result.checked.checker
    assert result.compared.states == owl_sample
    assert [d for d in result.compared.disagreements if d] == []
    assert not result.compared.disagreements
    assert 0 < result.checked.rejected < result.checked.states
    final = {TASK.vocabulary.final_action}  # a small stride may or may not reach it
    assert set(result.checked.actions) - final == set(TASK.vocabulary.decision_actions()) - final


def test_random_four_ring_layouts_asp_passes_the_checker_and_owl_agrees(asp_backend, owl_backend):
    states = consistent_sample(TASK, 4, 120, seed=2026)
    outcomes = [harness.outcome(asp_backend, s) for s in states]
    problems = [
        (s.to_json(), o, p)
        for s, o in zip(states, outcomes, strict=True)
        if (p := harness.checker_problems(TASK, s, o))
    ]
    assert problems == []
    assert len({o["action"] for o in outcomes}) >= 4
    differ = [
        i
        for i in range(0, len(states), 6)
        if harness.outcome(owl_backend, states[i]) != outcomes[i]
    ]
    assert differ == []


def _start() -> dict:
    """Two rings on their grey pegs, both arms at start, nothing held: Q2 applies."""
    episode = EPISODES["full task, 2 rings, distance order"]
    return copy.deepcopy(episode.steps[2].observation.to_json())


def _lose_target_peg(d: dict) -> str:
    color = d["rings"][0]["color"]
    d["pegs"] = [p for p in d["pegs"] if p["color"] != color]
    return f"ring {color} has no peg of its color"


def _share_a_peg(d: dict) -> str:
    first, second = d["rings"][:2]
    second["on_peg"] = first["on_peg"]
    return f"rings {min(first['color'], second['color'])} and {max(first['color'], second['color'])} are on one peg"


def _close_both(d: dict) -> str:
    for arm in d["arms"]:
        arm["gripper"] = "closed"
    return "both grippers are closed"


def _handover(to_arm: str | None):
    def mutate(d: dict) -> str:
        d["last_action"] = {
            "name": "handover",
            "arm": "left",
            "to_arm": to_arm,
            "ring": d["rings"][0]["color"],
            "status": "running",
        }
        return "last_action handover " + (
            "names no to_arm" if to_arm is None else f"gives to its own arm {to_arm}"
        )

    return mutate


def _omit_from_sequence(d: dict) -> str:
    d["sequence"] = [d["rings"][0]["color"]]
    return f"sequence omits ring {d['rings'][1]['color']}"


def _one_arm(d: dict) -> str:
    d["arms"].pop()
    return "the arms are not exactly left and right"


def _empty_reach(d: dict) -> str:
    d["rings"][0]["reach"] = []
    return f"ring {d['rings'][0]['color']} has an empty reach"


def _reach_twice(d: dict) -> str:
    d["pegs"][0]["reach"] = ["right", "right"]
    return f"peg {d['pegs'][0]['id']}'s reach names arm right twice"


INCONSISTENT = [
    _lose_target_peg,
    _share_a_peg,
    _close_both,
    _handover(None),
    _handover("left"),
    _omit_from_sequence,
    _one_arm,
    _empty_reach,
    _reach_twice,
]


@pytest.mark.parametrize("mutate", INCONSISTENT, ids=lambda f: f.__qualname__.split(".")[0])
def test_inconsistent_observations_are_rejected_alike_by_both_backends(
    asp_backend, owl_backend, mutate
):
    data = _start()
    wording = mutate(data)
    observation = Observation.from_json(data, task="ring_transfer")
    found = {}
    for backend in (asp_backend, owl_backend):
        with pytest.raises(InconsistentObservation) as info:
            backend.decide(observation)
        found[backend.name] = list(info.value.conflicts)
    assert found["asp"] == found["owl"] == CHECKER.conflicts(observation)
    assert wording in found["asp"]


HOSTILE = [
    "left.\n#script (python)\nimport os\n#end.",
    "a :- b",
    "x'",
    '"x"',
    "Left",
    "http://e.org/o#x",
    "_x",
    "",
]


@pytest.mark.parametrize("value", HOSTILE, ids=repr)
@pytest.mark.parametrize("where", ["peg id", "ring color", "peg color", "arm name", "last ring"])
def test_identifiers_that_smuggle_rule_text_are_rejected(backend, value, where):
    data = _start()
    if where == "peg id":
        data["pegs"][0]["id"] = value
    elif where == "ring color":
        data["rings"][0]["color"] = value
    elif where == "peg color":
        data["pegs"][0]["color"] = value
    elif where == "arm name":
        data["arms"][0]["name"] = value
    else:
        data["last_action"] = {"name": "extract", "arm": "left", "ring": value, "status": "done"}
    with pytest.raises(InvalidObservation):
        Observation.from_json(data, task="ring_transfer")
    clean = Observation.from_json(_start(), task="ring_transfer")
    assert backend.decide(clean).action == "move_and_grasp"  # nothing leaked into the model


def test_a_decision_names_its_arms_in_json(asp_backend):
    decision = asp_backend.decide(Observation.from_json(_start(), task="ring_transfer"))
    data = decision.to_json()
    assert {"arm", "to_arm", "ring", "peg"} <= set(data) and "block" not in data
    assert data["arm"] in ("left", "right") and data["to_arm"] is None
    assert np.isfinite(data["target"]).all()
