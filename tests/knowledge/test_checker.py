"""The independent checker accepts the rules' decisions and rejects wrong ones."""

from __future__ import annotations

from pegring import checker, scenarios

from knowledge.types import Decision


def decision(action, ring=None, peg=None, **fields) -> Decision:
    return Decision.from_json({"action": action, "ring": ring, "peg": peg, **fields})


def test_accepts_the_prescribed_decision_and_rejects_a_wrong_ring():
    step = scenarios.full_task(None).steps[2]
    good = decision(
        "move_and_grasp",
        "green",
        target=list(step.observation.rings[1].grasp_point),
        obstacle_radius=0.03,
        rule="R2",
        order=["green", "red", "blue"],
    )
    assert checker.check_decision(step.observation, good) == []
    wrong_ring = Decision.from_json({**good.to_json(), "ring": "red"})
    assert checker.check_decision(step.observation, wrong_ring) == [
        "R2: ring should be 'green', got 'red'"
    ]
    wrong_radius = Decision.from_json({**good.to_json(), "obstacle_radius": 0.08})
    assert checker.check_decision(step.observation, wrong_radius) == [
        "R2: obstacle_radius should be 0.03, got 0.08"
    ]


def test_rejects_a_rule_whose_preconditions_fail():
    obs = scenarios.full_task(None).steps[0].observation  # nothing ran, not at start
    carry = decision(
        "carry_and_leave", "red", "red", target=[0.58, -0.15, 0.12], obstacle_radius=0.08, rule="R3"
    )
    assert checker.check_decision(obs, carry) == [
        "R3: precondition fails: gripper is closed",
        "R3: precondition fails: move_and_grasp done, or carry_and_leave running/failed with tracking true",
    ]


def test_hold_is_only_valid_when_no_rule_applies():
    obs = scenarios.full_task(None).steps[0].observation
    assert checker.check_decision(obs, decision("hold", rule="hold")) == [
        "hold, but rule R0 applies"
    ]
    stuck = obs.updated(last_action={"name": "end", "ring": None, "status": "running"})
    assert checker.check_decision(stuck, decision("hold", rule="hold")) == []


def test_drop_needs_a_lost_ring_and_conflicts_invalidate_everything():
    episode = scenarios.drop_and_regrasp()
    lost = next(s.observation for s in episode.steps if s.action == "drop")
    assert checker.check_decision(lost, decision("drop", "red", rule="R5")) == []
    tracked = lost.updated(tracking=True)
    assert checker.check_decision(tracked, decision("drop", "red", rule="R5")) == [
        "R5: precondition fails: tracking is false"
    ]
    broken = lost.updated(pegs=lost.to_json()["pegs"][1:])
    assert checker.observation_conflicts(broken) == ["ring red has no peg of its color"]
    assert checker.check_decision(broken, decision("drop", "red", rule="R5")) == [
        "observation is inconsistent: ring red has no peg of its color"
    ]


def test_order_and_next_ring():
    obs = scenarios.full_task(None).steps[2].observation
    assert checker.ring_order(obs) == ("green", "red", "blue")
    assert checker.next_ring(obs) == "green"
    assert checker.ring_order(obs.with_sequence(["blue", "red", "green"]))[0] == "blue"
