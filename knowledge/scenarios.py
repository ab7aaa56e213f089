"""Scripted peg-and-ring episodes and the exhaustive 3-ring state space.

An episode is a list of :class:`Step` s: the observation a worker would post, and
the action (and ring) that DESIGN.md's rules prescribe for it. The geometry is the
simulated board's (metres, robot base frame): rings lie at z = 0.01 in the
workspace x in [0.35, 0.65], y in [-0.25, 0.25]; pegs are 0.10 m tall; perception's
grasp point is on the ring's rim, 0.015 m from its centre towards the base.

- :func:`full_task` : the whole task in a given ring order (all 6 in :func:`episodes`),
- :func:`drop_and_regrasp` : the ring falls during the carry, ``drop``, then the same ring again,
- :func:`missed_grasp` : a grasp that failed is retried on the same ring,
- :func:`moved_ring` : a ring moved while it is being grasped keeps the decision, new target,
- :func:`exhaustive_observations` : every 3-ring observation over the finite vocabulary.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace

from knowledge.types import (
    EXECUTED_ACTIONS,
    RING_ACTIONS,
    STATUSES,
    LastAction,
    Observation,
    Peg,
    Ring,
    Robot,
)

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


@dataclass(frozen=True)
class Step:
    """One observation and the decision the rules prescribe for it."""

    observation: Observation
    action: str
    ring: str | None


@dataclass(frozen=True)
class Episode:
    name: str
    steps: tuple[Step, ...]


def _grasp_point(position: Sequence[float]) -> tuple[float, float, float]:
    x, y, z = position
    norm = (x * x + y * y) ** 0.5
    return (round(x - GRASP_OFFSET * x / norm, 4), round(y - GRASP_OFFSET * y / norm, 4), z)


def board_ring(color: str, position: Sequence[float], on_peg: bool = False) -> Ring:
    """A ring lying at ``position`` with perception's grasp point on its rim."""
    position = tuple(float(v) for v in position)
    return Ring(color, position, _grasp_point(position), on_peg)


def _on_peg(color: str) -> Ring:
    x, y, _ = PEG_POSITIONS[color]
    return board_ring(color, (x, y, BOARD_Z), on_peg=True)


def _in_gripper(color: str, fraction: float) -> Ring:
    """A ring carried from its board place towards its peg, ``fraction`` of the way, lifted."""
    (ax, ay, _), (bx, by, _) = RING_POSITIONS[color], PEG_POSITIONS[color]
    position = (ax + (bx - ax) * fraction, ay + (by - ay) * fraction, BOARD_Z + 0.12)
    return board_ring(color, tuple(round(v, 4) for v in position))


class _Script:
    """Builds an episode: keeps the ring placement and records observation + expectation."""

    def __init__(self, sequence: Sequence[str] | None):
        self.sequence = None if sequence is None else tuple(sequence)
        self.rings = {c: board_ring(c, RING_POSITIONS[c]) for c in COLORS}
        self.pegs = tuple(Peg(c, PEG_POSITIONS[c], PEG_HEIGHT) for c in COLORS)
        self.steps: list[Step] = []

    def observe(
        self,
        expect: tuple[str, str | None],
        ee_at_start: bool = False,
        gripper: str = "open",
        tracking: bool | None = None,
        last: tuple[str, str | None, str] | None = None,
    ) -> None:
        observation = Observation(
            robot=Robot(ee_at_start, gripper),
            rings=tuple(self.rings[c] for c in COLORS),
            pegs=self.pegs,
            sequence=self.sequence,
            tracking=tracking,
            last_action=None if last is None else LastAction(*last),
        )
        self.steps.append(Step(observation, *expect))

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
        self.rings[color] = _on_peg(color)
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


def drop_and_regrasp(sequence: Sequence[str] = COLORS) -> Episode:
    """The first ring falls during the carry: drop, re-grasp the same ring, finish the task."""
    script, first = _started(sequence)
    script.grasp(first)
    script.rings[first] = _in_gripper(first, 0.4)
    script.observe(
        ("carry_and_leave", first),
        gripper="closed",
        tracking=True,
        last=("carry_and_leave", first, "running"),
    )
    script.rings[first] = board_ring(first, (0.52, -0.05, BOARD_Z))  # where it fell
    script.observe(
        ("drop", first),
        gripper="closed",
        tracking=False,
        last=("carry_and_leave", first, "running"),
    )
    script.observe(("drop", first), gripper="closed", last=("drop", first, "running"))
    script.observe(("move_and_grasp", first), last=("drop", first, "done"))
    script.place_all(script.sequence)
    return Episode("drop during carry and re-grasp", tuple(script.steps))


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
    return [*tasks, full_task(None), drop_and_regrasp(), missed_grasp(), moved_ring()]


def last_actions(colors: Sequence[str] = COLORS) -> list[LastAction | None]:
    """Every ``last_action`` over the vocabulary: None, and each name x ring x status."""
    result: list[LastAction | None] = [None]
    for name in EXECUTED_ACTIONS:
        rings = colors if name in RING_ACTIONS else (None,)
        result += [LastAction(name, ring, s) for ring in rings for s in STATUSES]
    return result


def exhaustive_observations(
    sequence: Sequence[str] = ("blue", "red", "green"),
) -> Iterator[Observation]:
    """Every 3-ring observation over the finite vocabulary.

    gripper x ee_at_start x tracking {None, True, False} x last_action (see
    :func:`last_actions`) x which rings are on their pegs x {no sequence, ``sequence``}:
    2 * 2 * 3 * 34 * 8 * 2 = 6528 observations. Some are inconsistent (a tracked ring
    on its peg) and must be rejected by every backend.
    """
    pegs = tuple(Peg(c, PEG_POSITIONS[c], PEG_HEIGHT) for c in COLORS)
    board = {c: board_ring(c, RING_POSITIONS[c]) for c in COLORS}
    placed = {c: _on_peg(c) for c in COLORS}
    for gripper, ee, tracking, last, on_pegs, seq in itertools.product(
        ("open", "closed"),
        (False, True),
        (None, True, False),
        last_actions(),
        itertools.product((False, True), repeat=len(COLORS)),
        (None, tuple(sequence)),
    ):
        rings = tuple(placed[c] if on else board[c] for c, on in zip(COLORS, on_pegs, strict=True))
        yield Observation(Robot(ee, gripper), rings, pegs, seq, tracking, last)


def relabel(observation: Observation, colors: dict[str, str]) -> Observation:
    """The same observation with ring/peg colors renamed by ``colors`` (old -> new)."""
    last = observation.last_action
    return replace(
        observation,
        rings=tuple(replace(r, color=colors.get(r.color, r.color)) for r in observation.rings),
        pegs=tuple(replace(p, color=colors.get(p.color, p.color)) for p in observation.pegs),
        sequence=None
        if observation.sequence is None
        else tuple(colors.get(c, c) for c in observation.sequence),
        last_action=last
        if last is None or last.ring is None
        else replace(last, ring=colors.get(last.ring, last.ring)),
    )
