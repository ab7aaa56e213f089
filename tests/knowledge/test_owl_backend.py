"""The Pellet backend: the rules derive the decision; isolation, threads, deadlines, modes."""

from __future__ import annotations

import sys
import threading
import time

import numpy as np
import owlready2
import pytest
from pegring import TASK, checker, scenarios, space, start_observation

from knowledge.compiler.model import ModelError
from knowledge.harness import outcome
from knowledge.owl.backend import INSTALL_HINT, OwlBackend
from knowledge.types import BackendUnavailable, DecisionTimeout, InconsistentObservation


def many_rings(n: int):
    colors = [f"c{i:02d}" for i in range(n)]
    rings = [
        scenarios.board_ring(c, (0.3 + 0.004 * i, 0.01 * i, 0.01)) for i, c in enumerate(colors)
    ]
    return scenarios.observation(
        rings, [scenarios.peg(c, (0.6, 0.0, 0.0)) for c in colors], ee_at_start=True
    )


def test_the_order_comes_from_distances_ties_by_color_name_or_the_sequence(owl_backend):
    assert owl_backend.decide(start_observation()).order == ("green", "red", "blue")
    assert owl_backend.decide(start_observation(("blue", "red", "green"))).ring == "blue"
    rings = [scenarios.board_ring(c, (0.4, y, 0.01)) for c, y in (("zeta", 0.1), ("alpha", -0.1))]
    mirrored = scenarios.observation(
        rings, [scenarios.peg(r["color"], (0.6, 0.0, 0.0)) for r in rings], ee_at_start=True
    )
    assert owl_backend.decide(mirrored).order == ("alpha", "zeta")


def test_inconsistent_observations_name_the_conflicting_facts(owl_backend):
    base = start_observation().to_json()
    cases = {
        "ring red has no peg of its color": {"pegs": base["pegs"][1:]},
        "two rings of color red": {"rings": [*base["rings"], base["rings"][0]]},
        "last_action names unknown ring pink": {
            "last_action": {"name": "move_and_grasp", "ring": "pink", "status": "running"}
        },
        "ring red is on_peg and tracked in the gripper": {
            "rings": [{**base["rings"][0], "on_peg": True}, *base["rings"][1:]],
            "tracking": True,
            "last_action": {"name": "carry_and_leave", "ring": "red", "status": "running"},
        },
    }
    for conflict, change in cases.items():
        observation = start_observation().updated(**change)
        assert owl_backend.check(observation) == (conflict,)
        with pytest.raises(InconsistentObservation):
            owl_backend.decide(observation)


def test_no_fact_of_one_decision_leaks_into_the_next(owl_backend):
    steps = scenarios.episodes()[0].steps
    a, b = steps[-1].observation, steps[0].observation  # end, then move_to_start
    first, second = owl_backend.decide(a), owl_backend.decide(b)
    with pytest.raises(InconsistentObservation):
        owl_backend.decide(b.updated(pegs=b.to_json()["pegs"][1:]))
    again = owl_backend.decide(a)
    assert (first.action, second.action) == ("end", "move_to_start")
    assert again.same_choice(first) and again.because == first.because
    assert owl_backend.decide(b).same_choice(second)
    assert owl_backend.check(b) == ()


def test_concurrent_decisions_are_serialised_and_correct(owl_backend):
    observations = [step.observation for step in scenarios.episodes()[0].steps[:12]]
    expected = [owl_backend.decide(o) for o in observations]
    results: dict[int, list] = {}

    def worker(k: int) -> None:
        results[k] = [owl_backend.decide(o) for o in observations[k::4]]

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    for k in range(4):
        assert all(
            got.same_choice(want) for got, want in zip(results[k], expected[k::4], strict=True)
        )


def test_pellet_stops_at_the_deadline_and_the_backend_stays_usable(owl_backend):
    slow = many_rings(40)  # seconds of Pellet's work; a finished decision would not raise
    started = time.monotonic()
    with pytest.raises(DecisionTimeout):
        owl_backend.decide(slow, deadline=time.monotonic() + 0.2)
    assert time.monotonic() - started < 30  # stopped, not run to the end
    step = scenarios.episodes()[0].steps[5]
    assert owl_backend.decide(step.observation).action == step.action
    later = time.monotonic() + 60
    assert owl_backend.decide(step.observation, deadline=later).action == step.action
    with pytest.raises(DecisionTimeout):  # a deadline already past: Pellet does not start
        owl_backend.decide(slow, deadline=time.monotonic())
    assert owl_backend.decide(step.observation).action == step.action


def test_the_decision_comes_from_the_rules(tmp_path):
    """Without the SWRL rules that fire R4 nothing decides the end state."""
    world = owlready2.World()
    onto = world.get_ontology(TASK.owl_path.resolve().as_uri()).load()
    for imp in list(world.rules()):
        if "_fired_R4" in str(imp):
            owlready2.destroy_entity(imp)
    ablated = tmp_path / "task.owl"
    onto.save(str(ablated), format="rdfxml")
    world.close()
    from knowledge.compiler.owl import encode
    from knowledge.owl import facts
    from knowledge.owl.warm import PelletSession

    end_state = scenarios.episodes()[0].steps[-1].observation
    encoding = encode(TASK.model)
    session = PelletSession(ablated, TASK.vocabulary.ontology + "#")
    try:
        translation = facts.translate(TASK.model, encoding, end_state)
        derived = session.run(translation.facts, lambda m: facts.derived(encoding, translation, m))
        with pytest.raises(ModelError, match="no rule fired"):
            TASK.model.read(derived, end_state, "owl")
    finally:
        session.close()


def test_cold_mode_decides_exactly_like_warm_mode(owl_backend):
    """owlready2's sync_reasoner_pellet (a JVM per call) on a few seeded states."""
    rng = np.random.default_rng(7)
    states = [start_observation(), *space.sample(rng, 3, 2)]
    cold = OwlBackend(mode="cold")
    try:
        assert cold.info()["mode"] == "cold"
        for observation in states:
            assert outcome(cold, observation) == outcome(owl_backend, observation)
    finally:
        cold.close()


def test_missing_dependency_gives_the_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "jpype", None)
    with pytest.raises(BackendUnavailable) as info:
        OwlBackend(mode="warm")
    assert info.value.hint == INSTALL_HINT


def test_bad_arguments_are_rejected_naming_them(owl_backend):
    with pytest.raises(ValueError, match="mode"):
        OwlBackend(mode="lukewarm")
    with pytest.raises(ValueError, match="observation"):
        owl_backend.decide({"robot": {}})
    assert owl_backend.info()["name"] == "owl"
    assert checker.observation_conflicts(start_observation()) == []
