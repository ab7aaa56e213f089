"""The paper's scenarios as traces, on every backend: each step's prescribed action and ring."""

from __future__ import annotations

import itertools

import pytest
from pegring import checker, scenarios


def run(backend, episode):
    return [(d.action, d.ring) for d in (backend.decide(s.observation) for s in episode.steps)]


def expected(episode):
    return [(s.action, s.expect.get("ring")) for s in episode.steps]


@pytest.mark.parametrize("order", list(itertools.permutations(scenarios.COLORS)), ids="-".join)
def test_full_task_in_every_order(backend, order):
    episode = scenarios.full_task(order)
    trace = run(backend, episode)
    assert trace == expected(episode)
    grasped = [ring for action, ring in trace if action == "move_and_grasp"]
    assert list(dict.fromkeys(grasped)) == list(order)
    assert trace[-1] == ("end", None)


def test_drop_during_carry_then_the_same_ring_again(backend):
    episode = scenarios.drop_and_regrasp()
    trace = run(backend, episode)
    assert trace == expected(episode)
    at = trace.index(("drop", "red"))
    assert trace[at : at + 3] == [("drop", "red"), ("drop", "red"), ("move_and_grasp", "red")]


def test_missed_grasp_is_retried(backend):
    episode = scenarios.missed_grasp()
    trace = run(backend, episode)
    assert trace == expected(episode)
    assert trace[3:5] == [("move_and_grasp", "red"), ("move_and_grasp", "red")]


def test_a_ring_that_falls_onto_its_peg_while_approached_again_is_left_there(backend):
    episode = scenarios.fell_onto_its_peg()
    trace = run(backend, episode)
    assert trace == expected(episode)
    fell = next(
        i
        for i, s in enumerate(episode.steps)
        if s.observation.last_action is not None
        and s.observation.last_action.name == "move_and_grasp"
        and s.expect["ring"] != s.observation.last_action.ring
    )
    assert trace[fell - 1 : fell + 1] == [("move_and_grasp", "red"), ("move_and_grasp", "green")]
    decision = backend.decide(episode.steps[fell].observation)
    assert decision.rule == "R2" and "ring red is on its peg already" in decision.because
    assert trace[-1] == ("end", None)


def test_every_episode_step_passes_the_checker(backend):
    for episode in scenarios.episodes():
        for step in episode.steps:
            decision = backend.decide(step.observation)
            assert (decision.action, decision.ring) == (step.action, step.expect.get("ring")), (
                episode.name
            )
            assert checker.check_decision(step.observation, decision) == [], episode.name


def test_moved_ring_keeps_grasping_with_a_new_target(backend):
    episode = next(e for e in scenarios.episodes() if e.name == "ring moved while grasping")
    before, after = (backend.decide(s.observation) for s in episode.steps[3:5])
    assert (before.action, before.ring) == (after.action, after.ring) == ("move_and_grasp", "red")
    assert before.target != after.target


@pytest.mark.parametrize("at_start", [True, False])
def test_hold_lists_rule_by_rule_the_failed_precondition(backend, at_start):
    held = (
        scenarios.full_task(None)
        .steps[2]
        .observation.updated(
            robot={"ee_at_start": at_start, "gripper": "closed"},
            last_action={"name": "end", "ring": None, "status": "done"},
        )
    )
    decision = backend.decide(held)
    assert (decision.action, decision.rule) == ("hold", "hold")
    rules = [line.split(":")[0] for line in decision.because]
    assert rules == ["R0", "R2", "R3", "R4", "R5", "drop"]
    assert "R2: gripper is closed" in decision.because
