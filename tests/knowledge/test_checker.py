"""The independent checker accepts the rules' decisions and rejects wrong ones."""

from __future__ import annotations

from dataclasses import replace

from knowledge.checker import check_decision, next_ring, observation_conflicts, ring_order
from knowledge.scenarios import drop_and_regrasp, full_task
from knowledge.types import Decision, LastAction


def test_accepts_the_prescribed_decision_and_rejects_a_wrong_ring():
    step = full_task(None).steps[2]
    good = Decision(
        "move_and_grasp",
        "green",
        None,
        step.observation.rings[1].grasp_point,
        0.03,
        "R2",
        order=("green", "red", "blue"),
    )
    assert check_decision(step.observation, good) == []
    wrong_ring = replace(good, ring="red")
    assert check_decision(step.observation, wrong_ring) == ["R2: ring should be 'green', got 'red'"]
    wrong_radius = replace(good, obstacle_radius=0.08)
    assert check_decision(step.observation, wrong_radius) == [
        "R2: obstacle_radius should be 0.03, got 0.08"
    ]


def test_rejects_a_rule_whose_preconditions_fail():
    obs = full_task(None).steps[0].observation  # nothing ran, not at start
    carry = Decision("carry_and_leave", "red", "red", (0.58, -0.15, 0.12), 0.08, "R3")
    problems = check_decision(obs, carry)
    assert problems == [
        "R3: precondition fails: gripper is closed",
        "R3: precondition fails: move_and_grasp done, or carry_and_leave running/failed "
        "with tracking true",
    ]


def test_hold_is_only_valid_when_no_rule_applies():
    obs = full_task(None).steps[0].observation
    assert check_decision(obs, Decision("hold", rule="hold")) == ["hold, but rule R0 applies"]
    stuck = replace(obs, last_action=LastAction("end", None, "running"))
    assert check_decision(stuck, Decision("hold", rule="hold")) == []


def test_drop_needs_a_lost_ring_and_conflicts_invalidate_everything():
    episode = drop_and_regrasp()
    lost = next(s.observation for s in episode.steps if s.action == "drop")
    assert check_decision(lost, Decision("drop", "red", rule="R5")) == []
    tracked = replace(lost, tracking=True)
    assert check_decision(tracked, Decision("drop", "red", rule="R5")) == [
        "R5: precondition fails: tracking is false"
    ]
    broken = replace(lost, pegs=lost.pegs[1:])
    assert observation_conflicts(broken) == ["ring red has no peg of its color"]
    assert check_decision(broken, Decision("drop", "red", rule="R5")) == [
        "observation is inconsistent: ring red has no peg of its color"
    ]


def test_order_and_next_ring():
    obs = full_task(None).steps[2].observation
    assert ring_order(obs) == ("green", "red", "blue")
    assert next_ring(obs) == "green"
    assert ring_order(obs.with_sequence(["blue", "red", "green"]))[0] == "blue"
