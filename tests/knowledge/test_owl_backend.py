"""The OWL backend: decisions derived by the rules, warm = cold, isolation, locking, deadlines."""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import replace

import owlready2
import pytest

from knowledge.checker import check_decision, observation_conflicts
from knowledge.owl.backend import INSTALL_HINT, OwlBackend
from knowledge.owl.readback import OntologyError
from knowledge.owl.vocabulary import ONTOLOGY_PATH
from knowledge.scenarios import COLORS, DISTANCE_ORDER, episodes, exhaustive_observations
from knowledge.types import (
    BackendUnavailable,
    DecisionTimeout,
    InconsistentObservation,
    LastAction,
    Observation,
    Peg,
    Ring,
    Robot,
)


def _steps():
    return [step for episode in episodes() for step in episode.steps]


def _at_start() -> Observation:
    """Nothing ran yet, end-effector at start, gripper open: R1 chains into R2."""
    return replace(_steps()[0].observation, robot=Robot(True, "open"))


def _many_rings(n: int) -> Observation:
    colors = [f"c{i}" for i in range(n)]
    rings = tuple(
        Ring(c, (0.3 + 0.004 * i, 0.1, 0.01), (0.3 + 0.004 * i, 0.1, 0.01), False)
        for i, c in enumerate(colors)
    )
    pegs = tuple(Peg(c, (0.6, 0.0, 0.0), 0.1) for c in colors)
    return Observation(Robot(True, "open"), rings, pegs)


def test_the_order_comes_from_distances_ties_by_color_name_or_the_sequence(owl_backend):
    start = _at_start()
    by_distance = owl_backend.decide(start.with_sequence(None))
    assert by_distance.rule == "R2" and by_distance.order == DISTANCE_ORDER
    assert by_distance.ring == DISTANCE_ORDER[0]
    assert check_decision(start.with_sequence(None), by_distance) == []
    assert any(line.startswith("R1: ring order green, red, blue") for line in by_distance.because)
    given = owl_backend.decide(start.with_sequence(("blue", "red", "green")))
    assert given.order == ("blue", "red", "green") and given.ring == "blue"
    # mirrored rings are equally far from the base: the color name breaks the tie
    mirrored = replace(
        start.with_sequence(None),
        rings=tuple(
            replace(r, position=(0.4, y, 0.01), grasp_point=(0.4, y, 0.01))
            for r, y in zip(start.rings, (0.1, -0.1, 0.3), strict=True)
        ),
    )
    tie = owl_backend.decide(mirrored)
    colors = [r.color for r in mirrored.rings]
    assert tie.order[:2] == tuple(sorted(colors[:2])) and tie.order[2] == colors[2]


def test_inconsistent_observations_name_the_conflicting_facts(owl_backend):
    base = _at_start()
    rings = list(base.rings)
    cases = [
        replace(base, pegs=base.pegs[1:]),  # a ring without its peg
        replace(base, rings=(*rings, rings[0])),  # two rings of one color
        base.with_sequence(("red", "pink", "green")),  # unknown color, blue omitted
        replace(base, last_action=LastAction("move_and_grasp", "pink", "running")),
        replace(
            base,
            rings=(replace(rings[0], on_peg=True), *rings[1:]),
            tracking=True,
            last_action=LastAction("carry_and_leave", rings[0].color, "running"),
        ),
    ]
    for observation in cases:
        expected = tuple(observation_conflicts(observation))
        assert expected, observation
        assert owl_backend.check(observation) == expected
        with pytest.raises(InconsistentObservation) as info:
            owl_backend.decide(observation)
        assert info.value.conflicts == expected
    assert owl_backend.check(base) == ()


def test_no_fact_of_one_decision_leaks_into_the_next(owl_backend):
    steps = episodes()[0].steps
    a, b = steps[-1].observation, steps[0].observation  # end, then move_to_start
    conflicting = replace(b, pegs=b.pegs[1:])
    first = owl_backend.decide(a)
    second = owl_backend.decide(b)
    with pytest.raises(InconsistentObservation):
        owl_backend.decide(conflicting)
    again = owl_backend.decide(a)
    assert (first.action, second.action) == ("end", "move_to_start")
    assert again.same_choice(first) and again.because == first.because
    assert owl_backend.decide(b).same_choice(second)
    assert owl_backend.check(b) == ()


def test_concurrent_decisions_are_serialised_and_correct(owl_backend):
    observations = [step.observation for step in _steps()[:12]]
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
    slow = _many_rings(24)  # seconds of Pellet's work; a finished decision would not raise
    with pytest.raises(DecisionTimeout):
        owl_backend.decide(slow, deadline=time.monotonic() + 0.2)
    step = _steps()[5]
    assert owl_backend.decide(step.observation, deadline=time.monotonic() + 60).action == (
        step.action
    )
    # A deadline already past: Pellet does not start, and the backend is as it was.
    with pytest.raises(DecisionTimeout):
        owl_backend.decide(slow, deadline=time.monotonic())
    assert owl_backend.decide(step.observation).action == step.action


def test_the_decision_comes_from_the_rules(tmp_path):
    """Without the ontology's R4 rule nothing decides the end state: not even hold, whose
    rule needs R4's failed precondition, which does not fail here."""
    world = owlready2.World()
    onto = world.get_ontology(ONTOLOGY_PATH.resolve().as_uri()).load()
    (r4,) = [imp for imp in world.rules() if "r4_end" in str(imp)]
    owlready2.destroy_entity(r4)
    ablated = tmp_path / "without_r4.owl"
    onto.save(str(ablated), format="rdfxml")
    world.close()
    end_state = episodes()[0].steps[-1].observation
    backend = OwlBackend(mode="warm", ontology=ablated)
    try:
        assert backend.decide(episodes()[0].steps[0].observation).action == "move_to_start"
        with pytest.raises(OntologyError, match="no rule branch"):
            backend.decide(end_state)
    finally:
        backend.close()


def test_cold_mode_decides_exactly_like_warm_mode_and_abandons_a_late_decision(owl_backend):
    """owlready2's sync_reasoner_pellet (a JVM per call, ~10 s here) on two states, after
    a decision abandoned at its deadline: its JVM runs to its end, the next ones wait."""
    states = [_at_start()]
    inconsistent = next(o for o in exhaustive_observations() if observation_conflicts(o))
    cold = OwlBackend(mode="cold")
    try:
        with pytest.raises(DecisionTimeout):  # a JVM takes seconds to start
            cold.decide(states[0], deadline=time.monotonic() + 0.2)
        with pytest.raises(DecisionTimeout):  # queued behind it: withdrawn at its deadline
            cold.decide(states[0], deadline=time.monotonic() + 0.2)
        assert cold.info()["mode"] == "cold"
        for observation in states:
            warm_decision = owl_backend.decide(observation)
            cold_decision = cold.decide(observation)
            assert cold_decision.same_choice(warm_decision)
            assert (cold_decision.because, cold_decision.order) == (
                warm_decision.because,
                warm_decision.order,
            )
        assert cold.check(inconsistent) == owl_backend.check(inconsistent)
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
    assert set(COLORS) == {r.color for r in _steps()[0].observation.rings}
    assert owl_backend.info()["classification_ms"] > 0
