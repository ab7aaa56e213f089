"""The clingo backend: rules, explanations, ordering in ASP, isolation, threads, deadlines."""

from __future__ import annotations

import itertools
import threading
import time

import pytest
from pegring import TASK, scenarios, start_observation

from knowledge import harness
from knowledge.asp.backend import AspBackend
from knowledge.bench import consistent_sample
from knowledge.tasks import get_task
from knowledge.types import DecisionTimeout, InconsistentObservation, Observation
from tests.pigeon_task import pigeon_task, with_pigeon


def test_r1_chains_into_r2_with_the_distance_order_and_explains_itself(asp_backend):
    decision = asp_backend.decide(start_observation())
    assert (decision.action, decision.ring, decision.rule) == ("move_and_grasp", "green", "R2")
    assert decision.order == ("green", "red", "blue")
    assert (
        decision.because[0] == "R1: ring order green, red, blue (nearest to the robot base first)"
    )
    assert "gripper is open" in decision.because
    assert decision.obstacle_radius == 0.03
    ring = next(r for r in start_observation().rings if r.color == "green")
    assert decision.target == ring.grasp_point


def test_the_sequence_overrides_the_distance_order(asp_backend):
    decision = asp_backend.decide(start_observation(("blue", "green", "red")))
    assert (decision.ring, decision.order) == ("blue", ("blue", "green", "red"))


def test_distance_ties_are_broken_by_color_name_inside_the_program(asp_backend):
    # Same distance to the base (mirror images in y); 1 mm further loses.
    rings = [
        scenarios.board_ring("zeta", (0.40, 0.10, 0.01)),
        scenarios.board_ring("alpha", (0.40, -0.10, 0.01)),
        scenarios.board_ring("mid", (0.401, 0.10, 0.01)),
    ]
    pegs = [scenarios.peg(r["color"], (0.6, 0.0, 0.0)) for r in rings]
    obs = scenarios.observation(rings, pegs, ee_at_start=True)
    assert asp_backend.decide(obs).order == ("alpha", "zeta", "mid")


def test_carry_target_is_above_the_peg_of_the_ring_color(asp_backend):
    step = scenarios.full_task(None).steps[4]  # move_and_grasp(green) done, gripper closed
    decision = asp_backend.decide(step.observation)
    assert (decision.action, decision.ring, decision.peg, decision.rule) == (
        "carry_and_leave",
        "green",
        "green",
        "R3",
    )
    peg = next(p for p in step.observation.pegs if p.color == "green")
    assert decision.target == pytest.approx((peg.position[0], peg.position[1], 0.12))
    assert decision.obstacle_radius == 0.08


def test_conflicts_are_named_not_unsat(asp_backend):
    obs = start_observation()
    data = obs.to_json()
    data["rings"] += [
        scenarios.board_ring("red", (0.5, 0.0, 0.01)),
        scenarios.board_ring("pink", (0.5, 0.1, 0.01)),
    ]
    data["sequence"] = ["red", "red", "teal"]
    data["last_action"] = {"name": "drop", "ring": "cyan", "status": "done"}
    bad = Observation.from_json(data)
    expected = (
        "last_action names unknown ring cyan",
        "ring pink has no peg of its color",
        "sequence names color red twice",
        "sequence names unknown color teal",
        "sequence omits ring blue",
        "sequence omits ring green",
        "sequence omits ring pink",
        "two rings of color red",
    )
    assert asp_backend.check(bad) == expected
    with pytest.raises(InconsistentObservation) as info:
        asp_backend.decide(bad)
    assert info.value.conflicts == expected
    assert asp_backend.check(obs) == ()


def test_decisions_are_isolated(asp_backend):
    obs = start_observation()
    first = asp_backend.decide(obs)
    with pytest.raises(InconsistentObservation):
        asp_backend.decide(obs.updated(pegs=obs.to_json()["pegs"][:1]))
    again = asp_backend.decide(obs)
    assert first.same_choice(again) and first.because == again.because


def test_warm_and_cold_agree_on_a_sample_and_a_small_cache_evicts():
    warm, cold, small = AspBackend("warm"), AspBackend("cold"), AspBackend(cache_size=1)
    for obs in harness.space_states(TASK, None)[::211]:
        try:
            decision = warm.decide(obs)
        except InconsistentObservation as exc:
            assert cold.check(obs) == small.check(obs) == exc.conflicts
            continue
        assert decision.to_json() | {"elapsed_ms": 0, "backend": ""} == cold.decide(
            obs
        ).to_json() | {"elapsed_ms": 0, "backend": ""}
        assert small.decide(obs).because == decision.because
    assert len(small._grounded) == 1
    assert cold.info()["mode"] == "cold"
    with pytest.raises(ValueError, match="mode must be one of"):
        AspBackend("lukewarm")
    with pytest.raises(ValueError, match="cache_size"):
        AspBackend(cache_size=0)


def test_a_grounded_structure_answers_each_observation_alone_in_any_order():
    """Warm decisions solve under assumptions: what an earlier observation made true of
    the same structure is false again when the next one does not say it."""
    states = consistent_sample(get_task("ring_transfer"), 2, 40, 4343)
    warm, cold = AspBackend("warm"), AspBackend("cold")
    alone = [harness.outcome(cold, obs) for obs in states]
    for order in (range(len(states)), reversed(range(len(states)))):
        assert [i for i in order if harness.outcome(warm, states[i]) != alone[i]] == []
    assert len(warm._grounded) < len(states)  # the same structures served several states


def test_every_order_shares_one_grounded_structure_and_strays_extend_it():
    """The sequence is external over its positions, so observations that differ in their
    order share one grounded program and still decide each alone; a reference that names
    no key of its list (a stray) is part of the structure, and its conflict is found."""
    states = consistent_sample(get_task("ring_transfer"), 3, 60, 5151)
    given = [obs for obs in states if obs.sequence is not None]
    assert len({tuple(obs.sequence) for obs in given}) == 6  # every order of 3 rings
    warm, cold = AspBackend("warm"), AspBackend("cold")
    for obs in given:
        assert harness.outcome(warm, obs) == harness.outcome(cold, obs)
    assert len(warm._grounded) == 1
    pegs = ("nowhere", "left", "red", "nowhere", "elsewhere", "red")
    for obs, peg in zip(given[:6], pegs, strict=True):
        rings = obs.to_json()["rings"]
        rings[0]["on_peg"] = peg
        stray = obs.updated(rings=rings)
        assert harness.outcome(warm, stray) == harness.outcome(cold, stray)
        assert f"ring {rings[0]['color']} is on unknown peg {peg}" in warm.check(stray)
        assert harness.outcome(warm, obs) == harness.outcome(cold, obs)
    # a peg's color is a value of the structure: another one grounds another structure
    pegs = given[0].to_json()["pegs"]
    pegs[0]["color"] = "red"
    recolored = given[0].updated(pegs=pegs)
    assert harness.outcome(warm, recolored) == harness.outcome(cold, recolored)
    assert "two pegs of color red" in warm.check(recolored)


def test_facts_kept_per_part_are_those_of_its_value():
    """The backend keeps each part's last values with their facts: an observation that
    repeats some parts of earlier ones (the pegs, the arms) decides as a cold backend."""
    states = consistent_sample(get_task("ring_transfer"), 3, 30, 6262)
    warm, cold = AspBackend("warm"), AspBackend("cold")
    for obs, other in itertools.pairwise(states):
        mixed = obs.updated(
            arms=other.to_json()["arms"], last_action=other.to_json()["last_action"]
        )
        for o in (obs, mixed, other):
            assert harness.outcome(warm, o) == harness.outcome(cold, o)


def test_concurrent_decisions_from_threads(asp_backend):
    observations = harness.space_states(TASK, None)[:1200:7]

    def outcome(obs):
        try:
            return asp_backend.decide(obs).to_json() | {"elapsed_ms": 0}
        except InconsistentObservation as exc:
            return exc.conflicts

    expected = [outcome(o) for o in observations]
    failures = []

    def work():
        failures.extend(
            o for o, want in zip(observations, expected, strict=True) if outcome(o) != want
        )

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert failures == []


def big_observation(n: int = 64):
    colors = [f"c{i}" for i in range(n)]
    rings = [
        scenarios.board_ring(c, (0.3 + 0.001 * i, 0.01 * i, 0.01)) for i, c in enumerate(colors)
    ]
    return scenarios.observation(
        rings, [scenarios.peg(c, (0.6, 0.0, 0.0)) for c in colors], ee_at_start=True
    )


def test_a_deadline_that_passes_mid_decision_stops_it_and_the_backend_stays_usable():
    backend = AspBackend()
    big = big_observation()  # tens of ms: grounding, then the solves
    outcomes = []
    # Deadlines from already past to seconds later than the decision needs: each one either
    # decides right or stops the decision at one of its steps.
    for seconds in [0.0] + [1e-4 * 1.3**k for k in range(42)]:
        try:
            outcomes.append(backend.decide(big, deadline=time.monotonic() + seconds).ring)
        except DecisionTimeout:
            outcomes.append("timeout")
    assert set(outcomes) == {"c0", "timeout"}
    assert outcomes[0] == "timeout"  # a deadline already past: nothing runs
    assert backend.decide(start_observation()).ring == "green"


def test_a_solve_that_needs_a_search_is_cancelled_at_its_deadline(tmp_path):
    with pigeon_task(tmp_path) as task:
        backend = AspBackend()
        pigeon = Observation.from_json(with_pigeon(start_observation().to_json()), task=task)
        assert backend.decide(pigeon).action == "move_and_grasp"  # gripper open: no search
        hard = pigeon.updated(robot={"ee_at_start": True, "gripper": "closed"})
        for _ in range(2):  # the second time on a Control grounded afresh
            started = time.monotonic()
            with pytest.raises(DecisionTimeout):
                backend.decide(hard, deadline=time.monotonic() + 0.2)
            assert time.monotonic() - started < 60.0  # it returned: the search takes minutes
            assert backend.decide(pigeon).action == "move_and_grasp"


def test_info_names_backend_and_version(asp_backend):
    info = asp_backend.info()
    assert info["name"] == "asp" and info["mode"] == "warm" and info["version"]
