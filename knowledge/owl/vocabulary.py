"""Names shared by the ontology generator and the OWL backend.

The task ontology (``knowledge/model/peg_and_ring.owl``) is generated from this
vocabulary by :mod:`knowledge.owl.build_ontology`; the backend uses the same names
to state an observation's facts and to read the inferred decision back. Nothing
here decides anything: the tables only say how a derived individual (a rule
branch, a failed precondition, a conflict) reads in English.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

ONTOLOGY_IRI = "http://surgkb.org/ontology/peg_and_ring.owl"
NAMESPACE = ONTOLOGY_IRI + "#"
ONTOLOGY_PATH = Path(str(resources.files("knowledge") / "model" / "peg_and_ring.owl"))

#: Action class of each decision action (the decided individual is typed by the rules).
ACTION_CLASSES = {
    "move_to_start": "MoveToStart",
    "move_and_grasp": "MoveAndGrasp",
    "carry_and_leave": "CarryAndLeave",
    "drop": "Drop",
    "end": "End",
    "hold": "Hold",
}
EXECUTION_STATUSES = ("running", "done", "failed")
GRIPPER_STATES = ("open", "closed")
#: Rule individuals, in the order ``hold`` lists their failed preconditions.
RULES = ("R0", "R2", "R3", "R4", "R5", "DropRule")
#: The Decision.rule string of each rule individual.
RULE_NAMES = {
    "R0": "R0",
    "R1": "R1",
    "R2": "R2",
    "R3": "R3",
    "R4": "R4",
    "R5": "R5",
    "DropRule": "drop",
    "HoldRule": "hold",
}

#: Rule branches (which disjunct of a rule fired) -> (rule individual, ``because`` lines).
#: Placeholders: {ring} the decided ring, {last_ring} last_action.ring, {order} the R1 order.
BRANCHES: dict[str, tuple[str, tuple[str, ...]]] = {
    "r0_nothing_ran": (
        "R0",
        ("nothing has run yet", "end-effector is not at start", "gripper is open"),
    ),
    "r0_moving_to_start": (
        "R0",
        ("last action move_to_start is running", "end-effector is not at start", "gripper is open"),
    ),
    "r2_start_by_sequence": (
        "R2",
        (
            "R1: ring order {order} (the observation's sequence)",
            "end-effector is at start",
            "no ring action has run yet",
            "gripper is open",
            "next ring in the order is {ring}",
        ),
    ),
    "r2_start_by_distance": (
        "R2",
        (
            "R1: ring order {order} (nearest to the robot base first)",
            "end-effector is at start",
            "no ring action has run yet",
            "gripper is open",
            "next ring in the order is {ring}",
        ),
    ),
    "r2_after_carry": (
        "R2",
        (
            "last action carry_and_leave({last_ring}) is done",
            "gripper is open",
            "next ring in the order is {ring}",
        ),
    ),
    "r2_after_drop": (
        "R2",
        (
            "last action drop({last_ring}) is done",
            "gripper is open",
            "next ring in the order is {ring}",
        ),
    ),
    "r2_retry_running": (
        "R2",
        (
            "last action move_and_grasp({ring}) is running",
            "gripper is open",
            "next ring in the order is {ring}",
        ),
    ),
    "r2_retry_failed": (
        "R2",
        (
            "last action move_and_grasp({ring}) is failed",
            "gripper is open",
            "next ring in the order is {ring}",
        ),
    ),
    "r3_grasped": ("R3", ("last action move_and_grasp({ring}) is done", "gripper is closed")),
    "r3_carrying_running": (
        "R3",
        (
            "last action carry_and_leave({ring}) is running",
            "gripper is closed",
            "ring {ring} is tracked in the gripper",
        ),
    ),
    "r3_carrying_failed": (
        "R3",
        (
            "last action carry_and_leave({ring}) is failed",
            "gripper is closed",
            "ring {ring} is tracked in the gripper",
        ),
    ),
    "r4_end": (
        "R4",
        (
            "last action carry_and_leave({last_ring}) is done",
            "gripper is open",
            "every ring is on its peg",
        ),
    ),
    "r5_lost": (
        "R5",
        (
            "last action carry_and_leave({ring}) is running",
            "ring {ring} is not tracked in the gripper",
        ),
    ),
    "drop_running": ("DropRule", ("last action drop({ring}) is running",)),
    "hold_no_rule": ("HoldRule", ()),
}

#: Failed preconditions (reported for ``hold``, the first one of each rule) -> (rule, text).
#: Placeholder: {unplaced} the next ring (the first of the order not on its peg).
FAILED_PRECONDITIONS: dict[str, tuple[str, str]] = {
    "r0_already_ran": ("R0", "an action other than a running move_to_start has run"),
    "r0_ee_at_start": ("R0", "end-effector is at start"),
    "r0_gripper_closed": ("R0", "gripper is closed"),
    "r2_gripper_closed": ("R2", "gripper is closed"),
    "r2_no_next_ring": ("R2", "every ring is on its peg (no next ring)"),
    "r2_no_grasp_trigger": (
        "R2",
        "not at start before any ring action, no carry_and_leave/drop done, "
        "no move_and_grasp of the next ring running or failed",
    ),
    "r3_gripper_open": ("R3", "gripper is open"),
    "r3_no_carry_trigger": (
        "R3",
        "last action is neither move_and_grasp done nor carry_and_leave",
    ),
    "r3_not_tracked": ("R3", "the carried ring is not tracked in the gripper"),
    "r4_not_after_carry": ("R4", "last action is not carry_and_leave done"),
    "r4_gripper_closed": ("R4", "gripper is closed"),
    "r4_ring_not_on_peg": ("R4", "ring {unplaced} is not on its peg"),
    "r5_not_carrying": ("R5", "no carry_and_leave is running"),
    "r5_not_lost": ("R5", "tracking is not false"),
    "drop_not_dropping": ("DropRule", "no drop is running"),
}

#: Conflict individuals -> (data property carrying the color, English template).
CONFLICTS: dict[str, tuple[str, str]] = {
    "conflict_two_rings": ("hasDuplicateRingColor", "two rings of color {color}"),
    "conflict_two_pegs": ("hasDuplicatePegColor", "two pegs of color {color}"),
    "conflict_no_peg": ("hasRingColorWithoutPeg", "ring {color} has no peg of its color"),
    "conflict_unknown_in_sequence": (
        "hasUnknownSequenceColor",
        "sequence names unknown color {color}",
    ),
    "conflict_twice_in_sequence": (
        "hasRepeatedSequenceColor",
        "sequence names color {color} twice",
    ),
    "conflict_omitted_from_sequence": (
        "hasColorOmittedFromSequence",
        "sequence omits ring {color}",
    ),
    "conflict_unknown_last_ring": (
        "hasUnknownLastActionRing",
        "last_action names unknown ring {color}",
    ),
    "conflict_tracked_on_peg": (
        "hasTrackedRingOnPeg",
        "ring {color} is on_peg and tracked in the gripper",
    ),
}
#: The one conflict an Observation cannot express (a functional gripper state would make the
#: ABox inconsistent); kept so the wording matches the ASP backend.
OPEN_AND_CLOSED = "gripper is both open and closed"
