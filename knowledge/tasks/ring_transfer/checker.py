"""Ring transfer's independent checker, in plain Python, from TASKS.md's rules Q0-Q7.

:func:`conflicts` re-states TASKS.md's list of inconsistent observations (with the
sentences of this package's vocabulary and rules, so that lists can be compared);
:func:`check` re-states the preconditions of the decision's rule and the fields it
prescribes, and for ``hold`` lists every row whose preconditions do all hold. Written
by hand from TASKS.md, never generated from ``rules.kb``; the backends never call it.
"""

from __future__ import annotations

from collections import Counter
from itertools import pairwise

from knowledge.types import Decision, Observation, to_millimetres

GRASP_RADIUS = 0.03
CARRY_RADIUS = 0.08
RELEASE_CLEARANCE = 0.02
LIFT = 0.14
DEFAULT_PEG_HEIGHT = 0.10
RING_ACTIONS = ("move_and_grasp", "extract", "carry_and_leave", "handover", "drop")
ARMS = ("left", "right")


def _other(arm: str) -> str:
    return "right" if arm == "left" else "left"


def target_peg(obs: Observation, color: str):
    """The peg of the ring's color (never a grey one), or None."""
    return next((p for p in obs.pegs if p.color == color and color != "grey"), None)


def placed(obs: Observation, ring) -> bool:
    peg = target_peg(obs, ring.color)
    return peg is not None and ring.on_peg == peg.id


def conflicts(obs: Observation) -> list[str]:
    found: set[str] = set()
    arms = Counter(a.name for a in obs.arms)
    rings = Counter(r.color for r in obs.rings)
    pegs = Counter(p.id for p in obs.pegs)
    found |= {f"two arms named {a}" for a, n in arms.items() if n > 1}
    if set(arms) != set(ARMS):
        found.add("the arms are not exactly left and right")
    found |= {f"two rings of color {c}" for c, n in rings.items() if n > 1}
    found |= {f"two pegs with id {p}" for p, n in pegs.items() if n > 1}
    colors = Counter(p.color for p in obs.pegs)
    found |= {f"two pegs of color {c}" for c, n in colors.items() if n > 1 and c != "grey"}
    for ring in obs.rings:
        if target_peg(obs, ring.color) is None:
            found.add(f"ring {ring.color} has no peg of its color")
        if ring.on_peg is not None and ring.on_peg not in pegs:
            found.add(f"ring {ring.color} is on unknown peg {ring.on_peg}")
    for kind, items, key in (("ring", obs.rings, "color"), ("peg", obs.pegs, "id")):
        for item in items:
            name = getattr(item, key)
            if not item.reach:
                found.add(f"{kind} {name} has an empty reach")
            for arm, n in Counter(item.reach).items():
                if arm not in arms:
                    found.add(f"{kind} {name}'s reach names unknown arm {arm}")
                if n > 1:
                    found.add(f"{kind} {name}'s reach names arm {arm} twice")
    on = sorted((r.on_peg, r.color) for r in obs.rings if r.on_peg is not None)
    for (peg, c), (peg2, d) in pairwise(on):
        if peg == peg2:
            found.add(f"rings {c} and {d} are on one peg")
    if obs.sequence is not None:
        listed = Counter(obs.sequence)
        found |= {f"sequence names unknown ring {c}" for c in listed if c not in rings}
        found |= {f"sequence names ring {c} twice" for c, n in listed.items() if n > 1}
        found |= {f"sequence omits ring {c}" for c in rings if c not in listed}
    last = obs.last_action
    closed = {a.name for a in obs.arms if a.gripper == "closed"}
    if set(ARMS) <= closed and not (
        last is not None
        and (
            (last.name == "handover" and last.status in ("running", "failed"))
            or (last.name, last.status) == ("drop", "running")
        )
    ):
        found.add("both grippers are closed")
    if last is not None:
        if last.arm is not None and last.arm not in arms:
            found.add(f"last_action names unknown arm {last.arm}")
        if last.ring is not None and last.ring not in rings:
            found.add(f"last_action names unknown ring {last.ring}")
        if last.to_arm is not None and last.to_arm not in arms:
            found.add(f"last_action's to_arm names unknown arm {last.to_arm}")
        if last.name in RING_ACTIONS:
            if last.arm is None:
                found.add(f"last_action {last.name} names no arm")
            if last.ring is None:
                found.add(f"last_action {last.name} names no ring")
        else:
            if last.arm is not None:
                found.add(f"last_action {last.name} names an arm")
            if last.ring is not None:
                found.add(f"last_action {last.name} names a ring")
        if last.to_arm is not None and last.name != "handover":
            found.add(f"last_action {last.name} names a to_arm")
        if last.name == "handover":
            if last.to_arm is None:
                found.add("last_action handover names no to_arm")
            elif last.to_arm == last.arm:
                found.add(f"last_action handover gives to its own arm {last.arm}")
        if (
            obs.tracking is True
            and last.name in ("carry_and_leave", "handover")
            and last.status in ("running", "failed")
        ):
            ring = next((r for r in obs.rings if r.color == last.ring), None)
            target = None if ring is None else target_peg(obs, ring.color)
            if (
                ring is not None
                and ring.on_peg is not None
                and (target is None or ring.on_peg != target.id)
            ):
                found.add(
                    f"ring {ring.color} is tracked while on peg {ring.on_peg}, not its target"
                )
    return sorted(found)


def order(obs: Observation) -> tuple[str, ...]:
    """The sequence, else by squared xy distance (mm) to the hand-over point, ties by color."""
    if obs.sequence is not None:
        return tuple(obs.sequence)
    hx, hy, _ = to_millimetres(obs.handover_point)

    def key(ring):
        x, y, _ = to_millimetres(ring.position)
        return ((x - hx) ** 2 + (y - hy) ** 2, ring.color)

    return tuple(r.color for r in sorted(obs.rings, key=key))


def next_ring(obs: Observation):
    by_color = {r.color: r for r in obs.rings}
    return next((by_color[c] for c in order(obs) if not placed(obs, by_color[c])), None)


def reaches_target(obs: Observation, arm: str, ring) -> bool:
    peg = target_peg(obs, ring.color)
    return peg is not None and arm in peg.reach


def grasping_arm(obs: Observation, ring) -> str | None:
    if len(set(ring.reach)) == 1:
        return ring.reach[0]
    if not ring.reach:
        return None
    reaching = [a for a in ARMS if reaches_target(obs, a, ring)]
    return reaching[0] if len(reaching) == 1 else "left"


def _rows(obs: Observation) -> dict[str, dict | None]:
    """Per row of TASKS.md's table, the decision it prescribes (None: it does not apply)."""
    last = obs.last_action
    state = None if last is None else (last.name, last.status)
    grippers = {a.name: a.gripper for a in obs.arms}
    both_open = all(g == "open" for g in grippers.values())
    no_ring_action = last is None or last.name == "move_to_start"
    ring = (
        None
        if last is None or last.ring is None
        else next((r for r in obs.rings if r.color == last.ring), None)
    )
    rows: dict[str, dict | None] = {}

    q0 = (
        (last is None or state == ("move_to_start", "running"))
        and any(not a.at_start for a in obs.arms)
        and both_open
    )
    rows["Q0"] = {"action": "move_to_start"} if q0 else None

    q1 = all(a.at_start for a in obs.arms) and both_open and no_ring_action
    nxt = next_ring(obs)
    trigger = (
        q1
        or state in (("carry_and_leave", "done"), ("handover", "done"), ("drop", "done"))
        or (
            last is not None
            and last.name == "move_and_grasp"
            and last.status in ("running", "failed")
            and nxt is not None
            # or of a ring that fell onto its target peg meanwhile (the README's reading)
            and (last.ring == nxt.color or (ring is not None and placed(obs, ring)))
        )
    )
    rows["Q2"] = None
    if both_open and nxt is not None and trigger:
        rows["Q2"] = {
            "action": "move_and_grasp",
            "arm": grasping_arm(obs, nxt),
            "ring": nxt.color,
            "target": nxt.grasp_point,
            "radius": GRASP_RADIUS,
            "order": order(obs) if q1 else None,
        }

    def off_target(r) -> bool:
        target = target_peg(obs, r.color)
        return r.on_peg is not None and (target is None or r.on_peg != target.id)

    rows["Q3"] = None
    holding = ring is not None and last.arm is not None and grippers.get(last.arm) == "closed"
    if holding and (
        (state in (("move_and_grasp", "done"), ("extract", "done")) and off_target(ring))
        or (last.name == "extract" and last.status in ("running", "failed"))
    ):
        x, y, z = ring.grasp_point
        rows["Q3"] = {
            "action": "extract",
            "arm": last.arm,
            "ring": ring.color,
            "target": (x, y, z + LIFT),
            "radius": GRASP_RADIUS,
        }

    def carry(arm) -> dict | None:
        target = target_peg(obs, ring.color)
        if target is None or grippers.get(arm) != "closed" or arm not in target.reach:
            return None
        return _carry_fields(obs, ring, arm)

    rows["Q4"] = rows["leaving"] = rows["Q5"] = rows["Q6"] = rows["dropping"] = None
    if ring is not None and last.arm is not None:
        holder = None
        lifted = state in (("move_and_grasp", "done"), ("extract", "done")) and ring.on_peg is None
        carrying = (
            last.name == "carry_and_leave"
            and last.status in ("running", "failed")
            and obs.tracking is True
        )
        if lifted or carrying:
            holder = last.arm
        elif state == ("handover", "done") or (
            state == ("handover", "failed")
            and obs.tracking is True
            and grippers.get(last.arm) == "open"
        ):
            holder = last.to_arm
        if holder is not None:
            rows["Q4"] = carry(holder)
        if state == ("carry_and_leave", "running") and placed(obs, ring):
            rows["leaving"] = _carry_fields(obs, ring, last.arm)
        if not reaches_target(obs, last.arm, ring):
            handing = (
                state in (("move_and_grasp", "done"), ("extract", "done"))
                and ring.on_peg is None
                and grippers.get(last.arm) == "closed"
                and grippers.get(_other(last.arm)) == "open"
            )
            to = _other(last.arm) if handing else last.to_arm
            handing = (
                handing
                or (state == ("handover", "running") and obs.tracking is True)
                or (
                    state == ("handover", "failed")
                    and obs.tracking is True
                    and grippers.get(last.arm) == "closed"
                )
            )
            if handing:
                rows["Q5"] = {
                    "action": "handover",
                    "arm": last.arm,
                    "to_arm": to,
                    "ring": ring.color,
                    "target": obs.handover_point,
                    "radius": CARRY_RADIUS,
                }
        if (
            last.name in ("carry_and_leave", "handover")
            and last.status in ("running", "failed")
            and obs.tracking is False
            and not placed(obs, ring)
        ):
            rows["Q6"] = {"action": "drop", "arm": last.arm, "ring": ring.color}
        if state == ("drop", "running"):
            rows["dropping"] = {"action": "drop", "arm": last.arm, "ring": ring.color}
    q7 = (
        state == ("carry_and_leave", "done")
        and both_open
        and all(placed(obs, r) for r in obs.rings)
    )
    rows["Q7"] = {"action": "end"} if q7 else None
    return rows


def _carry_fields(obs: Observation, ring, arm: str) -> dict:
    """A finishing carry's fields (its arm withdrawing, the gripper as it may be)."""
    target = target_peg(obs, ring.color)
    x, y, z = target.position
    height = DEFAULT_PEG_HEIGHT if target.height is None else target.height
    return {
        "action": "carry_and_leave",
        "arm": arm,
        "ring": ring.color,
        "peg": target.id,
        "target": (x, y, z + height + RELEASE_CLEARANCE),
        "radius": CARRY_RADIUS,
    }


def check(obs: Observation, decision: Decision) -> list[str]:
    """The ways ``decision`` departs from what TASKS.md prescribes (empty: it is right)."""
    problems = conflicts(obs)
    if problems:
        return [f"observation is inconsistent: {c}" for c in problems]
    rows = {name: row for name, row in _rows(obs).items() if row is not None}
    if decision.action == "hold":
        return [f"hold, but row {name} applies" for name in rows]
    if decision.rule not in rows:
        return [f"row {decision.rule} does not apply (applicable: {sorted(rows)})"]
    row = rows[decision.rule]
    wanted = {
        "action": row["action"],
        "arm": row.get("arm"),
        "to_arm": row.get("to_arm"),
        "ring": row.get("ring"),
        "peg": row.get("peg"),
        "target": None if row.get("target") is None else tuple(row["target"]),
        "obstacle_radius": row.get("radius"),
        "order": row.get("order"),
    }
    got = {name: getattr(decision, name) for name in wanted}
    if got["target"] is not None:
        got["target"] = tuple(round(v, 9) for v in got["target"])
        wanted["target"] = tuple(round(v, 9) for v in wanted["target"])
    return [
        f"{decision.rule}: {k} should be {wanted[k]!r}, got {got[k]!r}"
        for k in wanted
        if got[k] != wanted[k]
    ]
