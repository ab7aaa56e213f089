"""Ring transfer's finite state space (the exhaustive differential) and random states.

:func:`exhaustive` (2 or 3 rings: red, green, blue) is every observation over the finite
vocabulary: the two grippers x the two at-start flags x tracking (null, true, false) x
the last action (none; move_to_start or end with each status; every ring action by each
arm on each ring with each status, a hand-over to the other arm) x each ring's place --
on its grey start peg, on its target peg, or on no peg lying on the left side, the
right side or at the centre, its reach the arms whose workspace holds that place -- x
the order (no sequence, or the rings reversed as the sequence). 2 rings: 160,800 states;
3 rings: 1,164,000.

:func:`sample` draws random observations of an N-ring task (N <= 4) on random layouts for
benchmarks: rings anywhere on their pegs or on the board, random facts.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Sequence

import numpy as np

from knowledge.types import Observation

from . import scenarios as s

STATUSES = ("running", "done", "failed")
RING_ACTIONS = ("move_and_grasp", "extract", "carry_and_leave", "drop")
ARMS = ("left", "right")
#: Places of a ring on no peg: the left side, the right side, the centre (both arms reach).
LOOSE = ((0.55, 0.15), (0.55, -0.15), (0.52, 0.0))
SIZES = (2, 3)
#: Task sizes of ``surgkb bench knowledge --task ring_transfer``.
BENCH_SIZES = (4,)
#: Task sizes of ``surgkb compare``'s scaling study; :func:`sample` colors at most four.
#: What the task sizes count.
SIZE_UNIT = "rings"
SCALING_SIZES = (1, 2, 3, 4)
MAX_OBJECTS = 4


def last_actions(colors) -> list[tuple | None]:
    """Every last action over the vocabulary (a hand-over gives to the other arm)."""
    found: list[tuple | None] = [None]
    found += [(name, None, None, None, st) for name in ("move_to_start", "end") for st in STATUSES]
    for name, arm, ring, st in itertools.product(RING_ACTIONS, ARMS, colors, STATUSES):
        found.append((name, arm, ring, None, st))
    for arm, ring, st in itertools.product(ARMS, colors, STATUSES):
        found.append(("handover", arm, ring, "right" if arm == "left" else "left", st))
    return found


def _ring(color: str, place: int) -> dict:
    """Ring ``color`` at place 0 (its grey peg), 1 (its target peg) or 2-4 (loose)."""
    if place == 0:
        peg, (x, y, _) = s.GREY[color]
    elif place == 1:
        peg, (x, y, _) = f"{color}_peg", s.TARGETS[color]
    else:
        peg, (x, y) = None, LOOSE[place - 2]
    position = [x, y, s.BOARD_Z]
    return {
        "color": color,
        "position": position,
        "grasp_point": s.grasp_point(position),
        "on_peg": peg,
        "reach": s.reach_of((x, y)),
    }


def _pegs(colors) -> list[dict]:
    script = s._Script(colors)
    return script.pegs()


def observation(colors, grippers, at_start, tracking, last, places, sequence) -> Observation:
    return Observation.from_json(
        {
            "task": "ring_transfer",
            "arms": [
                {"name": a, "at_start": st, "gripper": g}
                for a, st, g in zip(ARMS, at_start, grippers, strict=True)
            ],
            "rings": [_ring(c, p) for c, p in zip(colors, places, strict=True)],
            "pegs": _pegs(colors),
            "handover_point": list(s.HANDOVER),
            "sequence": sequence,
            "tracking": tracking,
            "last_action": None
            if last is None
            else dict(zip(("name", "arm", "ring", "to_arm", "status"), last, strict=True)),
        }
    )


class StateSpace(Sequence[Observation]):
    """The ``size``-ring space (see the module docstring) as a sequence: ``space[i]`` is
    the ``i``-th observation of :func:`exhaustive`'s order, built on demand, so a sweep can
    take a stride or a seeded sample of a million states without building the rest."""

    def __init__(self, size: int = 2):
        self.colors = ("red", "green", "blue")[:size]
        self._axes = (
            tuple(itertools.product(("open", "closed"), repeat=2)),
            tuple(itertools.product((False, True), repeat=2)),
            (None, True, False),
            tuple(last_actions(self.colors)),
            tuple(itertools.product(range(5), repeat=size)),
            (None, list(reversed(self.colors))),
        )

    def __len__(self) -> int:
        return math.prod(len(axis) for axis in self._axes)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        if not -len(self) <= index < len(self):
            raise IndexError(index)
        index %= len(self)
        values = []
        for axis in reversed(self._axes):  # the last axis varies fastest, as in product()
            index, at = divmod(index, len(axis))
            values.append(axis[at])
        return observation(self.colors, *reversed(values))


def exhaustive(size: int = 2) -> Iterator[Observation]:
    """Every observation of the ``size``-ring space (see the module docstring)."""
    return iter(StateSpace(size))


def sample(
    rng: np.random.Generator, n_objects: int, count: int, *, one_task: bool = False
) -> list[Observation]:
    """``count`` random observations of an ``n_objects``-ring task (at most 4), each on
    its own layout: rings on their grey peg, their target peg or anywhere on the board;
    the grippers, start flags, tracking, sequence and last action drawn uniformly."""
    colors = list(s.COLORS[:n_objects])
    task_sequence = list(rng.permutation(colors))
    names = (None, "move_to_start", "end", *RING_ACTIONS, "handover")
    found = []
    for _ in range(count):
        rings = []
        for c in colors:
            where = rng.integers(3)
            if where < 2:
                ring = _ring(c, int(where))
            else:
                x, y = rng.uniform((0.32, -0.28), (0.68, 0.28)).round(4)
                ring = {**_ring(c, 2), "position": [float(x), float(y), s.BOARD_Z]}
                ring["grasp_point"], ring["reach"] = (
                    s.grasp_point(ring["position"]),
                    s.reach_of((x, y)),
                )
            rings.append(ring)
        name = names[rng.integers(len(names))]
        last = None
        if name in ("move_to_start", "end"):
            last = {
                "name": name,
                "arm": None,
                "ring": None,
                "to_arm": None,
                "status": STATUSES[rng.integers(3)],
            }
        elif name is not None:
            arm = ARMS[rng.integers(2)]
            to = ("right" if arm == "left" else "left") if name == "handover" else None
            last = {
                "name": name,
                "arm": arm,
                "ring": colors[rng.integers(n_objects)],
                "to_arm": to,
                "status": STATUSES[rng.integers(3)],
            }
        drawn = task_sequence if one_task else list(rng.permutation(colors))
        found.append(
            Observation.from_json(
                {
                    "task": "ring_transfer",
                    "arms": [
                        {
                            "name": a,
                            "at_start": bool(rng.random() < 0.5),
                            "gripper": ("open", "closed")[rng.integers(2)],
                        }
                        for a in ARMS
                    ],
                    "rings": rings,
                    "pegs": _pegs(colors),
                    "handover_point": list(s.HANDOVER),
                    "sequence": drawn if rng.random() < 0.5 else None,
                    "tracking": (None, True, False)[rng.integers(3)],
                    "last_action": last,
                }
            )
        )
    return found
