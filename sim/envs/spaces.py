"""The task level's spaces: DESIGN.md's Observation as a ``spaces.Dict``, its actions as one
``Discrete``.

Rings and pegs sit in fixed slots, one per color of the task (slot ``i`` holds the ring and the
peg of ``colors[i]``), padded to ``max_rings`` with a mask: a ring perception did not report
is a masked slot, never an invented one. Every categorical field counts its JSON ``null`` as
value 0, so an observation and its encoding say the same thing.

Actions: the task's actions that take a ring (``move_and_grasp``, ``carry_and_leave``,
``drop``) once per ring slot, the others (``move_to_start``, ``end``, ``hold``) once, in the
order of the task's vocabulary (``knowledge/tasks/peg_and_ring/vocabulary.toml``), then ``hold``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from gymnasium import spaces

from knowledge.tasks import get_task
from knowledge.types import Observation
from knowledge.vocabulary import MAX_COORDINATE
from sim.envs.reasoner import TASK

_VOCABULARY = get_task(TASK).vocabulary
EXECUTED_ACTIONS: tuple[str, ...] = tuple(_VOCABULARY.actions)
"""The task's actions, which an observation can report as ``last_action``."""
ACTIONS = _VOCABULARY.decision_actions()
RING_ACTIONS = tuple(name for name, a in _VOCABULARY.actions.items() if "ring" in a.params)
"""The actions that take a ring: one choice per ring slot."""
STATUSES = _VOCABULARY.parts["last_action"].field("status").values
GRIPPER_STATES = _VOCABULARY.parts["robot"].field("gripper").values
PARAMS = tuple(_VOCABULARY.params)
"""A decision's parameters (``ring``, ``peg``), in the order the backends give them."""


def observation_space(max_rings: int) -> spaces.Dict:
    """The Observation of ``max_rings`` ring and peg slots as nested ``spaces.Dict``s.

    Keys follow the JSON: ``robot`` {``ee_at_start``, ``gripper``}, ``rings`` {``mask``,
    ``position`` (max_rings, 3), ``grasp_point`` (max_rings, 3), ``on_peg``}, ``pegs``
    {``mask``, ``position`` (max_rings, 3), ``height`` (max_rings,): 0 when not measured},
    ``sequence`` (max_rings,): slot + 1 of the order's k-th ring, 0 past its end or with no
    order; ``tracking``: 0 null, 1 false, 2 true; ``last_action`` {``name``: 0 null, else
    1 + index in ``EXECUTED_ACTIONS``; ``ring``: 0 null, else slot + 1; ``status``: 0 null,
    else 1 + index in ``STATUSES``}.
    """
    n = max_rings
    points = spaces.Box(-MAX_COORDINATE, MAX_COORDINATE, shape=(n, 3), dtype=np.float32)
    return spaces.Dict(
        {
            "robot": spaces.Dict(
                {"ee_at_start": spaces.Discrete(2), "gripper": spaces.Discrete(len(GRIPPER_STATES))}
            ),
            "rings": spaces.Dict(
                {
                    "mask": spaces.MultiBinary(n),
                    "position": points,
                    "grasp_point": points,
                    "on_peg": spaces.MultiBinary(n),
                }
            ),
            "pegs": spaces.Dict(
                {
                    "mask": spaces.MultiBinary(n),
                    "position": points,
                    "height": spaces.Box(0.0, MAX_COORDINATE, shape=(n,), dtype=np.float32),
                }
            ),
            "sequence": spaces.MultiDiscrete([n + 1] * n),
            "tracking": spaces.Discrete(3),
            "last_action": spaces.Dict(
                {
                    "name": spaces.Discrete(len(EXECUTED_ACTIONS) + 1),
                    "ring": spaces.Discrete(n + 1),
                    "status": spaces.Discrete(len(STATUSES) + 1),
                }
            ),
        }
    )


def encode_observation(observation: Observation, colors: Sequence[str], max_rings: int) -> dict:
    """``observation`` as a value of :func:`observation_space` (``max_rings`` slots).

    Raises
    ------
    ValueError
        for a ring, peg, sequence entry or last-action ring whose color is not in ``colors``.
    """
    slot = {color: i for i, color in enumerate(colors)}

    def slot_of(color: str, what: str) -> int:
        if color not in slot:
            raise ValueError(f"{what} color {color!r} is not one of the task's {list(colors)}")
        return slot[color]

    n = max_rings
    rings = {
        "mask": np.zeros(n, dtype=np.int8),
        "position": np.zeros((n, 3), dtype=np.float32),
        "grasp_point": np.zeros((n, 3), dtype=np.float32),
        "on_peg": np.zeros(n, dtype=np.int8),
    }
    for ring in observation.rings:
        i = slot_of(ring.color, "ring")
        rings["mask"][i] = 1
        rings["position"][i] = ring.position
        rings["grasp_point"][i] = ring.grasp_point
        rings["on_peg"][i] = ring.on_peg
    pegs = {
        "mask": np.zeros(n, dtype=np.int8),
        "position": np.zeros((n, 3), dtype=np.float32),
        "height": np.zeros(n, dtype=np.float32),
    }
    for peg in observation.pegs:
        i = slot_of(peg.color, "peg")
        pegs["mask"][i] = 1
        pegs["position"][i] = peg.position
        pegs["height"][i] = 0.0 if peg.height is None else peg.height
    sequence = np.zeros(n, dtype=np.int64)
    for k, color in enumerate(observation.sequence or ()):
        sequence[k] = slot_of(color, "sequence") + 1
    last = observation.last_action
    return {
        "robot": {
            "ee_at_start": int(observation.robot.ee_at_start),
            "gripper": GRIPPER_STATES.index(observation.robot.gripper),
        },
        "rings": rings,
        "pegs": pegs,
        "sequence": sequence,
        "tracking": 0 if observation.tracking is None else 1 + int(observation.tracking),
        "last_action": {
            "name": 0 if last is None else 1 + EXECUTED_ACTIONS.index(last.name),
            "ring": 0 if last is None or last.ring is None else 1 + slot_of(last.ring, "ring"),
            "status": 0 if last is None else 1 + STATUSES.index(last.status),
        },
    }


class ActionTable:
    """The task level's discrete actions: index <-> (action, ring color or None).

    Parameters
    ----------
    colors : sequence of str
        The ring colors, one per slot (``len(colors) <= max_rings``).
    max_rings : int
        Slots per ring action; slots past ``len(colors)`` name no ring and are never valid.
    """

    def __init__(self, colors: Sequence[str], max_rings: int) -> None:
        if len(colors) > max_rings:
            raise ValueError(
                f"max_rings must be >= {len(colors)} (the task's rings), got {max_rings}"
            )
        self.colors = tuple(colors)
        self.choices: list[tuple[str, int | None]] = []
        for name in ACTIONS:
            if name in RING_ACTIONS:
                self.choices += [(name, i) for i in range(max_rings)]
            else:
                self.choices.append((name, None))
        self._index = {choice: i for i, choice in enumerate(self.choices)}
        self.space = spaces.Discrete(len(self.choices))

    def __len__(self) -> int:
        return len(self.choices)

    def choice(self, index: int) -> tuple[str, str | None]:
        """The action name and ring color of ``index``; a slot past the colors gives ring ``""``."""
        name, i = self.choices[int(index)]
        if i is None:
            return name, None
        return name, self.colors[i] if i < len(self.colors) else ""

    def index(self, action: str, ring: str | None) -> int:
        """The index of ``action`` on ``ring`` (ignored for an action that takes none)."""
        if action in RING_ACTIONS:
            if ring not in self.colors:
                raise ValueError(f"ring must be one of {list(self.colors)}, got {ring!r}")
            return self._index[(action, self.colors.index(ring))]
        if action not in ACTIONS:
            raise ValueError(f"action must be one of {list(ACTIONS)}, got {action!r}")
        return self._index[(action, None)]

    def describe(self, index: int) -> str:
        """E.g. ``"carry_and_leave(red)"`` or ``"end"``."""
        name, ring = self.choice(index)
        return name if ring is None else f"{name}({ring or 'empty slot'})"
