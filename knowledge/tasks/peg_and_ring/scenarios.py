"""Scripted peg-and-ring episodes, and the rings and pegs of its state space.

An episode is a list of :class:`Step` s: the observation a worker would post, and
the action (and ring) that DESIGN.md's rules prescribe for it. The geometry is the
simulated board's (metres, robot base frame): rings lie at z = 0.01 in the
workspace x in [0.35, 0.65], y in [-0.25, 0.25]; pegs are 0.10 m tall; perception's
grasp point is on the ring's rim, 0.015 m from its centre towards the base.

- :func:`full_task` : the whole task in a given ring order (all 6 in :func:`episodes`),
- :func:`drop_and_regrasp` : the ring falls during the carry, ``drop``, then the same ring again,
- :func:`missed_grasp` : a grasp that failed is retried on the same ring,
- :func:`moved_ring` : a ring moved while it is being grasped keeps the decision, new target.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

from knowledge.harness import Episode, Step
from knowledge.types import Observation

COLORS = ("red", "green", "blue")
#: Ring centres on the board; nearest to the base first is green, red, blue.
RING_POSITIONS = {
    "red": (0.42, -0.12, 0.01),
    "green": (0.38, 0.08, 0.01),
    "blue": (0.50, 0.18, 0.01),
}
PEG_POSITIONS = {
    "red": (0.58, -0.15, 0.0),
    "green": (0.60, 0.0, 0.0),
    "blue": (0.58, 0.15, 0.0),
}
PEG_HEIGHT = 0.10
GRASP_OFFSET = 0.015
BOARD_Z = 0.01
#: Order without a sequence: nearest to the base in the xy-plane first.
DISTANCE_ORDER = ("green", "red", "blue")


def _grasp_point(position: Sequence[float]) -> tuple[float, float, float]:
    x, y, z = position
    norm = (x * x + y * y) ** 0.5
    return (round(x - GRASP_OFFSET * x / norm, 4), round(y - GRASP_OFFSET * y / norm, 4), z)


def board_ring(color: str, position: Sequence[float], on_peg: bool = False) -> dict:
    """A ring (JSON) lying at ``position`` with perception's grasp point on its rim."""
    position = [float(v) for v in position]
    return {
        "color": color,
        "position": position,
        "grasp_point": list(_grasp_point(position)),
        "on_peg": on_peg,
    }


def peg(color: str, position: Sequence[float] | None = None) -> dict:
    """A peg (JSON) of the board, at its place unless ``position`` is given."""
    return {
        "color": color,
        "position": list(position or PEG_POSITIONS[color]),
        "height": PEG_HEIGHT,
    }


def on_peg(color: str) -> dict:
    """Ring ``color`` (JSON) sitting on its peg."""
    x, y, _ = PEG_POSITIONS[color]
    return board_ring(color, (x, y, BOARD_Z), on_peg=True)


def observation(
    rings: Sequence[dict],
    pegs: Sequence[dict],
    *,
    ee_at_start: bool = False,
    gripper: str = "open",
    sequence: Sequence[str] | None = None,
    tracking: bool | None = None,
    last: tuple[str, str | None, str] | None = None,
) -> Observation:
    """A peg-and-ring observation from its parts (``last``: name, ring, status)."""
    return Observation.from_json(
        {
            "robot": {"ee_at_start": ee_at_start, "gripper": gripper},
            "rings": list(rings),
            "pegs": list(pegs),
            "sequence": None if sequence is None else list(sequence),
            "tracking": tracking,
            "last_action": None
            if last is None
            else {"name": last[0], "ring": last[1], "status": last[2]},
        },
        task="peg_and_ring",
    )


def _in_gripper(color: str, fraction: float) -> dict:
    """A ring carried from its board place towards its peg, ``fraction`` of the way, lifted."""
    (ax, ay, _), (bx, by, _) = RING_POSITIONS[color], PEG_POSITIONS[color]
    position = (ax + (bx - ax) * fraction, ay + (by - ay) * fraction, BOARD_Z + 0.12)
    return board_ring(color, tuple(round(v, 4) for v in position))


class _Script:
    """Builds an episode: keeps the ring placement and records observation + expectation."""

    def __init__(self, sequence: Sequence[str] | None):
        self.sequence = None if sequence is None else tuple(sequence)
        self.rings = {c: board_ring(c, RING_POSITIONS[c]) for c in COLORS}
        self.pegs = [peg(c) for c in COLORS]
        self.steps: list[Step] = []

    def observe(
        self,
        expect: tuple[str, str | None],
        ee_at_start: bool = False,
        gripper: str = "open",
        tracking: bool | None = None,
        last: tuple[str, str | None, str] | None = None,
    ) -> None:
        action, ring = expect
        snapshot = observation(
            [self.rings[c] for c in COLORS],
            self.pegs,
            ee_at_start=ee_at_start,
            gripper=gripper,
            sequence=self.sequence,
            tracking=tracking,
            last=last,
        )
        self.steps.append(Step(snapshot, action, {"ring": ring}))

    def start(self, first: str) -> None:
        self.observe(("move_to_start", None))
        self.observe(("move_to_start", None), last=("move_to_start", None, "running"))
        self.observe(
            ("move_and_grasp", first), ee_at_start=True, last=("move_to_start", None, "done")
        )

    def grasp(self, color: str) -> None:
        self.observe(("move_and_grasp", color), last=("move_and_grasp", color, "running"))
        self.rings[color] = _in_gripper(color, 0.0)
        self.observe(
            ("carry_and_leave", color),
            gripper="closed",
            tracking=True,
            last=("move_and_grasp", color, "done"),
        )

    def carry(self, color: str, following: str | None) -> None:
        self.rings[color] = _in_gripper(color, 0.5)
        self.observe(
            ("carry_and_leave", color),
            gripper="closed",
            tracking=True,
            last=("carry_and_leave", color, "running"),
        )
        self.rings[color] = on_peg(color)
        expect = ("end", None) if following is None else ("move_and_grasp", following)
        self.observe(expect, last=("carry_and_leave", color, "done"))

    def place_all(self, order: Sequence[str]) -> None:
        """Grasp and carry every ring of ``order`` onto its peg, then ``end``."""
        for i, color in enumerate(order):
            self.grasp(color)
            self.carry(color, order[i + 1] if i + 1 < len(order) else None)


def full_task(sequence: Sequence[str] | None) -> Episode:
    """All rings onto their pegs in ``sequence`` (None: the reasoner's distance order)."""
    order = DISTANCE_ORDER if sequence is None else tuple(sequence)
    script = _Script(sequence)
    script.start(order[0])
    script.place_all(order)
    name = "full task, " + ("distance order" if sequence is None else "order " + "-".join(order))
    return Episode(name, tuple(script.steps))


def _started(sequence: Sequence[str]) -> tuple[_Script, str]:
    """A script of an explicit ``sequence`` that moved to start, and the first ring."""
    script = _Script(sequence)
    script.start(script.sequence[0])
    return script, script.sequence[0]


def _first_dropped_in_its_carry(
    sequence: Sequence[str], fell_at: Sequence[float]
) -> tuple[_Script, str]:
    """The first ring grasped and carried until it falls at ``fell_at``; the drop done, the
    robot is sent to grasp it again."""
    script, first = _started(sequence)
    script.grasp(first)
    script.rings[first] = _in_gripper(first, 0.4)
    script.observe(
        ("carry_and_leave", first),
        gripper="closed",
        tracking=True,
        last=("carry_and_leave", first, "running"),
    )
    script.rings[first] = board_ring(first, fell_at)
    script.observe(
        ("drop", first),
        gripper="closed",
        tracking=False,
        last=("carry_and_leave", first, "running"),
    )
    script.observe(("drop", first), gripper="closed", last=("drop", first, "running"))
    script.observe(("move_and_grasp", first), last=("drop", first, "done"))
    return script, first


def drop_and_regrasp(sequence: Sequence[str] = COLORS) -> Episode:
    """The first ring falls during the carry: drop, re-grasp the same ring, finish the task."""
    script, _ = _first_dropped_in_its_carry(sequence, (0.52, -0.05, BOARD_Z))
    script.place_all(script.sequence)
    return Episode("drop during carry and re-grasp", tuple(script.steps))


def fell_onto_its_peg(sequence: Sequence[str] = COLORS) -> Episode:
    """The first ring, dropped beside its peg, falls around it while it is approached again:
    it is on its peg, so the next ring is grasped (the README's reading of R2)."""
    x, y, _ = PEG_POSITIONS[sequence[0]]
    script, first = _first_dropped_in_its_carry(sequence, (x + 0.03, y, BOARD_Z + 0.02))
    script.observe(("move_and_grasp", first), last=("move_and_grasp", first, "running"))
    script.rings[first] = on_peg(first)
    rest = script.sequence[1:]
    script.observe(("move_and_grasp", rest[0]), last=("move_and_grasp", first, "running"))
    script.place_all(rest)
    return Episode("a dropped ring falls onto its peg while re-grasped", tuple(script.steps))


def missed_grasp(sequence: Sequence[str] = COLORS) -> Episode:
    """The first grasp misses (``move_and_grasp`` failed): the same ring is grasped again."""
    script, first = _started(sequence)
    script.observe(("move_and_grasp", first), last=("move_and_grasp", first, "running"))
    script.observe(("move_and_grasp", first), last=("move_and_grasp", first, "failed"))
    script.place_all(script.sequence)
    return Episode("missed grasp", tuple(script.steps))


def moved_ring(sequence: Sequence[str] = COLORS) -> Episode:
    """The ring being grasped is pushed away: still ``move_and_grasp`` of it, new target."""
    script, first = _started(sequence)
    script.observe(("move_and_grasp", first), last=("move_and_grasp", first, "running"))
    script.rings[first] = board_ring(first, (0.46, -0.20, BOARD_Z))
    script.observe(("move_and_grasp", first), last=("move_and_grasp", first, "running"))
    script.grasp(first)
    return Episode("ring moved while grasping", tuple(script.steps))


def episodes() -> list[Episode]:
    """Every scripted episode: the task in all 6 orders and without a sequence, and the faults."""
    tasks = [full_task(order) for order in itertools.permutations(COLORS)]
    return [
        *tasks,
        full_task(None),
        drop_and_regrasp(),
        fell_onto_its_peg(),
        missed_grasp(),
        moved_ring(),
    ]
