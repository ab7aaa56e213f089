"""Peg-and-ring's independent precondition checker, in plain Python (VAL-style).

Given an observation and a decision, :func:`check_decision` re-states the
preconditions of the decision's rule from DESIGN.md's table and lists those that
do not hold, plus any field of the decision that does not match what the rule
prescribes (ring, peg, target, obstacle radius, order). For ``hold`` it lists
every rule whose preconditions *do* all hold (a hold is only valid when none
does). :func:`observation_conflicts` re-states the consistency conditions.

It is written by hand from DESIGN.md, never generated from ``rules.kb``, and shares
no code with the reasoners (only the types); the tests use it to validate both
backends, the backends never call it.
"""

from __future__ import annotations

from collections import Counter

from knowledge.types import Decision, Observation, to_millimetres

#: Obstacle radius (metres) around the pegs for each gesture (DESIGN.md, R2 and R3).
GRASP_OBSTACLE_RADIUS = 0.03
CARRY_OBSTACLE_RADIUS = 0.08
#: A carried ring is released above the peg's top by this much (metres).
RELEASE_CLEARANCE = 0.02
#: Peg height assumed when perception did not measure it (metres).
DEFAULT_PEG_HEIGHT = 0.10


def release_point(peg) -> tuple[float, float, float]:
    """Where a carried ring is released: above the peg top by ``RELEASE_CLEARANCE``."""
    x, y, z = peg.position
    height = DEFAULT_PEG_HEIGHT if peg.height is None else peg.height
    return (x, y, z + height + RELEASE_CLEARANCE)


def observation_conflicts(observation: Observation) -> list[str]:
    """The conflicting facts of ``observation`` (sorted; empty when consistent)."""
    conflicts = set()
    ring_colors = Counter(r.color for r in observation.rings)
    peg_colors = Counter(p.color for p in observation.pegs)
    conflicts |= {f"two rings of color {c}" for c, n in ring_colors.items() if n > 1}
    conflicts |= {f"two pegs of color {c}" for c, n in peg_colors.items() if n > 1}
    conflicts |= {f"ring {c} has no peg of its color" for c in ring_colors if c not in peg_colors}
    if observation.sequence is not None:
        listed = Counter(observation.sequence)
        conflicts |= {f"sequence names unknown color {c}" for c in listed if c not in ring_colors}
        conflicts |= {f"sequence names color {c} twice" for c, n in listed.items() if n > 1}
        conflicts |= {f"sequence omits ring {c}" for c in ring_colors if c not in listed}
    last = observation.last_action
    if last is not None and last.ring is not None:
        if last.ring not in ring_colors:
            conflicts.add(f"last_action names unknown ring {last.ring}")
        on_peg = any(r.color == last.ring and r.on_peg for r in observation.rings)
        if observation.tracking is True and on_peg:
            conflicts.add(f"ring {last.ring} is on_peg and tracked in the gripper")
    return sorted(conflicts)


def ring_order(observation: Observation) -> tuple[str, ...]:
    """R1's classification: the sequence, else nearest to the base (xy, mm) first, then color."""
    if observation.sequence is not None:
        return observation.sequence

    def key(ring):
        x, y, _ = to_millimetres(ring.position)
        return (x * x + y * y, ring.color)

    return tuple(r.color for r in sorted(observation.rings, key=key))


def next_ring(observation: Observation) -> str | None:
    """The first ring of the order that is not on its peg (None when all are)."""
    placed = {r.color for r in observation.rings if r.on_peg}
    return next((c for c in ring_order(observation) if c not in placed), None)


def _is(last, name: str, statuses: tuple[str, ...]) -> bool:
    return last is not None and last.name == name and last.status in statuses


def rule_preconditions(observation: Observation) -> dict[str, list[tuple[str, bool]]]:
    """Per rule, its preconditions as (statement, holds) pairs, in the table's words.

    A rule fires when all its pairs hold; alternatives are folded into one statement.
    """
    obs, last = observation, observation.last_action
    ee, gripper, tracking = obs.robot.ee_at_start, obs.robot.gripper, obs.tracking
    upcoming = next_ring(obs)
    on_peg = {r.color for r in obs.rings if r.on_peg}
    no_ring_action = last is None or last.name == "move_to_start"
    grasp_trigger = (
        (ee and no_ring_action)
        or _is(last, "carry_and_leave", ("done",))
        or _is(last, "drop", ("done",))
        or (
            _is(last, "move_and_grasp", ("running", "failed"))
            # or of a ring that fell onto its peg meanwhile (the README's reading)
            and (last.ring == upcoming or last.ring in on_peg)
        )
    )
    carry_trigger = _is(last, "move_and_grasp", ("done",)) or (
        _is(last, "carry_and_leave", ("running", "failed")) and tracking is True
    )
    return {
        "R0": [
            (
                "nothing has run yet or move_to_start is running",
                last is None or _is(last, "move_to_start", ("running",)),
            ),
            ("end-effector is not at start", not ee),
            ("gripper is open", gripper == "open"),
        ],
        "R2": [
            ("gripper is open", gripper == "open"),
            ("a next ring exists", upcoming is not None),
            (
                "at start with no ring action yet, carry_and_leave/drop done, or "
                "move_and_grasp of the next ring or of a ring on its peg running or failed",
                bool(grasp_trigger),
            ),
        ],
        "R3": [
            ("gripper is closed", gripper == "closed"),
            (
                "move_and_grasp done, or carry_and_leave running/failed with tracking true",
                bool(carry_trigger),
            ),
        ],
        "R4": [
            ("last action carry_and_leave is done", _is(last, "carry_and_leave", ("done",))),
            ("gripper is open", gripper == "open"),
            ("every ring is on its peg", all(r.on_peg for r in obs.rings)),
        ],
        "R5": [
            ("carry_and_leave is running", _is(last, "carry_and_leave", ("running",))),
            ("tracking is false", tracking is False),
        ],
        "drop": [("drop is running", _is(last, "drop", ("running",)))],
    }


def _expected_fields(observation: Observation, rule: str) -> dict:
    last = observation.last_action
    if rule == "R2":
        color = next_ring(observation)
        ring = next(r for r in observation.rings if r.color == color)
        return {
            "action": "move_and_grasp",
            "ring": color,
            "peg": None,
            "target": ring.grasp_point,
            "obstacle_radius": GRASP_OBSTACLE_RADIUS,
            "order": ring_order(observation),
        }
    if rule == "R3":
        peg = next((p for p in observation.pegs if p.color == last.ring), None)
        return {
            "action": "carry_and_leave",
            "ring": last.ring,
            "peg": last.ring,
            "target": None if peg is None else release_point(peg),
            "obstacle_radius": CARRY_OBSTACLE_RADIUS,
            "order": None,
        }
    action = {"R0": "move_to_start", "R4": "end", "R5": "drop", "drop": "drop"}[rule]
    ring = last.ring if action == "drop" else None
    return {
        "action": action,
        "ring": ring,
        "peg": None,
        "target": None,
        "obstacle_radius": None,
        "order": None,
    }


def conflicts(observation: Observation) -> list[str]:
    """The harness's entry point: :func:`observation_conflicts`."""
    return observation_conflicts(observation)


def check(observation: Observation, decision: Decision) -> list[str]:
    """The harness's entry point: :func:`check_decision`."""
    return check_decision(observation, decision)


def check_decision(observation: Observation, decision: Decision) -> list[str]:
    """The violated preconditions of ``decision`` on ``observation`` (empty = valid).

    Parameters
    ----------
    observation : Observation
        the snapshot the decision was taken on.
    decision : Decision
        the decision to validate.

    Returns
    -------
    list of str
        one sentence per violated precondition or mismatching decision field.
    """
    conflicts = observation_conflicts(observation)
    if conflicts:
        return [f"observation is inconsistent: {c}" for c in conflicts]
    rules = rule_preconditions(observation)
    if decision.action == "hold":
        problems = [
            f"hold, but rule {rule} applies"
            for rule, pre in rules.items()
            if all(h for _, h in pre)
        ]
        if decision.rule not in (None, "hold"):
            problems.append(f"hold must name rule 'hold', got {decision.rule!r}")
        return problems
    if decision.rule not in rules:
        return [f"decision names unknown rule {decision.rule!r}"]
    problems = [
        f"{decision.rule}: precondition fails: {statement}"
        for statement, holds in rules[decision.rule]
        if not holds
    ]
    if problems:
        return problems
    for name, value in _expected_fields(observation, decision.rule).items():
        if getattr(decision, name) != value:
            problems.append(
                f"{decision.rule}: {name} should be {value!r}, got {getattr(decision, name)!r}"
            )
    return problems
