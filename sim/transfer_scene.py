"""The simulated ring_transfer scene: two Pandas facing each other across one board.

Rings start threaded on grey pegs and go to the peg of their color; each arm reaches only its
own side of the board, so a ring whose target peg stands on the other side is handed over at
the centre (``../shared/TASKS.md``, task 2). Like :class:`~sim.scene.PegRingScene`, every
pybullet call goes through the scene's own ``BulletClient`` (DIRECT mode) and every random
draw through its own ``numpy.random.Generator``: one seed, one layout, one physics trajectory.

Frames: the world frame is the board's, its top surface the plane z = 0, x away from the
camera's side... more exactly: the camera stands at +x looking back over the board, ``left``'s
base at ``y = +ARM_BASE_Y`` faces -y and ``right``'s at ``-ARM_BASE_Y`` faces +y. Positions
are metres, quaternions ``(x, y, z, w)``.

Geometry (why these numbers, all measured on the URDF's collision meshes):

- A rim grasp puts the inner finger inside the ring's hole, between the tube and whatever
  peg the ring sits on. The Panda's finger is 14 mm thick at the tip and 26 mm higher up, so
  the peg-and-ring ring (3 cm centreline radius, 22 mm hole) leaves no room for it beside a
  peg. Here rings have a 6 cm centreline radius (``RING_RADIUS``; outer 6.8 cm, hole 5.2 cm)
  and the hand opens to 3.2 cm (``FINGER_OPEN``): the pads keep 8 mm from the 16 mm tube and
  the inner finger keeps 8 mm from a 1 cm peg at the ring's centre.
- The hand's underside is 3.9 cm above ``panda_grasptarget`` and reaches over the ring's
  centre (the hand is 20.8 cm long along the finger axis, which is the ring's radius at a rim
  grasp). Grasping a ring that lies around a peg (grasp frame 9 mm above the board) therefore
  needs the peg to end below 4.8 cm: grey start pegs are 3.5 cm tall (``START_PEG_HEIGHT``),
  and an extraction lifts the ring 3.5 cm plus a margin. Target pegs are 10 cm tall like the
  peg-and-ring pegs: the ring is threaded with the hand above their top.
- Bases 0.70 m from the centre line: a Panda reaches about 0.79 m from its axis with the
  gripper pointing down (pinocchio IK, measured from z = 0.01 to 0.3 m), so each arm reaches
  its own side (``|y|`` 0.17 to 0.38 m, at most 0.6 m away), the centre strip (0.70 m), and
  nothing on the far side: a rim there is at least 0.81 m away.

A hand-over holds the ring vertical between the two hands (see ``sim.transfer_executor``):
two hands pointing down cannot both pinch one lying ring, since each hand covers its centre.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Iterable, Sequence

import numpy as np
import pybullet

from sim import scene as peg_ring
from sim.arm import PandaArm, joint_vector
from sim.scene import make_board, make_peg, make_ring, pinched_ring, slip_ring

logger = logging.getLogger(__name__)

DT = peg_ring.DT
ARMS = ("left", "right")
COLORS = ("red", "green", "blue", "yellow")
"""Ring (and target peg) colors; grey is the start pegs' color, never a ring's."""
START_COLOR = "grey"
_RGBA = {
    **peg_ring._RGBA,
    "yellow": (0.92, 0.80, 0.06, 1.0),
    START_COLOR: (0.30, 0.30, 0.32, 1.0),
}

RING_RADIUS = 0.06
"""Centreline radius of a ring, metres (see the module docstring)."""
RING_TUBE_RADIUS = peg_ring.RING_TUBE_RADIUS
RING_OUTER_RADIUS = RING_RADIUS + RING_TUBE_RADIUS
RING_HOLE_RADIUS = RING_RADIUS - RING_TUBE_RADIUS
RING_MASS = 0.03
"""Kilograms: a silicone ring of this size weighs about 80 g; a lighter one keeps the
cantilevered rim pinch well inside the grip's rolling friction."""
RING_FRICTION = {**peg_ring._RING_FRICTION, "lateralFriction": 2.0}
"""Silicone on the board and on the finger pads. A rim pinch creeps: the ring turns about
the pinched tube, 3.5 degrees over a lift and 2 s held still at the peg-and-ring rings' 1.0,
1.8 at 2.0 (pybullet, measured; 5.0 gives 1.6). The hand-over corrects what is left."""
RING_PIECES = 16
"""Capsules along the centreline: chords 2.4 cm long, 1 mm inside the circle at most."""
PEG_RADIUS = peg_ring.PEG_RADIUS
START_PEG_HEIGHT = 0.035
TARGET_PEG_HEIGHT = peg_ring.PEG_HEIGHT
RIM_GRASP_HEIGHT = peg_ring.RIM_GRASP_HEIGHT
FINGER_OPEN = 0.016
"""Finger joint position when open (each finger), metres: a 3.2 cm opening."""

BOARD_CENTER = (0.5, 0.0)
BOARD_HALF_EXTENTS = (0.35, 0.48, 0.015)
BOARD_EXTENT = (
    BOARD_CENTER[0] - BOARD_HALF_EXTENTS[0],
    BOARD_CENTER[0] + BOARD_HALF_EXTENTS[0],
    BOARD_CENTER[1] - BOARD_HALF_EXTENTS[1],
    BOARD_CENTER[1] + BOARD_HALF_EXTENTS[1],
)
"""(x_min, x_max, y_min, y_max) of the board's top, metres."""

ARM_BASE_Y = 0.70
ARM_BASES = {
    "left": ((BOARD_CENTER[0], ARM_BASE_Y, 0.0), -math.pi / 2),
    "right": ((BOARD_CENTER[0], -ARM_BASE_Y, 0.0), math.pi / 2),
}
"""Base position (3,) and yaw of each arm: facing each other across the board."""

TOWARD_BASE = {"left": np.array([0.0, 1.0]), "right": np.array([0.0, -1.0])}
"""The horizontal direction (2,) from the board towards each arm's base. An arm grasps a ring
at the rim facing its base: its hand then stands on its own side of the ring."""

ZONE_X = (0.28, 0.72)
ZONE_Y = (0.17, 0.38)
"""Where pegs stand on each side: x, and |y| (left: +y, right: -y), metres."""

HANDOVER_POINT = (BOARD_CENTER[0], 0.0, 0.15)
"""Where a handed-over ring's centre is held, metres: above the centre strip, where no peg
stands (the vertical ring's underside is 8 cm above the board). A Panda presenting a hand
pointing away from its base, 0.70 m out, keeps a joint-limit margin of 0.24 rad at 0.15 m,
0.11 rad at 0.22 m and finds no solution at 0.30 m (pinocchio IK, 300 random seeds)."""

START_Q = np.array([0.0, -0.8417, 0.0, -2.6064, 0.0, 1.7647, 0.7854])
"""Start configuration of each arm (in its own base frame): the grasp frame 0.30 m in front of
the base and 0.40 m up, pointing down, the fingers closing along the world x axis; from the
camera it is beside and above the board, so it hides nothing on it. Computed with pinocchio
(tests/sim/test_transfer_scene.py checks it)."""

START_EE_POSITION = {
    name: np.array(
        [
            position[0] + 0.30 * math.cos(yaw),
            position[1] + 0.30 * math.sin(yaw),
            0.40,
        ]
    )
    for name, (position, yaw) in ARM_BASES.items()
}

# Minimum clear distances between footprints when placing objects.
_FINGER_CLEARANCE = peg_ring._FINGER_CLEARANCE  # room for the outer finger beside a ring's rim
_PEG_SPACING = 2 * RING_OUTER_RADIUS + _FINGER_CLEARANCE + 0.004
"""Centre to centre, any two pegs: a ring around each leaves room for a finger between."""
_HAND_HALF_EXTENTS = peg_ring.HAND_HALF_EXTENTS[::-1]
"""The hand's footprint (x, y) with the finger axis along x, as a perceived grasp point
(:func:`paper_grasp_point`) has it."""
_SIDE_CAPACITY = 4
"""Pegs on one side at most: five rarely fit the zone at this spacing."""
_MAX_PLACEMENT_DRAWS = 2000

CAMERA = dataclasses.replace(peg_ring.SCENE_CAMERA, eye=(1.32, 0.0, 0.88), target=(0.48, 0.0, 0.06))
"""The peg-and-ring scene's D415-class camera (320x240), farther back and higher, so the
whole board (0.96 m wide) and the hand-over point above its centre are in view."""


def side_of(xy: Sequence[float]) -> str:
    """The arm on whose side of the board ``xy`` (2,) lies: ``"left"`` for y >= 0."""
    return "left" if float(xy[1]) >= 0.0 else "right"


def paper_grasp_point(ring_xy: np.ndarray) -> np.ndarray:
    """Perception's grasp point of a flat ring at ``ring_xy`` (2,): the rim point farthest
    from the camera (smallest x), (2,). The hand grasping there stands behind the ring."""
    return np.array([ring_xy[0] - RING_RADIUS, ring_xy[1]])


@dataclasses.dataclass(frozen=True)
class TransferLayout:
    """Where a seed puts things.

    Attributes
    ----------
    colors : tuple of str
        The rings, in ``COLORS`` order.
    start_pegs : dict[str, ndarray]
        Grey peg id -> xy (2,).
    target_pegs : dict[str, ndarray]
        Ring color -> xy (2,) of the peg of that color.
    ring_start : dict[str, str]
        Ring color -> the grey peg it starts on.
    ring_yaw : dict[str, float]
    """

    colors: tuple[str, ...]
    start_pegs: dict[str, np.ndarray]
    target_pegs: dict[str, np.ndarray]
    ring_start: dict[str, str]
    ring_yaw: dict[str, float]

    def handovers_needed(self) -> list[str]:
        """The rings whose start and target pegs stand on opposite sides."""
        return [
            color
            for color in self.colors
            if side_of(self.start_pegs[self.ring_start[color]]) != side_of(self.target_pegs[color])
        ]


def sample_transfer_layout(rng: np.random.Generator) -> TransferLayout:
    """Draw a layout until a valid one comes up.

    2 to 4 rings of distinct colors, each on its own grey peg, and one target peg per ring
    color. Each peg stands in one side's zone (``ZONE_X`` x ``ZONE_Y``), at most
    ``_SIDE_CAPACITY`` on a side, at least ``_PEG_SPACING`` from every other peg (placed one
    after the other, a layout that gets stuck is drawn again). At least one ring starts on the
    side opposite its target peg (it needs a hand-over); every ring starts on a peg (it needs
    an extraction). Each ring's perceived grasp point (:func:`paper_grasp_point`) leaves the
    hand clear of the tall target pegs.
    """
    n_rings = int(rng.integers(2, len(COLORS) + 1))
    chosen = rng.choice(len(COLORS), size=n_rings, replace=False)
    colors = tuple(COLORS[i] for i in sorted(chosen))
    for _ in range(_MAX_PLACEMENT_DRAWS):
        sides = rng.integers(0, 2, size=2 * n_rings)  # starts, then targets; 0: left (+y)
        if np.all(sides[:n_rings] == sides[n_rings:]):
            continue
        if max(np.sum(sides == 0), np.sum(sides == 1)) > _SIDE_CAPACITY:
            continue
        xy = _place_pegs(rng, sides)
        if xy is None:
            continue
        starts, targets = xy[:n_rings], xy[n_rings:]
        # the tall target pegs reach above the hand's underside; the short grey ones do not
        if not all(
            peg_ring.hand_clears_pegs(paper_grasp_point(ring), targets, _HAND_HALF_EXTENTS)
            for ring in starts
        ):
            continue
        yaws = rng.uniform(0.0, 2.0 * np.pi, size=n_rings)
        start_ids = [f"grey{i + 1}" for i in range(n_rings)]
        return TransferLayout(
            colors=colors,
            start_pegs=dict(zip(start_ids, starts, strict=True)),
            target_pegs=dict(zip(colors, targets, strict=True)),
            ring_start=dict(zip(colors, start_ids, strict=True)),
            ring_yaw=dict(zip(colors, map(float, yaws), strict=True)),
        )
    raise RuntimeError(f"no valid ring_transfer layout in {_MAX_PLACEMENT_DRAWS} draws")


def _place_pegs(rng: np.random.Generator, sides: np.ndarray, tries: int = 50) -> np.ndarray | None:
    """Peg feet (n, 2), one after the other in the zone of each one's side (0: left), each at
    least ``_PEG_SPACING`` from those before; None when one finds no place in ``tries``."""
    placed: list[np.ndarray] = []
    for side in sides:
        for _ in range(tries):
            xy = rng.uniform((ZONE_X[0], ZONE_Y[0]), (ZONE_X[1], ZONE_Y[1]))
            xy[1] *= 1.0 if side == 0 else -1.0
            if all(np.linalg.norm(xy - other) >= _PEG_SPACING for other in placed):
                placed.append(xy)
                break
        else:
            return None
    return np.array(placed)


@dataclasses.dataclass(frozen=True)
class PegSpec:
    """A peg of the scene: its id, color, foot xy (2,), height."""

    id: str
    color: str
    xy: np.ndarray
    height: float


class RingTransferScene(peg_ring.BulletWorld):
    """The ring_transfer scene in its own pybullet world.

    Parameters
    ----------
    seed : int
        Seeds the layout and every later random draw (``move_ring`` without a target).

    Attributes
    ----------
    arms : dict[str, PandaArm]
        ``"left"`` and ``"right"``.
    rings : dict[str, int]
        pybullet body ids by color.
    pegs : dict[str, int]
        pybullet body ids by peg id (grey pegs ``grey1``...; target pegs by their color).
    peg_specs : dict[str, PegSpec]

    The scene is physics only: it executes joint targets and gripper commands, renders the
    camera, reports ground truth and injects faults; it takes no decisions.
    """

    camera = CAMERA

    def __init__(self, seed: int = 0) -> None:
        super().__init__(seed)

    # -- lifecycle -------------------------------------------------------------------------

    def reset(self, seed: int) -> None:
        """Rebuild the world with a fresh layout drawn from ``seed``; both arms at ``START_Q``."""
        self._reset_world(seed)
        c = self._client
        self.layout = sample_transfer_layout(self._rng)
        self._board = self._make_board()
        self.arms = {
            name: PandaArm(c, FINGER_OPEN, position, yaw)
            for name, (position, yaw) in ARM_BASES.items()
        }
        self.peg_specs = {
            **{
                peg_id: PegSpec(peg_id, START_COLOR, xy, START_PEG_HEIGHT)
                for peg_id, xy in self.layout.start_pegs.items()
            },
            **{
                color: PegSpec(color, color, xy, TARGET_PEG_HEIGHT)
                for color, xy in self.layout.target_pegs.items()
            },
        }
        self.pegs = {peg_id: self._make_peg(spec) for peg_id, spec in self.peg_specs.items()}
        self.rings = {color: self._make_ring(color) for color in self.layout.colors}
        for ring in self.rings.values():
            # they lie at rest where the layout puts them (they would fall asleep after 2 s
            # of physics at 9 ms a step); the first touch wakes them
            c.changeDynamics(ring, -1, activationState=pybullet.ACTIVATION_STATE_SLEEP)
        for arm in self.arms.values():
            arm.reset(START_Q)
            arm.open_gripper()
            arm.reset_fingers(FINGER_OPEN)
        logger.debug("ring_transfer scene seed %d: %s", seed, self.layout)

    def _arms(self) -> Iterable[PandaArm]:
        return self.arms.values()

    def _still_bodies(self) -> Iterable[int]:
        return (self._board, *self.pegs.values())

    # -- building ------------------------------------------------------------------------

    def _make_board(self) -> int:
        return make_board(self._client, BOARD_CENTER, BOARD_HALF_EXTENTS)

    def _make_peg(self, spec: PegSpec) -> int:
        return make_peg(self._client, spec.xy, spec.height, _RGBA[spec.color])

    def _make_ring(self, color: str) -> int:
        # a finer mesh than peg-and-ring's: these rings are twice as large in the image
        return make_ring(
            self._client,
            self.layout.start_pegs[self.layout.ring_start[color]],
            self.layout.ring_yaw[color],
            _RGBA[color],
            radius=RING_RADIUS,
            pieces=RING_PIECES,
            mass=RING_MASS,
            friction=RING_FRICTION,
            mesh_segments=64,
        )

    def arm(self, name: str) -> PandaArm:
        """The arm called ``name``; ValueError for any other name."""
        if name not in self.arms:
            raise ValueError(f"arm must be one of {list(self.arms)}, got {name!r}")
        return self.arms[name]

    def reset_arm(self, name: str, q: Sequence[float]) -> None:
        """Put arm ``name`` at ``q`` (7,) at rest, without simulating."""
        self.arm(name).reset(joint_vector(q, "q"))

    # -- rings in hands ------------------------------------------------------------------

    def held_ring(self, name: str) -> str | None:
        """Color of the ring pinched by arm ``name``'s fingers, or None."""
        return pinched_ring(self.arm(name), self.rings)

    def holder(self, color: str) -> str | None:
        """The arm pinching ring ``color`` (the giver while both do), or None."""
        for name in ARMS:
            if self.arms[name].pinches(self.rings[color]):
                return name
        return None

    # -- faults --------------------------------------------------------------------------

    def inject_drop(self, name: str) -> str | None:
        """Make the ring in arm ``name``'s hand slip out now; returns its color (None if empty).

        The arm's grip force fails (its finger motors go slack) until the ring no longer
        touches its fingers, so gravity pulls the ring out of the pinch: a physical slip, no
        teleport. The gripper command is left as it was (``"closed"``).
        """
        return slip_ring(self.arm(name), self.rings, f"{name} hand")

    def move_ring(self, color: str, xy: Sequence[float]) -> np.ndarray:
        """An external agent takes ring ``color`` (from the board or off a peg) and lays it
        flat at rest at ``xy`` (2,), keeping its yaw (a pose reset: the move is the injected
        fault, not something the robot does). Returns the new xy (2,).

        Raises
        ------
        ValueError
            If a gripper holds the ring or ``xy`` is not a free place (:meth:`is_free_place`).
        """
        self._check_ring(color)
        if self.holder(color) is not None:
            raise ValueError(f"the {color} ring is in a gripper")
        xy = np.asarray(xy, dtype=float)
        if xy.shape != (2,) or not np.all(np.isfinite(xy)):
            raise ValueError(f"xy must be a finite (2,) vector, got {xy.tolist()}")
        return self._lay_ring(color, xy)

    def is_free_place(self, color: str, xy: Sequence[float]) -> bool:
        """Whether ring ``color`` could lie flat at ``xy`` (2,): inside a side zone, clear of
        the pegs, the other rings and every low hand, with room for a finger around it."""
        xy = np.asarray(xy, dtype=float)
        if not (ZONE_X[0] <= xy[0] <= ZONE_X[1] and ZONE_Y[0] <= abs(xy[1]) <= ZONE_Y[1]):
            return False
        for spec in self.peg_specs.values():
            if np.linalg.norm(xy - spec.xy) < RING_OUTER_RADIUS + PEG_RADIUS + _FINGER_CLEARANCE:
                return False
        if not self._clear_of_rings(color, xy, 2 * RING_OUTER_RADIUS + _FINGER_CLEARANCE):
            return False
        for arm in self.arms.values():
            ee = arm.ee_pose()[0]
            if ee[2] < TARGET_PEG_HEIGHT and np.linalg.norm(xy - ee[:2]) < (
                RING_OUTER_RADIUS + _FINGER_CLEARANCE
            ):
                return False
        return True

    # -- ground truth --------------------------------------------------------------------

    def ground_truth(self) -> dict:
        """Poses of rings and pegs, for tests and evaluation only (never for perception).

        Returns
        -------
        dict
            ``{"rings": [{"color", "position" (3,), "orientation" xyzw (4,), "on_peg",
            "on_target", "in_gripper"}], "pegs": [{"id", "color", "position" (3,),
            "height", "radius"}]}`` as plain lists and floats. A ring's position is its
            centre; a peg's is the centre of its foot. ``on_peg``: the id of the peg the
            ring is threaded on, or None; ``on_target``: that peg is the one of its color;
            ``in_gripper``: the arm pinching it, or None.
        """
        pegs = [
            {
                "id": spec.id,
                "color": spec.color,
                "position": [float(spec.xy[0]), float(spec.xy[1]), 0.0],
                "height": spec.height,
                "radius": PEG_RADIUS,
            }
            for spec in self.peg_specs.values()
        ]
        return {"rings": [self._ring_truth(color) for color in self.rings], "pegs": pegs}

    def _ring_truth(self, color: str) -> dict:
        position, orientation = self._client.getBasePositionAndOrientation(self.rings[color])
        on_peg = None
        for spec in self.peg_specs.values():
            if peg_ring.ring_around_peg(
                np.array(position), spec.xy, RING_HOLE_RADIUS, RING_TUBE_RADIUS, spec.height
            ):
                on_peg = spec.id
        return {
            "color": color,
            "position": list(position),
            "orientation": list(orientation),
            "on_peg": on_peg,
            "on_target": on_peg is not None and self.peg_specs[on_peg].color == color,
            "in_gripper": self.holder(color),
        }
