"""Scripted ring-transfer episodes: observations a worker would post, and what TASKS.md's
rules prescribe for each.

The board (metres, the frame both arms share): the left arm reaches y >= -0.05, the right
arm y <= 0.05, both the hand-over point (0.50, 0.0, 0.15). Rings start threaded on grey
pegs at board level; a ring's target peg is the peg of its color: red and blue on the
right, green and yellow on the left. A ring on the other side than its target peg needs a
hand-over.

- :func:`full_task` : every ring placed (2, 3 or 4 rings, with or without a sequence),
- :func:`drop_during_carry`, :func:`drop_during_handover` : the ring falls, ``drop``, then
  whichever arm reaches where it fell grasps it again,
- :func:`missed_grasp` : a grasp that failed is retried,
- :func:`running_extraction` : an extraction still running is continued.
"""

from __future__ import annotations

from collections.abc import Sequence

from knowledge.harness import Episode, Step
from knowledge.types import Observation

COLORS = ("red", "green", "blue", "yellow")
HANDOVER = (0.50, 0.0, 0.15)
BOARD_Z = 0.01
PEG_HEIGHT = 0.10
TARGETS = {
    "red": (0.60, -0.20, 0.0),
    "green": (0.60, 0.20, 0.0),
    "blue": (0.38, -0.18, 0.0),
    "yellow": (0.38, 0.18, 0.0),
}
#: grey start pegs, one per ring, on the side opposite its target for red and green
GREY = {
    "red": ("grey1", (0.48, 0.22, 0.0)),
    "green": ("grey2", (0.48, -0.22, 0.0)),
    "blue": ("grey3", (0.62, -0.06, 0.0)),
    "yellow": ("grey4", (0.62, 0.08, 0.0)),
}


def reach_of(xy: Sequence[float]) -> list[str]:
    """The arms whose workspace holds a place of the board."""
    y = xy[1]
    return [arm for arm, ok in (("left", y >= -0.05), ("right", y <= 0.05)) if ok]


def grasp_point(position: Sequence[float]) -> list[float]:
    x, y, z = position
    return [round(x - 0.012, 4), round(y, 4), z]


class _Script:
    """Builds an episode: keeps the arms and rings and records observation + expectation."""

    def __init__(self, colors: Sequence[str], sequence: Sequence[str] | None = None):
        self.colors = tuple(colors)
        self.sequence = None if sequence is None else list(sequence)
        self.arms = {
            a: {"name": a, "at_start": False, "gripper": "open"} for a in ("left", "right")
        }
        self.rings = {}
        for c in self.colors:
            peg, (x, y, _) = GREY[c]
            self.rings[c] = {"color": c, "position": [x, y, BOARD_Z], "on_peg": peg}
        self.steps: list[Step] = []

    def pegs(self) -> list[dict]:
        found = []
        for c in self.colors:
            peg, place = GREY[c]
            found.append(
                {
                    "id": peg,
                    "color": "grey",
                    "position": list(place),
                    "height": PEG_HEIGHT,
                    "reach": reach_of(place),
                }
            )
        for c in self.colors:
            place = TARGETS[c]
            found.append(
                {
                    "id": f"{c}_peg",
                    "color": c,
                    "position": list(place),
                    "height": PEG_HEIGHT,
                    "reach": reach_of(place),
                }
            )
        return found

    def observe(self, action: str, expect: dict | None = None, tracking=None, last=None) -> None:
        rings = []
        for c in self.colors:
            ring = self.rings[c]
            rings.append(
                {
                    **ring,
                    "grasp_point": grasp_point(ring["position"]),
                    "reach": reach_of(ring["position"]),
                }
            )
        observation = Observation.from_json(
            {
                "task": "ring_transfer",
                "arms": [dict(self.arms["left"]), dict(self.arms["right"])],
                "rings": rings,
                "pegs": self.pegs(),
                "handover_point": list(HANDOVER),
                "sequence": self.sequence,
                "tracking": tracking,
                "last_action": None
                if last is None
                else dict(zip(("name", "arm", "ring", "to_arm", "status"), last, strict=True)),
            }
        )
        self.steps.append(Step(observation, action, dict(expect or {})))

    # -- the task's moves -------------------------------------------------------------
    def start(self, first: str, arm: str) -> None:
        self.observe("move_to_start")
        self.observe("move_to_start", last=("move_to_start", None, None, None, "running"))
        for a in self.arms.values():
            a["at_start"] = True
        self.observe(
            "move_and_grasp",
            {"arm": arm, "ring": first},
            last=("move_to_start", None, None, None, "done"),
        )
        for a in self.arms.values():
            a["at_start"] = False

    def grasp(self, color: str, arm: str) -> None:
        self.observe(
            "move_and_grasp",
            {"arm": arm, "ring": color},
            last=("move_and_grasp", arm, color, None, "running"),
        )
        self.arms[arm]["gripper"] = "closed"

    def extract(self, color: str, arm: str) -> None:
        self.observe(
            "extract",
            {"arm": arm, "ring": color},
            last=("move_and_grasp", arm, color, None, "done"),
        )
        self.observe(
            "extract", {"arm": arm, "ring": color}, last=("extract", arm, color, None, "running")
        )
        ring = self.rings[color]
        ring["on_peg"] = None
        ring["position"] = [ring["position"][0], ring["position"][1], BOARD_Z + 0.14]

    def carry(self, color: str, arm: str, after: tuple, following: tuple | None) -> None:
        """From ``after`` (the last action that gave ``arm`` the ring) to the ring placed."""
        self.observe(
            "carry_and_leave", {"arm": arm, "ring": color, "peg": f"{color}_peg"}, last=after
        )
        x, y, _ = TARGETS[color]
        ring = self.rings[color]
        ring["position"] = [
            round((ring["position"][0] + x) / 2, 4),
            round((ring["position"][1] + y) / 2, 4),
            0.15,
        ]
        self.observe(
            "carry_and_leave",
            {"arm": arm, "ring": color, "peg": f"{color}_peg"},
            tracking=True,
            last=("carry_and_leave", arm, color, None, "running"),
        )
        ring["position"], ring["on_peg"] = [x, y, BOARD_Z], f"{color}_peg"
        self.arms[arm]["gripper"] = "open"
        done = ("carry_and_leave", arm, color, None, "done")
        if following is None:
            self.observe("end", last=done)
        else:
            self.observe("move_and_grasp", {"arm": following[1], "ring": following[0]}, last=done)

    def handover(self, color: str, giver: str, receiver: str) -> tuple:
        """From the giver holding the extracted ring to the receiver holding it."""
        self.observe(
            "handover",
            {"arm": giver, "to_arm": receiver, "ring": color},
            last=("extract", giver, color, None, "done"),
        )
        self.rings[color]["position"] = list(HANDOVER)
        self.observe(
            "handover",
            {"arm": giver, "to_arm": receiver, "ring": color},
            tracking=True,
            last=("handover", giver, color, receiver, "running"),
        )
        self.arms[receiver]["gripper"], self.arms[giver]["gripper"] = "closed", "open"
        return ("handover", giver, color, receiver, "done")

    def place(self, color: str, arm: str, following: tuple | None) -> None:
        """Grasp ``color`` with ``arm`` (its move_and_grasp decided already), extract it,
        hand it over if ``arm`` does not reach its target, carry it home."""
        self.grasp(color, arm)
        self.extract(color, arm)
        home = reach_of(TARGETS[color])
        if arm in home:
            self.carry(color, arm, ("extract", arm, color, None, "done"), following)
        else:
            receiver = "right" if arm == "left" else "left"
            self.carry(color, receiver, self.handover(color, arm, receiver), following)


def grasping_arm(color: str) -> str:
    """The arm that grasps ``color`` on its grey peg (each grey peg has one arm here)."""
    return reach_of(GREY[color][1])[0]


def _distance_order(colors: Sequence[str]) -> list[str]:
    def key(c):
        x, y, _ = GREY[c][1]
        return (round((x - HANDOVER[0]) * 1000) ** 2 + round((y - HANDOVER[1]) * 1000) ** 2, c)

    return sorted(colors, key=key)


def full_task(colors: Sequence[str], sequence: Sequence[str] | None = None) -> Episode:
    """Every ring of ``colors`` onto its target peg, in ``sequence`` (None: by distance)."""
    order = list(sequence) if sequence is not None else _distance_order(colors)
    script = _Script(colors, sequence)
    script.start(order[0], grasping_arm(order[0]))
    for i, color in enumerate(order):
        following = None if i + 1 == len(order) else (order[i + 1], grasping_arm(order[i + 1]))
        script.place(color, grasping_arm(color), following)
    name = f"full task, {len(colors)} rings, " + (
        "distance order" if sequence is None else "order " + "-".join(order)
    )
    return Episode(name, tuple(script.steps))


def _blue_dropped_in_its_carry(fell_at: Sequence[float]) -> _Script:
    """Blue (right arm, no hand-over) extracted and carried until it falls at ``fell_at``;
    the drop done, the right arm is sent to grasp it again."""
    script = _Script(("blue", "green"), ("blue", "green"))
    script.start("blue", "right")
    script.grasp("blue", "right")
    script.extract("blue", "right")
    script.observe(
        "carry_and_leave",
        {"arm": "right", "ring": "blue", "peg": "blue_peg"},
        last=("extract", "right", "blue", None, "done"),
    )
    script.observe(
        "drop",
        {"arm": "right", "ring": "blue"},
        tracking=False,
        last=("carry_and_leave", "right", "blue", None, "running"),
    )
    script.arms["right"]["gripper"] = "open"
    script.rings["blue"]["position"] = list(fell_at)
    script.observe(
        "drop", {"arm": "right", "ring": "blue"}, last=("drop", "right", "blue", None, "running")
    )
    script.observe(
        "move_and_grasp",
        {"arm": "right", "ring": "blue"},
        last=("drop", "right", "blue", None, "done"),
    )
    return script


def drop_during_carry() -> Episode:
    """Blue (no hand-over) falls during its carry near the centre; drop; the arms that reach
    where it fell: both, and the one that also reaches blue's target grasps it again."""
    script = _blue_dropped_in_its_carry((0.52, 0.02, BOARD_Z))  # near the centre: both reach it
    script.grasp("blue", "right")
    script.carry(
        "blue", "right", ("move_and_grasp", "right", "blue", None, "done"), ("green", "right")
    )
    return Episode("drop during carry, re-grasped where it fell", tuple(script.steps))


def fell_onto_its_target_peg() -> Episode:
    """Blue, dropped beside its target peg, falls around it while the right arm comes to
    grasp it again: it is placed, so the next ring is grasped (the README's reading of Q2)."""
    x, y, _ = TARGETS["blue"]
    script = _blue_dropped_in_its_carry((x + 0.03, y, BOARD_Z + 0.02))  # leant on the peg
    script.observe(
        "move_and_grasp",
        {"arm": "right", "ring": "blue"},
        last=("move_and_grasp", "right", "blue", None, "running"),
    )
    script.rings["blue"]["position"], script.rings["blue"]["on_peg"] = [x, y, BOARD_Z], "blue_peg"
    script.observe(
        "move_and_grasp",
        {"arm": grasping_arm("green"), "ring": "green"},
        last=("move_and_grasp", "right", "blue", None, "running"),
    )
    script.place("green", grasping_arm("green"), None)
    return Episode("a dropped ring falls onto its target peg while re-grasped", tuple(script.steps))


def drop_during_handover() -> Episode:
    """Green (left target) is handed over from the right arm and falls on the left side:
    drop opens both grippers; the left arm, which reaches where it fell, grasps it again."""
    script = _Script(("green",))
    script.start("green", "right")
    script.grasp("green", "right")
    script.extract("green", "right")
    script.observe(
        "handover",
        {"arm": "right", "to_arm": "left", "ring": "green"},
        last=("extract", "right", "green", None, "done"),
    )
    script.observe(
        "drop",
        {"arm": "right", "ring": "green"},
        tracking=False,
        last=("handover", "right", "green", "left", "running"),
    )
    script.arms["right"]["gripper"] = "open"
    script.rings["green"]["position"] = [0.55, 0.12, BOARD_Z]  # the left side: only left reaches
    script.observe(
        "drop", {"arm": "right", "ring": "green"}, last=("drop", "right", "green", None, "running")
    )
    script.observe(
        "move_and_grasp",
        {"arm": "left", "ring": "green"},
        last=("drop", "right", "green", None, "done"),
    )
    script.grasp("green", "left")
    script.carry("green", "left", ("move_and_grasp", "left", "green", None, "done"), None)
    return Episode(
        "drop during hand-over, re-grasped by the arm that reaches it", tuple(script.steps)
    )


def missed_grasp() -> Episode:
    """Red's grasp fails: the same ring again, by the arm chosen afresh."""
    script = _Script(("red",))
    script.start("red", "left")
    script.observe(
        "move_and_grasp",
        {"arm": "left", "ring": "red"},
        last=("move_and_grasp", "left", "red", None, "running"),
    )
    script.observe(
        "move_and_grasp",
        {"arm": "left", "ring": "red"},
        last=("move_and_grasp", "left", "red", None, "failed"),
    )
    script.place("red", "left", None)
    return Episode("missed grasp", tuple(script.steps))


def running_extraction() -> Episode:
    """An extraction whose ring has left its grey peg while it runs is continued."""
    script = _Script(("yellow",))
    script.start("yellow", "left")
    script.grasp("yellow", "left")
    script.observe(
        "extract",
        {"arm": "left", "ring": "yellow"},
        last=("move_and_grasp", "left", "yellow", None, "done"),
    )
    script.observe(
        "extract",
        {"arm": "left", "ring": "yellow"},
        last=("extract", "left", "yellow", None, "running"),
    )
    script.rings["yellow"]["on_peg"] = None
    script.rings["yellow"]["position"][2] = 0.12
    script.observe(
        "extract",
        {"arm": "left", "ring": "yellow"},
        last=("extract", "left", "yellow", None, "running"),
    )
    script.rings["yellow"]["position"][2] = BOARD_Z + 0.14
    script.carry("yellow", "left", ("extract", "left", "yellow", None, "done"), None)
    return Episode("extraction still running", tuple(script.steps))


def episodes() -> list[Episode]:
    """Every scripted episode: the task with 2, 3 and 4 rings with and without a sequence,
    and the faults."""
    return [
        full_task(("red", "green")),
        full_task(("red", "green", "blue"), ("blue", "red", "green")),
        full_task(COLORS),
        full_task(COLORS, ("yellow", "green", "red", "blue")),
        drop_during_carry(),
        fell_onto_its_target_peg(),
        drop_during_handover(),
        missed_grasp(),
        running_extraction(),
    ]
