"""Peg-and-ring's finite state space (the exhaustive differential test) and random states.

:func:`exhaustive` is every 3-ring observation over the finite vocabulary, in every
ring order: gripper x end-effector at start x tracking {null, true, false} x last action
(null, or each name x ring x status: 34) x which rings are on their pegs (8) -- 3264
facts -- in each of 12 orders: the 6 layouts whose distance order (no sequence) is each
permutation of the colors, and the 6 sequences on one layout. Some states are
inconsistent (a tracked ring on its peg) and every backend must reject them.

:func:`sample` draws random observations of an N-ring task over the whole vocabulary,
on random layouts, for benchmarks and the larger differential checks.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import numpy as np

from knowledge.types import Observation

from . import scenarios as s

#: Statuses and executed actions of the vocabulary; the ring actions name a ring.
STATUSES = ("running", "done", "failed")
EXECUTED = ("move_to_start", "move_and_grasp", "carry_and_leave", "drop", "end")
RING_ACTIONS = ("move_and_grasp", "carry_and_leave", "drop")
#: Ring places of the scripted board, nearest to the base first.
BY_DISTANCE = ("green", "red", "blue")
EXHAUSTIVE_STATES = 12 * 2 * 2 * 3 * 34 * 8
#: Task sizes of ``surgkb bench knowledge`` (rings): the board's, and a large task.
BENCH_SIZES = (3, 50)
#: Task sizes of ``surgkb compare``'s scaling study.
#: What the task sizes count.
SIZE_UNIT = "rings"
SCALING_SIZES = (3, 5, 10, 20, 50)


def last_actions(colors=s.COLORS) -> list[tuple | None]:
    """Every last action over the vocabulary: None, and each name x ring x status."""
    result: list[tuple | None] = [None]
    for name in EXECUTED:
        rings = colors if name in RING_ACTIONS else (None,)
        result += [(name, ring, status) for ring in rings for status in STATUSES]
    return result


def orders() -> Iterator[tuple[dict, tuple[str, ...] | None]]:
    """(ring places, sequence): each permutation as a distance order, then as a sequence."""
    for perm in itertools.permutations(s.COLORS):
        yield {c: s.RING_POSITIONS[BY_DISTANCE[i]] for i, c in enumerate(perm)}, None
    for perm in itertools.permutations(s.COLORS):
        yield dict(s.RING_POSITIONS), perm


def exhaustive() -> Iterator[Observation]:
    """Every observation of the 3-ring space (see the module docstring)."""
    pegs = [s.peg(c) for c in s.COLORS]
    placed = {c: s.on_peg(c) for c in s.COLORS}
    for places, sequence in orders():
        board = {c: s.board_ring(c, places[c]) for c in s.COLORS}
        for gripper, ee, tracking, last, on_pegs in itertools.product(
            ("open", "closed"),
            (False, True),
            (None, True, False),
            last_actions(),
            itertools.product((False, True), repeat=len(s.COLORS)),
        ):
            rings = [placed[c] if on else board[c] for c, on in zip(s.COLORS, on_pegs, strict=True)]
            yield s.observation(
                rings,
                pegs,
                ee_at_start=ee,
                gripper=gripper,
                sequence=sequence,
                tracking=tracking,
                last=last,
            )


def sample(
    rng: np.random.Generator, n_objects: int, count: int, *, one_task: bool = False
) -> list[Observation]:
    """``count`` random observations of an ``n_objects``-ring task over the whole vocabulary.

    Ring places are uniform in the workspace (x in [0.35, 0.55], y in [-0.25, 0.25]),
    every ring has its peg on a line at x = 0.62; sequence, gripper, end-effector,
    tracking and last action are drawn uniformly, so a few observations are inconsistent
    (a tracked ring on its peg). With ``one_task`` the observations that give a sequence
    all give the same one, as in one episode (a session passes its fixed order with every
    observation); otherwise each draws its own.
    """
    colors = [f"ring{i:02d}" for i in range(n_objects)]
    task_sequence = tuple(rng.permutation(colors).tolist())
    pegs = [
        s.peg(c, (0.62, -0.25 + 0.5 * i / max(1, n_objects - 1), 0.0)) for i, c in enumerate(colors)
    ]
    names = (None, *EXECUTED)
    result = []
    for _ in range(count):
        xy = rng.uniform((0.35, -0.25), (0.55, 0.25), size=(n_objects, 2)).round(4)
        on = rng.random(n_objects) < 0.5
        rings = [
            s.board_ring(c, (float(x), float(y), 0.01), bool(p))
            for c, (x, y), p in zip(colors, xy, on, strict=True)
        ]
        name = names[rng.integers(len(names))]
        last = None
        if name is not None:
            ring = colors[rng.integers(n_objects)] if name in RING_ACTIONS else None
            last = (name, ring, STATUSES[rng.integers(len(STATUSES))])
        drawn = task_sequence if one_task else tuple(rng.permutation(colors).tolist())
        result.append(
            s.observation(
                rings,
                pegs,
                ee_at_start=bool(rng.random() < 0.5),
                gripper=("open", "closed")[rng.integers(2)],
                sequence=drawn if rng.random() < 0.5 else None,
                tracking=(None, True, False)[rng.integers(3)],
                last=last,
            )
        )
    return result
