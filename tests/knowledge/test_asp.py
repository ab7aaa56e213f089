"""The clingo backend: rules, explanations, ordering in ASP, isolation, threads, deadlines."""

from __future__ import annotations

import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest

from knowledge.asp.backend import PROGRAM, AspBackend, Task, observation_atoms, order_facts
from knowledge.scenarios import board_ring, exhaustive_observations, full_task
from knowledge.types import (
    DecisionTimeout,
    InconsistentObservation,
    LastAction,
    Observation,
    Peg,
    Robot,
)


def start_observation(sequence=None) -> Observation:
    return full_task(sequence).steps[2].observation  # at start, move_to_start done


def test_r1_chains_into_r2_with_the_distance_order_and_explains_itself(asp_backend):
    decision = asp_backend.decide(start_observation())
    assert (decision.action, decision.ring, decision.rule) == ("move_and_grasp", "green", "R2")
    assert decision.order == ("green", "red", "blue")
    assert decision.because[0].startswith("R1: ring order green, red, blue")
    assert "gripper is open" in decision.because
    assert decision.obstacle_radius == 0.03
    ring = next(r for r in start_observation().rings if r.color == "green")
    assert decision.target == ring.grasp_point


def test_the_sequence_overrides_the_distance_order(asp_backend):
    decision = asp_backend.decide(start_observation(("blue", "green", "red")))
    assert (decision.ring, decision.order) == ("blue", ("blue", "green", "red"))


def test_distance_ties_are_broken_by_color_name_inside_the_program(asp_backend):
    # Same distance to the base (mirror images in y); 1 mm further loses.
    rings = (
        board_ring("zeta", (0.40, 0.10, 0.01)),
        board_ring("alpha", (0.40, -0.10, 0.01)),
        board_ring("mid", (0.401, 0.10, 0.01)),
    )
    pegs = tuple(Peg(r.color, (0.6, 0.0, 0.0), 0.1) for r in rings)
    obs = Observation(Robot(True, "open"), rings, pegs)
    assert asp_backend.decide(obs).order == ("alpha", "zeta", "mid")


def test_carry_target_is_above_the_peg_of_the_ring_color(asp_backend):
    step = full_task(None).steps[4]  # move_and_grasp(green) done, gripper closed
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
    rings = (*obs.rings, board_ring("red", (0.5, 0.0, 0.01)), board_ring("pink", (0.5, 0.1, 0.01)))
    bad = replace(
        obs,
        rings=rings,
        sequence=("red", "red", "teal"),
        last_action=LastAction("drop", "cyan", "done"),
    )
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


def test_facts_are_symbols_and_decisions_are_isolated(asp_backend):
    obs = start_observation()
    facts = [*Task.of(obs).facts(), *observation_atoms(obs), *order_facts(obs)]
    assert all(fact.name.isidentifier() for fact in facts)
    first = asp_backend.decide(obs)
    with pytest.raises(InconsistentObservation):
        asp_backend.decide(replace(obs, pegs=obs.pegs[:1]))
    again = asp_backend.decide(obs)
    assert first.same_choice(again) and first.because == again.because


def test_warm_and_cold_agree():
    warm, cold = AspBackend("warm"), AspBackend("cold")
    for obs in list(exhaustive_observations())[::97]:
        try:
            a = warm.decide(obs)
        except InconsistentObservation as exc:
            assert cold.check(obs) == exc.conflicts
            continue
        assert a.same_choice(cold.decide(obs))
    assert cold.info()["mode"] == "cold"
    with pytest.raises(ValueError, match="mode must be one of"):
        AspBackend("lukewarm")


def test_concurrent_decisions_from_threads(asp_backend):
    observations = list(exhaustive_observations())[:600:7]
    expected = {}
    for obs in observations:
        try:
            expected[id(obs)] = asp_backend.decide(obs)
        except InconsistentObservation:
            expected[id(obs)] = None
    failures = []

    def work():
        for obs in observations:
            try:
                got = asp_backend.decide(obs)
            except InconsistentObservation:
                got = None
            want = expected[id(obs)]
            if (got is None) != (want is None) or (got is not None and not got.same_choice(want)):
                failures.append(obs)

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert failures == []


def _many_rings(n: int) -> Observation:
    colors = [f"c{i}" for i in range(n)]
    rings = tuple(board_ring(c, (0.3 + 0.001 * i, 0.01 * i, 0.01)) for i, c in enumerate(colors))
    pegs = tuple(Peg(c, (0.6, 0.0, 0.0), 0.1) for c in colors)
    return Observation(Robot(True, "open"), rings, pegs)


def test_a_deadline_that_passes_mid_decision_stops_it_and_the_backend_stays_usable():
    backend = AspBackend()
    big = _many_rings(64)  # tens of ms: grounding, then two solves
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
    assert backend.decide(big).ring == "c0"
    assert backend.decide(start_observation()).ring == "green"


PIGEONS = Path(__file__).with_name("pigeons.lp")


def test_a_solve_that_needs_a_search_is_cancelled_at_its_deadline(tmp_path):
    program = tmp_path / "pigeons.lp"
    program.write_text(PROGRAM.read_text() + PIGEONS.read_text())
    backend = AspBackend(program=program)
    at_start = start_observation()
    pigeon = replace(
        at_start,
        rings=(*at_start.rings, board_ring("pigeon", (0.5, 0.2, 0.01))),
        pegs=(*at_start.pegs, Peg("pigeon", (0.6, 0.2, 0.0), 0.1)),
    )
    assert backend.decide(pigeon).action == "move_and_grasp"  # gripper open: no search
    hard = replace(pigeon, robot=Robot(True, "closed"))
    for _ in range(2):  # the second time on a Control grounded afresh
        started = time.monotonic()
        with pytest.raises(DecisionTimeout):
            backend.decide(hard, deadline=time.monotonic() + 0.2)
        assert time.monotonic() - started < 60.0  # it returned: the search takes minutes
        # The same task with the gripper open decides as before.
        assert backend.decide(pigeon).same_choice(AspBackend().decide(pigeon))


def test_info_names_backend_and_version(asp_backend):
    info = asp_backend.info()
    assert info["name"] == "asp" and info["mode"] == "warm" and info["version"]
