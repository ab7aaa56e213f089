"""Turning ring_transfer decisions into motion of the two simulated Pandas.

Each action is a generator of joint targets, one ``yield`` per physics step, wrapped in the
peg-and-ring executor's :class:`~sim.executor.ActionRun` (with the decision's ``arm`` and
``to_arm``), so the worker advances it a control period at a time:

- ``move_to_start``: both arms, minimum-jerk joint motions to ``START_Q``, hands open.
- ``move_and_grasp(A, r)``: A's ``move_and_grasp`` DMP to a pre-grasp point above the rim
  (re-targeted online when the ring moves), a straight descent, the fingers close.
- ``extract(A, r)``: a straight lift of the grasp frame until the ring's underside is
  ``EXTRACT_MARGIN`` above the top of the peg it sat on.
- ``carry_and_leave(H, r, peg)``: a straight lift until the ring clears the tall pegs, H's
  ``carry_and_leave`` DMP to above the peg (the ring's centre, not the grasp point, over it),
  a straight descent threading the ring, the fingers open, a retreat, H back to start.
- ``handover(A -> B, r)``: A's ``carry_and_leave`` DMP brings the ring's centre to the
  hand-over point while A's wrist turns about its finger axis until the ring stands
  vertical, facing the two arms; B's ``move_and_grasp`` DMP brings B's open hand
  ``HANDOVER_BACKOFF`` behind the rim opposite A's fingers, turning B's wrist to face the
  ring, and B moves straight in and closes; A opens and withdraws along its own approach
  axis and goes back to start while B turns its wrist back, laying the ring flat under
  its hand. Both grasps are friction pinches across the tube, no constraint. When B's
  hand closes on nothing, or has no collision-free pose, A lays the ring flat at the
  hand-over point and opens: the action fails with no ring tracked (Q6, then Q2).
- ``drop``: every closed hand opens. ``end`` and ``hold``: both arms hold still.

Why the ring stands vertical for the hand-over: a Panda pinching a lying ring's rim points
down with its finger axis along the ring's radius, so its hand (20.8 cm along that axis)
covers the ring's centre; two such hands on one lying ring always collide. With the ring
vertical, each hand approaches one face of it along its normal and pinches one end of the
diameter between the arms: the hands stay on opposite sides of the ring's plane. Each arm
picks and places pointing down, so only the hand-over turns the wrists.

An arm that is not the action's stays where it is; a one-arm action first sends the other
arm back to start if it is away from it (after a hand-over or a drop it may hover near the
centre). Every commanded configuration is checked (pinocchio and coal, every
``COLLISION_CHECK_PERIOD`` steps) against the board, the pegs and the other arm's
configuration; the goal of every motion is first solved with sampled, collision-free IK
that refuses configurations touching the other arm, and an action whose goal has none
fails. Executed paths of both arms are kept for the report.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import Counter
from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from knowledge.types import Decision
from motion.bimanual import ArmKinematics, arms_collide, touching_links
from motion.kinematics import IKResult
from sim import transfer_scene as ts
from sim.executor import (
    CARRY_CLEARANCE,
    CLEAR_VIEW_LIFT,
    GRASP_OVER_TUBE,
    PREGRASP_HEIGHT,
    RETREAT_HEIGHT,
    ActionGenerator,
    ActionRun,
    DecisionExecutor,
    GraspFrameMotion,
    GraspGoal,
    Trajectory,
    down_rotation,
    hand_clearance,
    holds_something,
    joint_path,
    nearest_clear_direction,
    nearest_equivalent_yaw,
    needs_target,
    open_hand,
    quaternion_to_matrix,
    yaw_of,
)
from sim.timing import StageTimes

logger = logging.getLogger(__name__)

EXTRACT_MARGIN = 0.02
"""An extraction lifts the ring's underside this far above the peg's top, metres."""

CARRY_RING_HEIGHT = ts.TARGET_PEG_HEIGHT + ts.RING_TUBE_RADIUS + 0.025
"""Before a carry or a hand-over the ring's centre rises to at least this height: its
underside then clears the tall pegs' tops by 2.5 cm wherever the DMP takes it."""

HAND_UNDERSIDE = 0.039
"""Height of the hand's underside above the grasp frame (panda_hand's collision mesh)."""

HAND_TOP_CLEARANCE = 0.01
"""The hand's underside stays this far above a peg's top while threading a ring on it."""

THREAD_DEPTH = 0.030
"""The ring's centre goes this far below the peg's top before the fingers open: the hand's
underside (3.9 cm above the grasp frame) then stays 1 cm above the peg's top, 5 mm more
than the collision model's margin around the peg. The 5.2 cm hole around a 1 cm peg leaves
the released ring nothing to catch on while it falls the rest of the way."""

THREAD_SHIFT_STEP = 0.002
THREAD_MAX_SHIFT = 0.012
"""Steps and bound (metres) of the ring centre's shift off the peg's axis while threading
(see ``TransferExecutor._thread_shift``)."""

PRESENT_SETTLE = 0.3
"""Seconds the giver holds the presented ring still before the receiver reads its pose: at
least two camera frames of it at rest."""

MAX_PRESENT_TURN = math.radians(2.0)
"""A presented ring seen turned by more than this about the vertical is turned back first."""

STAGING_HEIGHT = 0.06
"""The giver's DMP brings the flat ring's centre this far above the hand-over point; a
straight line then lowers it there while the wrist turns it upright."""

RIM_FOLLOW_TOLERANCE = 0.003
RIM_FOLLOW_REACH = 0.02
RIM_FOLLOW_MOVES = 3
"""Once reached in, the receiving hand moves again to the rim it sees, at most
``RIM_FOLLOW_MOVES`` times, while that rim is between ``RIM_FOLLOW_TOLERANCE`` and
``RIM_FOLLOW_REACH`` (metres) from its grasp point."""

HANDOVER_BACKOFF = 0.10
"""The receiving hand's DMP ends this far behind the rim, along its approach axis."""

WITHDRAW_DISTANCE = 0.10
"""The giving hand withdraws this far along its approach axis once it has opened."""

GIVER_RISE_CLEARANCE = 0.05
"""Once withdrawn, the giving hand rises until its fingertips are this far above the upright
ring's top: its joint-space way back to start then passes over the ring, not through it."""

HOOKED_HEIGHT = ts.RING_OUTER_RADIUS + 0.03
"""A ring whose centre is this high (metres) stands on no edge and leans on no peg: when no
hand is closed on it, it hangs from an open one."""

HOOK_REACH = ts.RING_OUTER_RADIUS + 0.05
"""A ring hangs from an open hand whose grasp point is this close to its centre, metres."""

UNHOOK_PRESS = 0.01
UNHOOK_STEPS = 10
"""A hand unhooking a ring lowers it until its lowest point is this far (metres) below the
board's top, or by the largest of ``UNHOOK_STEPS`` fractions of that with collision-free IK."""

SET_DOWN_CLEARANCE = 0.005
"""A ring set down on the board is let go with its underside this high above it."""

IK_JUMP = 0.1
"""Largest change (radians) of any joint from one command to the next that an arm follows.
Stretched at the edge of its workspace, an arm's IK can jump between solutions from one
physics step to the next (ring_transfer seed 1996: up to 0.9 rad, 40 times in 0.1 s, while
the right hand drew back from a hand-over), and the shaking hand threw the ring hooked on
it off the board. Such a solution is not followed: the arm holds its last command. Paths
move a joint by at most 0.07 rad a step (seed 1900, every command of the episode)."""

IK_MISS = 0.01
"""Largest position error (metres) of an IK solution that an arm follows. At a joint limit
the damped least squares trade position for orientation (seed 1902, move: a wrist turning
the received ring flat met its limit, and the solutions that followed took the hand 23 cm
down to the board in 0.2 s). Such a solution is not followed either. Of the 23,368 commands
of seeds 1900 (none), 1901 (drop) and 1903 (move) 23 were inexact, all by less than 1 mm."""

TURN_DRAW_BACK = 0.08
"""While it turns the ring flat, the receiving hand draws it this far back towards its own
side, clear of the hand-over point."""

ROTATION_SPEED = 1.2
"""Mean wrist speed (rad/s) of a turn in place."""

START_TOLERANCE = 0.01
"""A grasp frame this close (metres) to its start position is at start."""

INNER_FINGER_REACH = ts.FINGER_OPEN + 0.026
"""How far the open inner finger reaches from the grasp point towards the ring's centre
(its collision mesh is 26 mm thick above the tip)."""

INNER_FINGER_MARGIN = 0.004
HAND_PEG_MARGIN = 0.01
"""Clearance kept between the hand's footprint and a tall peg while grasping, metres."""

COLLISION_CHECK_PERIOD = 12
"""Physics steps between two collision checks of the commanded configurations (20 Hz)."""

ACTIONS = (
    "move_to_start",
    "move_and_grasp",
    "extract",
    "carry_and_leave",
    "handover",
    "drop",
    "end",
    "hold",
)


PARAMETERS = ("arm", "to_arm", "ring", "peg")
"""A ring_transfer Decision's parameters, in the order of the task's vocabulary."""


def transfer_decision(action: str, **fields: object) -> Decision:
    """A ring_transfer :class:`~knowledge.types.Decision` built in code (tests, holds):
    ``fields`` are its parameters (``arm``, ``to_arm``, ``ring``, ``peg``; unnamed ones
    null) and any common field (``target``, ``rule``, ...)."""
    unknown = set(fields) - set(PARAMETERS) - set(Decision.__dataclass_fields__)
    if unknown:
        raise ValueError(f"a ring_transfer decision has no field {sorted(unknown)}")
    arguments = tuple((name, fields.pop(name, None)) for name in PARAMETERS)
    return Decision(action=action, arguments=arguments, **fields)


class TransferRun(ActionRun):
    """An :class:`~sim.executor.ActionRun` of one or both arms.

    ``arm`` and ``to_arm`` are the decision's; ``holder`` is the arm whose hand should hold
    the run's ring right now (the giver, then the receiver, in a hand-over), or None.
    """

    def __init__(self, scene: object, decision: Decision, *args: object) -> None:
        self.arm = getattr(decision, "arm", None)
        self.to_arm = getattr(decision, "to_arm", None)
        self.holder: str | None = None
        super().__init__(scene, decision, *args)

    def pursues(self, decision: Decision) -> bool:
        return (self.name, self.arm, self.to_arm, self.ring) == (
            decision.action,
            decision.arm,
            decision.to_arm,
            decision.ring,
        )

    def last_action(self) -> dict:
        return {
            "name": self.name,
            "arm": self.arm,
            "ring": self.ring,
            "to_arm": self.to_arm,
            "status": self.status,
        }


@dataclass
class ArmTrajectory(Trajectory):
    """A :class:`~sim.executor.Trajectory` of one of the two arms."""

    arm: str = ""

    def to_json(self) -> dict:
        return {**super().to_json(), "arm": self.arm}


def arm_kinematics(name: str) -> ArmKinematics:
    """The pinocchio model of arm ``name`` of the ring_transfer scene (its base, the board,
    the fingers at the scene's opening)."""
    position, yaw = ts.ARM_BASES[name]
    return ArmKinematics(name, position, yaw, ts.BOARD_EXTENT, finger_opening=ts.FINGER_OPEN)


def facing_rotation(approach: np.ndarray, finger_axis: np.ndarray) -> np.ndarray:
    """Grasp-frame rotation (3, 3) with its z axis along ``approach`` and its finger axis (y)
    along ``finger_axis`` (both (3,), orthogonal)."""
    z = np.asarray(approach, dtype=float) / np.linalg.norm(approach)
    y = np.asarray(finger_axis, dtype=float) / np.linalg.norm(finger_axis)
    return np.column_stack([np.cross(y, z), y, z])


def turn_path(start: np.ndarray, goal: np.ndarray) -> Callable[[float], np.ndarray]:
    """The rotations (3, 3) from ``start`` to ``goal`` on the shortest arc, as a function of
    the fraction of the way (0..1): Rodrigues' formula about the one axis of the turn."""
    rotvec = Rotation.from_matrix(start.T @ goal).as_rotvec()
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-9:
        return lambda fraction: start
    k = rotvec / angle
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    square = cross @ cross

    def at(fraction: float) -> np.ndarray:
        theta = angle * min(max(fraction, 0.0), 1.0)
        return start @ (np.eye(3) + math.sin(theta) * cross + (1.0 - math.cos(theta)) * square)

    return at


def rotation_angle(first: np.ndarray, second: np.ndarray) -> float:
    """Angle (radians) of the rotation between two rotations (3, 3)."""
    cosine = (np.trace(first.T @ second) - 1.0) / 2.0
    return float(math.acos(min(1.0, max(-1.0, cosine))))


def rim_direction(
    centre_xy: np.ndarray,
    preferred: np.ndarray,
    tall_pegs_xy: np.ndarray,
    own_peg_xy: np.ndarray | None,
    step_deg: float = 5.0,
    feasible: Callable[[np.ndarray], bool] | None = None,
) -> np.ndarray:
    """The grasp direction (2,, unit, from the ring's centre) nearest ``preferred`` where the
    hand is clear: its footprint keeps ``HAND_PEG_MARGIN`` from the tall pegs (the short
    grey pegs stay under it) and the inner finger, reaching ``INNER_FINGER_REACH`` from the
    rim towards the centre, keeps ``INNER_FINGER_MARGIN`` from the peg the ring sits on;
    with ``feasible``, a clear direction must also pass it (an IK, tried only there).
    Without a clear direction, the one with the most clearance."""

    def clearance(axis: np.ndarray) -> float:
        grasp = centre_xy + axis * ts.RING_RADIUS
        clear = hand_clearance(grasp, axis, tall_pegs_xy) - HAND_PEG_MARGIN
        if own_peg_xy is not None:
            clear = min(clear, _finger_clearance(grasp, axis, own_peg_xy))
        if clear >= 0.0 and feasible is not None and not feasible(axis):
            return -math.inf
        return clear

    return nearest_clear_direction(preferred, clearance, 0.0, step_deg)


def lowest_point(ring: object) -> float:
    """Height (metres) of the lowest point of a perceived ring (its fitted centre and
    plane normal, ``ring.pose``)."""
    tilt = abs(float(np.asarray(ring.pose.axis)[2]))
    lowest = ring.pose.center[2] - ts.RING_OUTER_RADIUS * math.sqrt(max(0.0, 1.0 - tilt**2))
    return float(lowest - ts.RING_TUBE_RADIUS * tilt)


def rim_rise(radial: np.ndarray, axis: np.ndarray) -> float:
    """Height of the rim point in horizontal direction ``radial`` (2,, unit) above the
    ring's centre, per metre of radius, for a ring whose plane has unit normal ``axis`` (3,):
    the point of the ring's plane in that direction."""
    direction = np.array([radial[0], radial[1], 0.0])
    in_plane = direction - (direction @ axis) * axis
    return float(in_plane[2] / np.linalg.norm(in_plane))


def _finger_clearance(grasp: np.ndarray, axis: np.ndarray, peg_xy: np.ndarray) -> float:
    """Distance (metres, minus the peg's radius and margin) from a peg's axis to the inner
    finger: the segment from the rim ``FINGER_OPEN`` inwards to ``INNER_FINGER_REACH``."""
    near = grasp - axis * ts.FINGER_OPEN
    far = grasp - axis * INNER_FINGER_REACH
    segment = far - near
    t = float(np.clip((peg_xy - near) @ segment / (segment @ segment), 0.0, 1.0))
    distance = float(np.linalg.norm(peg_xy - (near + t * segment)))
    return distance - ts.PEG_RADIUS - INNER_FINGER_MARGIN


def followed(result: IKResult, q: np.ndarray) -> bool:
    """Whether an arm at joints ``q`` (7,) follows the IK ``result``: neither a jump
    (``IK_JUMP``) nor a miss (``IK_MISS``)."""
    return float(np.abs(result.q - q).max()) <= IK_JUMP and result.error <= IK_MISS


def parallel(*motions: Generator) -> Generator[None, None, None]:
    """Run several per-step generators side by side, one step each per ``yield``."""
    running = list(motions)
    while running:
        for motion in list(running):
            try:
                next(motion)
            except StopIteration:
                running.remove(motion)
        if running:
            yield


class ArmMotion(GraspFrameMotion):
    """One arm's motions (:class:`~sim.executor.GraspFrameMotion`), the wrist's orientation a
    rotation (3, 3) that may turn a ring upright.

    ``command`` solves pinocchio IK from the previous commanded configuration (one IK branch
    along a path) and sends the joints with the path's velocity; every commanded
    configuration is checked against the board, the pegs and the other arm; ``plan`` solves
    a goal with sampled, collision-free IK that also refuses the other arm's current
    configuration.
    """

    start_q = ts.START_Q

    def __init__(
        self,
        scene: ts.RingTransferScene,
        name: str,
        kinematics: ArmKinematics,
        other: Callable[[], tuple[ArmKinematics, np.ndarray]],
        rng: np.random.Generator,
        times: StageTimes,
    ) -> None:
        super().__init__(scene.arm(name), kinematics, times)
        self.scene = scene
        self.name = name
        self._other = other
        self._rng = rng
        self.predicted_contacts: Counter[str] = Counter()
        self._steps = 0

    # -- state -------------------------------------------------------------------------

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured grasp-frame position (3,) and rotation (3, 3), world frame."""
        position, quaternion = self.arm.ee_pose()
        return np.asarray(position, dtype=float), quaternion_to_matrix(quaternion)

    @property
    def start_position(self) -> np.ndarray:
        """Where ``START_Q`` puts the grasp frame (3,), by this arm's kinematics."""
        return self.kinematics.fk(self.start_q)[:3, 3]

    def at_start(self) -> bool:
        return bool(
            np.linalg.norm(self.pose()[0] - ts.START_EE_POSITION[self.name]) < START_TOLERANCE
        )

    def turn(self, start: np.ndarray, goal: np.ndarray) -> Callable[[float], np.ndarray]:
        return turn_path(start, goal)

    def turn_seconds(self, start: np.ndarray, goal: np.ndarray) -> float:
        return rotation_angle(start, goal) / ROTATION_SPEED

    # -- commands ----------------------------------------------------------------------

    def command(self, position: np.ndarray, rotation: np.ndarray) -> None:
        """Send the joints of the grasp-frame pose (world frame), with the path's velocity."""
        with self.times.measure("ik"):
            result = self.kinematics.ik(position, rotation, q0=self.q)
        if not result.success:
            logger.debug(
                "%s IK inexact at %s (error %.4f)", self.name, np.round(position, 4), result.error
            )
        if not followed(result, self.q):
            logger.debug(
                "%s IK jumps %.2f rad or misses by %.3f m at %s: held",
                self.name,
                float(np.abs(result.q - self.q).max()),
                result.error,
                np.round(position, 4),
            )
            self.command_joints(self.q)
            return
        self.command_joints(result.q)

    def command_joints(self, q: np.ndarray) -> None:
        super().command_joints(q)
        self._check()

    def to_start(self, run: ActionRun | None = None) -> ActionGenerator:
        """:meth:`GraspFrameMotion.to_start` from the measured joints: its first step's
        velocity leads from where the arm is, not from the last command."""
        self.sync()
        yield from super().to_start(run)

    def _risen(self) -> np.ndarray:
        """Where :meth:`rise_to_start` first takes the grasp frame (3,): ``CLEAR_VIEW_LIFT``
        above where it is, clear of the rings and pegs below."""
        return self.pose()[0] + np.array([0.0, 0.0, CLEAR_VIEW_LIFT])

    def rise_to_start(self) -> ActionGenerator:
        """Rise by ``CLEAR_VIEW_LIFT``, clear of the rings and pegs below, then go to start."""
        yield from self.line(_NO_RUN, None, self._risen())
        yield from self.to_start()

    def rises_to_start_clear(self) -> bool:
        """Whether :meth:`rise_to_start`'s configurations, one in ``COLLISION_CHECK_PERIOD``
        as :meth:`_check` samples them, keep clear of the other arm where it is commanded."""
        lift = self.line_path(self._risen())[COLLISION_CHECK_PERIOD - 1 :: COLLISION_CHECK_PERIOD]
        measured = np.asarray(self.arm.arm_positions(), dtype=float)
        configurations = [q for _, q in self._solved_along(lift, measured)]
        risen = configurations[-1] if configurations else measured
        configurations += joint_path(risen, self.start_q)[
            COLLISION_CHECK_PERIOD - 1 :: COLLISION_CHECK_PERIOD
        ]
        other, q_other = self._other()
        return not any(arms_collide(self.kinematics, c, other, q_other) for c in configurations)

    def _check(self) -> None:
        self._steps += 1
        if self._steps % COLLISION_CHECK_PERIOD:
            return
        if self.kinematics.in_collision(self.q):
            self.predicted_contacts["board_or_peg"] += 1
        other, q_other = self._other()
        touching = touching_links(self.kinematics, self.q, other, q_other, first_only=True)
        if touching:
            self.predicted_contacts["other_arm"] += 1
            logger.info(
                "%s arm at %s: commanded configuration touches the other arm (%s - %s)",
                self.name,
                np.round(self.kinematics.fk(self.q)[:3, 3], 3).tolist(),
                *touching[0],
            )

    def line_reaches(self, goal: np.ndarray, rotation: np.ndarray) -> bool:
        """Whether the arm would follow every command of :meth:`line` from the measured pose
        to ``goal`` (3,) and ``rotation`` (3, 3), each solved from the last as the line does:
        the wrist's joint limits, which a goal's sampled IK does not see on the way."""
        path = self.line_path(goal, rotation)
        return all(follows for follows, _ in self._solved_along(path, self.q))

    def _solved_along(
        self, path: list[tuple[np.ndarray, np.ndarray]], q: np.ndarray
    ) -> Iterator[tuple[bool, np.ndarray]]:
        """Each grasp-frame pose of ``path`` solved from the configuration before it (from
        ``q`` (7,) first), as :meth:`command` solves them: whether the arm follows the
        solution (:func:`followed`), and the configuration it is then at (held where not)."""
        for position, rotation in path:
            with self.times.measure("ik"):
                result = self.kinematics.ik(position, rotation, q0=q)
            follows = followed(result, q)
            if follows:
                q = result.q
            yield follows, q

    def plan(self, position: np.ndarray, rotation: np.ndarray) -> IKResult:
        """Sampled IK of a pose, collision-free against the board, the pegs and the other
        arm's current configuration (``success`` False when there is none)."""
        other, q_other = self._other()
        with self.times.measure("ik"):
            result = self.kinematics.sample_ik(
                position,
                rotation,
                q_prev=self.q,
                rng=self._rng,
                reject=lambda q: arms_collide(self.kinematics, q, other, q_other),
            )
        if not result.success:
            logger.info(
                "%s arm: no collision-free IK at %s (error %.3g)",
                self.name,
                np.round(position, 3).tolist(),
                result.error,
            )
        return result


class TransferExecutor(DecisionExecutor):
    """Executes ring_transfer decisions on a :class:`~sim.transfer_scene.RingTransferScene`.

    Parameters
    ----------
    scene : RingTransferScene
    kinematics : dict of ArmKinematics, optional
        Per arm (default: :func:`arm_kinematics`).
    gestures : dict, optional
        ``{"move_and_grasp": DMP, "carry_and_leave": DMP}`` (default: the shipped ones).
    on_step : callable, optional
        Called with the running action after every physics step (fault injection).

    Attributes
    ----------
    observation : dict or None
        The last observation (the worker sets it every control period; a re-targeted
        approach re-reads the ring from it).
    perception : Perception or None
        The perception of the same frame (the ring's fitted plane, which the observation
        does not carry).
    holder : dict[str, str]
        Ring color -> the arm the executor last closed on it and has not opened since.
    times : StageTimes
        Seconds spent in physics and IK (``sim.timing``), for the episode's ``stages``.
    """

    ACTIONS = ACTIONS
    HOLD = transfer_decision("hold")
    PEG_KEY = "id"
    run_type = TransferRun
    trajectory_type = ArmTrajectory

    def __init__(
        self,
        scene: ts.RingTransferScene,
        kinematics: dict[str, ArmKinematics] | None = None,
        gestures: dict | None = None,
        on_step: Callable[[TransferRun], None] | None = None,
    ) -> None:
        super().__init__(scene, gestures, on_step, StageTimes())
        self.kinematics = kinematics or {name: arm_kinematics(name) for name in ts.ARMS}
        rng = np.random.default_rng([scene.seed, 11])  # the sampled IK's own generator
        self.motion = {
            name: ArmMotion(
                scene, name, self.kinematics[name], self._other_of(name), rng, self.times
            )
            for name in ts.ARMS
        }
        self.perception: object | None = None  # the plant's Perception of the last frame
        self.holder: dict[str, str] = {}
        self._in_hand: dict[str, np.ndarray] = {}  # arm -> ring centre in its grasp frame (3,)
        self._pegs_set = False

    def _other_of(self, name: str) -> Callable[[], tuple[ArmKinematics, np.ndarray]]:
        other = next(n for n in ts.ARMS if n != name)
        return lambda: (self.kinematics[other], self.motion[other].q)

    # -- entry points --------------------------------------------------------------------

    def _observe(self, observation: dict) -> None:
        super()._observe(observation)
        if not self._pegs_set:  # pegs never move: the collision model takes them once
            for kinematics in self.kinematics.values():
                kinematics.set_pegs(observation.get("pegs", []))
            self._pegs_set = True

    def _check(self, decision: Decision) -> None:
        needs_arm = decision.action in ("move_and_grasp", "extract", "carry_and_leave", "handover")
        if needs_arm and decision.arm not in ts.ARMS:
            raise ValueError(f"{decision.action} needs an arm, got {decision.arm!r}")
        if decision.action == "handover" and decision.to_arm in (None, decision.arm):
            raise ValueError(f"handover needs the other arm as to_arm, got {decision.to_arm!r}")

    def _sync(self) -> None:
        for motion in self.motion.values():
            motion.sync()

    def predicted_contacts(self) -> dict[str, int]:
        """Collision checks that failed along the commanded paths, per arm and kind."""
        return {
            f"{name}:{kind}": count
            for name, motion in self.motion.items()
            for kind, count in sorted(motion.predicted_contacts.items())
        }

    def tracked_arm(self, run: TransferRun | None, ring: str | None) -> str | None:
        """The arm whose hand should hold ``ring`` now: the run's holder while it runs, else
        the executor's record."""
        if run is not None and run.holder is not None and run.ring == ring:
            return run.holder
        return self.holder.get(ring)

    # -- geometry from the observation ---------------------------------------------------

    def _grasp_pose(
        self,
        run: TransferRun,
        yaw_reference: float,
        plannable: Callable[[np.ndarray, np.ndarray], bool] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Grasp-frame position (3,) and rotation (3, 3) for the ring the run approaches.

        The arm pinches the rim facing its own base (``TOWARD_BASE``): its hand stays on its
        side of the ring, and a ring handed over is held at the diameter between the arms.
        The fingers close across the tube, along the radius; when the hand or the inner
        finger would hit a peg there, the nearest clear rim point is taken instead
        (:func:`rim_direction`), and with ``plannable`` (position, rotation -> bool) the
        nearest clear one whose pose passes it. The decision's target (perception's grasp
        point) locates the ring when perception does not see it in this frame.
        """
        target = np.asarray(run.target, dtype=float)
        ring = self._observed_ring(run.ring)
        if ring is None:
            centre = target - np.array([*ts.TOWARD_BASE[run.arm], 0.0]) * ts.RING_RADIUS
        else:
            centre = np.asarray(ring["position"], dtype=float)
        tall = np.array(
            [p["position"][:2] for p in self._pegs() if (p.get("height") or 0.1) > 0.045]
        ).reshape(-1, 2)
        own = self._peg(ring.get("on_peg")) if ring else None
        own_xy = None if own is None else np.asarray(own["position"][:2], dtype=float)
        seen = self._perceived(run.ring)
        axis = None if seen is None else np.asarray(seen.pose.axis, dtype=float)

        def pose(radial: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            yaw = nearest_equivalent_yaw(math.atan2(radial[1], radial[0]), yaw_reference)
            grasp = centre[:2] + radial * ts.RING_RADIUS
            # a ring propped on a peg lies tilted: its tube is higher or lower at this rim
            # point than at its centre (1 cm at 9 degrees, seed 301)
            z = centre[2] + (0.0 if axis is None else rim_rise(radial, axis) * ts.RING_RADIUS)
            position = np.array([*grasp, max(z + GRASP_OVER_TUBE, ts.RIM_GRASP_HEIGHT)])
            return position, down_rotation(yaw)

        feasible = None if plannable is None else (lambda radial: plannable(*pose(radial)))
        return pose(
            rim_direction(centre[:2], ts.TOWARD_BASE[run.arm], tall, own_xy, feasible=feasible)
        )

    def _turns_to_grasp(self, run: TransferRun, motion: ArmMotion) -> bool:
        """Whether ``motion``'s arm can follow a straight line from where it is to the
        pre-grasp of the run's ring (the approach's DMP goes about that way)."""
        position, rotation = self._grasp_pose(run, yaw_of(motion.pose()[1]))
        return motion.line_reaches(position + np.array([0.0, 0.0, PREGRASP_HEIGHT]), rotation)

    def _keep_in_hand(self, arm: str, centre: np.ndarray) -> None:
        """Remember where the ring's centre (3,) is in ``arm``'s grasp frame (a rigid pinch)."""
        position, rotation = self.motion[arm].pose()
        self._in_hand[arm] = rotation.T @ (centre - position)

    def _centre_offset(self, arm: str, rotation: np.ndarray) -> np.ndarray:
        """The held ring's centre relative to ``arm``'s grasp frame at ``rotation`` (3,)."""
        local = self._in_hand.get(arm)
        if local is None:  # not grasped by this executor: as if at the rim towards the base
            local = np.array([0.0, 0.0, -GRASP_OVER_TUBE])
        return rotation @ local

    # -- shared pieces -------------------------------------------------------------------

    def _park_other(self, arm: str) -> Generator[None, None, None]:
        """Send the arm that is not ``arm`` back to start if it is away and open."""
        other = next(n for n in ts.ARMS if n != arm)
        parked, acting = self.motion[other], self.motion[arm]
        if parked.at_start() or self.scene.arm(other).gripper_state() != "open":
            return
        # After a change of arm mid-motion the acting arm may stand in the parked arm's way
        # (seed 2033: Q2 chose the other arm while one rose to start, and the parked arm's
        # hand went through the acting one's): the acting arm goes to start first.
        if (
            not acting.at_start()
            and not parked.rises_to_start_clear()
            and acting.rises_to_start_clear()
        ):
            logger.info("%s arm goes to start first: it is in the %s arm's way", arm, other)
            yield from acting.rise_to_start()
        yield from parked.rise_to_start()

    def _lift_clear(self, run: TransferRun, arm: str, trajectory: Trajectory) -> ActionGenerator:
        """Lift straight up until the held ring's centre is at ``CARRY_RING_HEIGHT``."""
        motion = self.motion[arm]
        position, rotation = motion.pose()
        centre_z = position[2] + self._centre_offset(arm, rotation)[2]
        if centre_z < CARRY_RING_HEIGHT:
            goal = position + np.array([0.0, 0.0, CARRY_RING_HEIGHT - centre_z])
            yield from motion.line(run, "lift", goal, trajectory=trajectory)

    # -- actions -------------------------------------------------------------------------

    def _move_to_start(self, run: TransferRun) -> ActionGenerator:
        run.phase = "joint_motion"
        for name in ts.ARMS:
            open_hand(self.scene.arm(name))
        self.holder.clear()
        yield from parallel(*(self.motion[name].to_start() for name in ts.ARMS))
        return "done"

    def _clear_view(self, run: TransferRun) -> ActionGenerator:
        run.phase = "clear_view"

        yield from parallel(
            *(motion.rise_to_start() for motion in self.motion.values() if not motion.at_start())
        )
        return "done"

    def _move_and_grasp(self, run: TransferRun) -> ActionGenerator:
        needs_target(run)
        arm, motion = run.arm, self.motion[run.arm]
        yield from self._park_other(arm)
        # A hand turned away from pointing down (a giver after a failed hand-over) may not
        # turn back along the approach: its wrist meets a joint limit and the arm holds still
        # (seed 2014, none: three grasps closed on nothing). It goes to start first.
        if not motion.at_start() and not self._turns_to_grasp(run, motion):
            yield from motion.rise_to_start()
        trajectory = self._begin("move_and_grasp", run.ring, arm=arm)
        hand = self.scene.arm(arm)
        open_hand(hand)
        self.holder.pop(run.ring, None)
        _, rotation = motion.pose()
        current_yaw = yaw_of(rotation)
        goal = GraspGoal(run, lambda: self._grasp_pose(run, current_yaw))
        if not motion.plan(*goal.pose).success:
            # e.g. a finger on a short grey peg beside a fallen ring (seed 301): the nearest
            # clear rim point with a collision-free pose
            goal = GraspGoal(
                run,
                lambda: self._grasp_pose(run, current_yaw, lambda p, r: motion.plan(p, r).success),
            )
            if not motion.plan(*goal.pose).success:
                trajectory.outcome = "failed"
                return "failed"
        # a moved ring's grasp rotation at once: its hand may not clear the pegs at the first
        # one (seed 1731, move: the hand's side pressed on a tall peg until the descent turned)
        yield from self._approach(run, motion, lambda: (goal.pregrasp(), goal.pose[1]), trajectory)
        grasp, grasp_rotation = goal.pose
        if not (yield from self._close_on(run, motion, hand, grasp, grasp_rotation, trajectory)):
            logger.info("move_and_grasp(%s, %s): the hand closed on nothing", arm, run.ring)
            trajectory.outcome = "failed"
            hand.open_gripper()
            yield from motion.line(
                run, "back_off", grasp + np.array([0.0, 0.0, PREGRASP_HEIGHT]), None, None
            )
            return "failed"
        ring = self._observed_ring(run.ring)
        centre = np.asarray(ring["position"], dtype=float) if ring else grasp
        self._keep_in_hand(arm, np.array([*centre[:2], grasp[2] - GRASP_OVER_TUBE]))
        self.holder[run.ring] = arm
        trajectory.outcome = "done"
        return "done"

    def _extract(self, run: TransferRun) -> ActionGenerator:
        arm, motion = run.arm, self.motion[run.arm]
        trajectory = self._begin("extract", run.ring, arm=arm)
        ring = self._observed_ring(run.ring)
        peg = self._peg(ring.get("on_peg")) if ring else None
        top = (peg.get("height") or ts.START_PEG_HEIGHT) if peg else ts.START_PEG_HEIGHT
        lifted_centre = top + EXTRACT_MARGIN + ts.RING_TUBE_RADIUS
        if run.target is not None:
            lifted_centre = max(lifted_centre, float(run.target[2]))
        position, rotation = motion.pose()
        centre_z = position[2] + self._centre_offset(arm, rotation)[2]
        goal = position + np.array([0.0, 0.0, max(0.0, lifted_centre - centre_z)])
        if not motion.plan(goal, rotation).success:
            trajectory.outcome = "failed"
            return "failed"
        yield from motion.line(run, "lift", goal, rotation, trajectory)
        if not holds_something(self.scene.arm(arm)):
            logger.info("extract(%s, %s): the hand holds nothing", arm, run.ring)
            self.scene.arm(arm).open_gripper()
            self.holder.pop(run.ring, None)
            trajectory.outcome = "failed"
            return "failed"
        trajectory.outcome = "done"
        return "done"

    def _carry_and_leave(self, run: TransferRun) -> ActionGenerator:
        needs_target(run)
        arm, motion = run.arm, self.motion[run.arm]
        run.holder = arm
        yield from self._park_other(arm)
        trajectory = self._begin("carry_and_leave", run.ring, arm=arm)
        release = np.asarray(run.target, dtype=float)  # where the ring's centre is released
        top = self._peg_top(run.peg, release)
        self._refresh_in_hand(arm, run.ring)
        _, rotation = motion.pose()
        offset = self._centre_offset(arm, rotation)
        above = release + np.array([0.0, 0.0, CARRY_CLEARANCE]) - offset
        lower = above.copy()
        # A pinched ring may hang a few degrees off level: the hand, not the ring's centre,
        # sets how low the grasp frame may go over the peg.
        lower[2] = max(top - THREAD_DEPTH - offset[2], top + HAND_TOP_CLEARANCE - HAND_UNDERSIDE)
        shift = self._thread_shift(motion, lower, rotation, offset)
        if shift is None or not motion.plan(above + shift, rotation).success:
            # A ring hanging far off level in the pinch (seed 1902, move: after its hand-over)
            # leaves the hand no collision-free pose over the peg, and every retry holds it
            # the same way: it is set down where both arms reach and grasped afresh.
            yield from self._set_down(run, arm, np.asarray(ts.HANDOVER_POINT), trajectory)
            trajectory.outcome = "failed"
            return "failed"
        above, lower = above + shift, lower + shift
        yield from self._lift_clear(run, arm, trajectory)
        yield from self._gesture(
            motion, run, "carry_and_leave", "carry", lambda: (above, rotation), trajectory, run.peg
        )
        # Committed from here: a ring threaded on its peg while still in the hand is both
        # on a peg and tracked, a state no rule accepts.
        run.atomic = True
        yield from motion.line(run, "lower", lower, rotation, trajectory)
        run.phase = "release"
        self.scene.arm(arm).open_gripper()
        self.holder.pop(run.ring, None)
        run.holder = None
        yield from motion.wait(0.4, trajectory)
        run.atomic = False
        yield from motion.line(
            run, "retreat", lower + np.array([0.0, 0.0, RETREAT_HEIGHT]), rotation, trajectory
        )
        trajectory.outcome = "done"
        yield from motion.to_start()
        return "done"

    def _thread_shift(
        self, motion: ArmMotion, lower: np.ndarray, rotation: np.ndarray, offset: np.ndarray
    ) -> np.ndarray | None:
        """How far (3,) to move the threading pose ``lower`` so that its IK is collision-free,
        or None. The inner finger hangs in the ring's hole beside the peg; with the ring
        held a few millimetres nearer the fingers than its radius (the pinch creeps) it can
        touch the peg there. The ring's centre then moves away from the fingers, up to
        ``THREAD_MAX_SHIFT`` from the peg's axis, which the 5.2 cm hole around a 1 cm peg
        leaves plenty of room for."""
        away = -np.array([offset[0], offset[1], 0.0])
        away /= max(float(np.linalg.norm(away)), 1e-9)
        for k in range(round(THREAD_MAX_SHIFT / THREAD_SHIFT_STEP) + 1):
            shift_len = k * THREAD_SHIFT_STEP
            shift = away * shift_len
            if motion.plan(lower + shift, rotation).success:
                if k:
                    logger.info(
                        "%s: threading %.0f mm off the peg's axis", motion.name, 1000 * shift_len
                    )
                return shift
        return None

    def _handover(self, run: TransferRun) -> ActionGenerator:
        giver, receiver = run.arm, run.to_arm
        give, take = self.motion[giver], self.motion[receiver]
        run.holder = giver
        # A receiver away from start may hover right where the giver presents the ring
        # (seed 501: every pose of either hand collided): it comes from start.
        yield from self._park_other(giver)
        point = np.asarray(run.target if run.target is not None else ts.HANDOVER_POINT, dtype=float)
        self._refresh_in_hand(giver, run.ring)
        trajectory = self._begin("handover", run.ring, arm=giver)
        # The giver comes to the ring's face from behind (+x) and the receiver from the
        # camera's side, or, when a tall peg is in the giver's arm's way, the other way round.
        for side in (1.0, -1.0):
            give_rotation, take_grasp, take_rotations = self._handover_poses(
                giver, receiver, point, side
            )
            give_goal = point - self._centre_offset(giver, give_rotation)
            presented = give.plan(give_goal, give_rotation)
            # The receiver's poses are planned against the giver at its hand-over pose;
            # either way round of its (symmetric) fingers will do.
            saved, give.q = give.q, presented.q
            take_rotation = next(
                (
                    rotation
                    for rotation in take_rotations
                    if presented.success
                    and take.plan(take_grasp - HANDOVER_BACKOFF * rotation[:, 2], rotation).success
                    and take.plan(take_grasp, rotation).success
                ),
                None,
            )
            give.q = saved
            if take_rotation is not None:
                break
        if take_rotation is None:
            yield from self._set_down(run, giver, point, trajectory)
            trajectory.outcome = "failed"
            return "failed"
        take_pre = take_grasp - HANDOVER_BACKOFF * take_rotation[:, 2]
        # The ring stays flat over the pegs and turns upright only above the centre strip,
        # where no peg stands: the DMP ends above the hand-over point, a line presents it.
        staged_rotation = down_rotation(yaw_of_finger_axis(give_rotation[:, 1]))
        staged = point + np.array([0.0, 0.0, STAGING_HEIGHT])
        staged -= self._centre_offset(giver, staged_rotation)
        yield from self._lift_clear(run, giver, trajectory)
        yield from self._gesture(
            give, run, "carry_and_leave", "bring", lambda: (staged, staged_rotation), trajectory
        )
        yield from give.line(run, "present", give_goal, give_rotation, trajectory)
        # A rim pinch lets the ring turn a little about the tube it holds, so where the far
        # rim is comes from the camera, once the presented ring is still.
        run.phase = "look"
        yield from give.wait(PRESENT_SETTLE, trajectory)
        # The pinch creeps: the ring turns slowly about the tube the giver holds, upright
        # now, so its far rim swings towards the giver's hand. The giver turns it back about
        # that tube, by the angle the camera sees, before the receiver comes.
        turn = self._upright_error(run.ring)
        if turn is not None and abs(turn) > MAX_PRESENT_TURN:
            run.phase = "straighten"
            position, rotation = give.pose()
            straight = _about_z(-turn) @ rotation
            yield from give.line(run, None, position, straight, trajectory)
            run.phase = "look"
            yield from give.wait(PRESENT_SETTLE, trajectory)

        def rim() -> tuple[np.ndarray, np.ndarray] | None:
            return self._opposite_rim(run.ring, give.pose()[0], take_rotation)

        def aim(seen: tuple[np.ndarray, np.ndarray] | None, come: bool = False) -> bool:
            """Take the ``seen`` rim as the grasp, and, to ``come`` from start, the
            pre-grasp behind it as the way in, where the receiving hand has collision-free
            poses (False if it has none; True, keeping the aim, if the ring is not seen).
            A hand already at its pre-grasp backs off to it after a miss."""
            nonlocal take_grasp, take_rotation, take_pre
            if seen is None:
                return True
            grasp, rotation = seen
            pre = grasp - HANDOVER_BACKOFF * rotation[:, 2]
            if not take.plan(grasp, rotation).success or (
                come and not take.plan(pre, rotation).success
            ):
                return False
            take_grasp, take_rotation = grasp, rotation
            take_pre = pre if come else take_pre
            return True

        def miss(why: str, reached: bool = True) -> ActionGenerator:
            logger.info("handover(%s -> %s): %s", giver, receiver, why)
            if reached:
                hand.open_gripper()
                yield from take.line(run, "back_off", take_pre, take_rotation, receiving)
            yield from self._set_down(run, giver, point, trajectory)
            trajectory.outcome = receiving.outcome = "failed"
            return "failed"

        receiving = self._begin("handover", run.ring, arm=receiver)
        hand = self.scene.arm(receiver)
        # A ring turned in the pinch can put the rim it offers right at the giver's hand
        # (seed 1613: the receiving fingers reached in beside the giver's, and the giver's
        # withdraw then drove its hand into them and threw the ring off the board), so a
        # rim the receiving hand cannot take without touching the other arm is not taken.
        if not aim(rim(), come=True):
            return (yield from miss("no collision-free receiving pose at the rim it sees", False))
        open_hand(hand)
        yield from self._gesture(
            take, run, "move_and_grasp", "receive", lambda: (take_pre, take_rotation), receiving
        )
        # The pinch creeps on while the receiver comes (2.3 cm in 2 s, seed 301): the rim
        # is looked up again from the pre-grasp, before the last straight reach.
        if not aim(rim()):
            return (
                yield from miss("no collision-free grasp of the rim it sees from its pre-grasp")
            )
        yield from take.line(run, "reach_in", take_grasp, take_rotation, receiving)
        # It creeps on during the reach too (seed 1602: the far rim swung 13 mm along the
        # receiver's approach in 1.5 s, and the fingers closed short of the tube): the hand
        # follows the rim the camera sees, where it has a collision-free pose. A rim further
        # off than creep takes it there was knocked, and is not chased.
        for _ in range(RIM_FOLLOW_MOVES):
            seen = rim()
            if seen is None:
                break
            off = float(np.linalg.norm(take.pose()[0] - seen[0]))
            if not RIM_FOLLOW_TOLERANCE < off < RIM_FOLLOW_REACH or not aim(seen):
                break
            yield from take.line(run, None, take_grasp, take_rotation, receiving)
        run.phase = "close"
        hand.close_gripper()
        yield from take.wait(0.6, receiving)
        if not holds_something(hand):
            return (yield from miss("the receiving hand closed on nothing"))
        position, rotation = give.pose()
        centre = position + rotation @ self._in_hand.get(giver, np.zeros(3))
        self._keep_in_hand(receiver, centre)
        run.phase = "release"
        # wide: the receiver's pinch can turn the ring onto the giver's open inner finger,
        # 8 mm from the tube, and the withdraw then drags it out of the receiver's fingers
        # and hangs it on the giver's (seeds 1910 and 2033: every fault failed)
        self.scene.arm(giver).open_gripper(wide=True)
        self._in_hand.pop(giver, None)
        self.holder[run.ring] = receiver
        run.holder = receiver
        yield from give.wait(0.4, trajectory)
        withdrawn = position - WITHDRAW_DISTANCE * rotation[:, 2]
        # The receiver draws the ring back towards its own side while it turns, clear of
        # the hand-over point.
        laid = take_grasp - TURN_DRAW_BACK * take_rotation[:, 2]
        risen = withdrawn.copy()
        risen[2] = max(risen[2], point[2] + ts.RING_OUTER_RADIUS + GIVER_RISE_CLEARANCE)
        run.phase = "withdraw"
        yield from give.line(run, None, withdrawn, None, trajectory)
        yield from give.line(run, None, risen, None, trajectory)
        # The giver is back at start before the receiver turns: a 13.6-cm ring turning
        # from upright to flat sweeps past a hand that only drew back, and a joint-space
        # way back from beside the ring crosses it (seed 204: the giver's palm struck the
        # ring and jammed it in the receiver's hand).
        yield from give.to_start()
        run.phase = "turn"
        yield from self._turn_flat(run, take, laid, take_rotation, receiving)
        trajectory.outcome = receiving.outcome = "done"
        return "done"

    def _turn_flat(
        self,
        run: TransferRun,
        take: ArmMotion,
        laid: np.ndarray,
        grasp_rotation: np.ndarray,
        trajectory: Trajectory,
    ) -> ActionGenerator:
        """Turn the received ring flat with the hand at ``laid`` (3,): a straight line, the
        way round the wrist can (half a turn about the vertical gives the symmetric fingers
        the same grip), else a joint motion to a sampled IK solution of the flat pose. Along
        a line the wrist can meet its joint limit (seed 1902, move: both ways round)."""
        yaw = yaw_of_finger_axis(grasp_rotation[:, 1])
        flats = [down_rotation(yaw + half) for half in (0.0, math.pi)]
        flat = next((f for f in flats if take.line_reaches(laid, f)), None)
        if flat is not None:
            if flat is not flats[0]:
                logger.info(
                    "%s(%s): the ring is turned flat the other way round", run.name, take.name
                )
            yield from take.line(run, None, laid, flat, trajectory)
            return
        planned = next((p for p in (take.plan(laid, f) for f in flats) if p.success), None)
        if planned is None:
            logger.info(
                "%s(%s): no way to turn the ring flat; it stays as received", run.name, take.name
            )
            return
        logger.info("%s(%s): the ring is turned flat by a joint motion", run.name, take.name)
        take.sync()
        yield from take.to_joints(planned.q, None, trajectory)
        yield from take.settle(laid, trajectory)

    def _set_down(
        self, run: TransferRun, giver: str, point: np.ndarray, trajectory: Trajectory
    ) -> ActionGenerator:
        """The hand-over has no receiving pose, the receiving hand missed, or the carry has
        no threading pose: the arm holding the ring (``giver``) lays it flat on the board at
        the hand-over ``point`` (3,), where both arms reach, opens and rises. The failed
        action then tracks no ring: Q6 opens every hand and Q2 grasps the ring afresh, with
        the arm that also reaches its target peg. Presenting the same ring again fails the
        same way: a receiving finger that struck the rim pushed the ring 3.4 cm deeper into
        the giver's pinch, past the ring's face where the receiving hand has to be (seeds
        301 and 603: no receiving pose on any retry), or the ring kept turning in the pinch
        (seed 804: three misses in a row). The other arm goes back to start first; a giver
        that holds nothing only does that. A ring the fingers lost that stays jammed against
        the giver's hand is set down all the same (seed 1503: the fingers closed past it, and
        every retry found no receiving pose), and unhooked if it still hangs there once the
        hand has opened and risen."""
        yield from self._park_other(giver)
        if not (holds_something(self.scene.arm(giver)) or self._hangs_at(run.ring, giver)):
            return
        give = self.motion[giver]
        logger.info("%s(%s): the ring is set down at %s", run.name, giver, point)
        _, rotation = give.pose()
        flat = down_rotation(yaw_of_finger_axis(rotation[:, 1]))
        centre = np.array([point[0], point[1], ts.RING_TUBE_RADIUS + SET_DOWN_CLEARANCE])
        above = centre + np.array([0.0, 0.0, STAGING_HEIGHT])
        yield from self._lift_clear(run, giver, trajectory)
        yield from self._gesture(
            give,
            run,
            "carry_and_leave",
            "bring",
            lambda: (above - self._centre_offset(giver, flat), flat),
            trajectory,
        )
        laid = centre - self._centre_offset(giver, flat)
        ring = self._perceived(run.ring)
        if ring is not None:
            # A ring turned in the pinch hangs tilted below the hand: lowered as if flat, its
            # low rim is pressed into the board and out of the fingers, and the hand slides
            # into its hole (seed 1804, move: it then rode on the hand like a bracelet).
            # The hand stops where the ring the camera sees has its underside that high.
            hand_height = give.pose()[0][2]
            laid[2] = max(laid[2], hand_height - (lowest_point(ring) - SET_DOWN_CLEARANCE))
        yield from give.line(run, "set_down", laid, flat, trajectory)
        # Committed until the hand is clear: the ring let go is tracked by no hand, and the
        # rules' drop (Q6) would stop the hand at the board before it withdraws, with the
        # ring still on its finger and too low to be seen hanging (seed 2077, drop: after a
        # carry's set-down three grasps closed on nothing, the ring on the hand).
        run.atomic = True
        run.phase = "release"
        self.scene.arm(giver).open_gripper()
        self._in_hand.pop(giver, None)
        self.holder.pop(run.ring, None)
        yield from give.wait(0.4, trajectory)
        yield from give.line(run, "withdraw", laid + np.array([0.0, 0.0, STAGING_HEIGHT]))
        if self._hangs_at(run.ring, giver):
            run.phase = "unhook"
            yield from self._unhook(giver, run)
        run.atomic = False

    def _opposite_rim(
        self, color: str, held_at: np.ndarray, planned: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The receiver's grasp position (3,) and rotation (3, 3) from the ring perceived in
        the giver's hand at ``held_at`` (3,): the rim opposite the giver's fingers, the
        fingers closing along that diameter and the hand approaching the ring's face, each
        the way nearer the ``planned`` grasp rotation (3, 3). None if the ring is not seen,
        or not where a held ring can be."""
        ring = self._perceived(color)
        if ring is None:
            return None
        centre, normal = np.asarray(ring.pose.center), np.asarray(ring.pose.axis)
        diameter = centre - held_at
        diameter -= (diameter @ normal) * normal
        length = float(np.linalg.norm(diameter))
        if not 0.5 * ts.RING_RADIUS < length < 1.5 * ts.RING_RADIUS:
            logger.info("%s ring seen %.3f m from the giver's fingers; not used", color, length)
            return None
        diameter /= length
        approach = normal if normal @ planned[:, 2] >= 0.0 else -normal
        finger = diameter if diameter @ planned[:, 1] >= 0.0 else -diameter
        return centre + ts.RING_RADIUS * diameter, facing_rotation(approach, finger)

    def _upright_error(self, color: str) -> float | None:
        """How far (radians, about the vertical) the perceived upright ring's normal has
        turned from the hand-over's x axis, or None if the ring is not seen."""
        ring = self._perceived(color)
        if ring is None:
            return None
        normal = np.asarray(ring.pose.axis, dtype=float)
        normal = normal if normal[0] >= 0.0 else -normal
        return math.atan2(normal[1], normal[0])

    def _perceived(self, color: str | None) -> object | None:
        """Perception's detection of ring ``color`` in the last frame (seen, not kept)."""
        perception = self.perception
        if perception is None:
            return None
        return next((r for r in perception.rings if r.color == color and not r.hidden), None)

    def _refresh_in_hand(self, arm: str, color: str) -> None:
        """Take the held ring's centre in ``arm``'s grasp frame from the camera, when it is
        seen where a held ring can be: the pinch lets it turn a little (see
        :meth:`_opposite_rim`)."""
        ring = self._perceived(color)
        if ring is None:
            return
        position, _ = self.motion[arm].pose()
        distance = float(np.linalg.norm(np.asarray(ring.pose.center) - position))
        if 0.5 * ts.RING_RADIUS < distance < 1.5 * ts.RING_RADIUS:
            self._keep_in_hand(arm, np.asarray(ring.pose.center, dtype=float))

    def _handover_poses(
        self, giver: str, receiver: str, point: np.ndarray, side: float = 1.0
    ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """The giver's grasp-frame rotation, the receiver's grasp position and its rotations
        to try, for a ring whose centre is held at ``point`` (3,); ``side`` -1 swaps the
        faces the two hands come to.

        The ring stands vertical in the plane through the two bases (world y) and z, its
        diameter between the hands along y, the giver's fingers on its own side. A Panda
        reaching 0.64 m out keeps its joints 0.88 rad from their limits with the hand turned
        sideways (measured), far more than pointing along its own axis (0.24 rad at best,
        0.70 m out), so the hands approach the ring's two faces along x: the giver from
        behind (+x), the receiver from the camera's side (-x), pinching the rim opposite the
        giver's fingers with its finger axis either way along y (nearer its current first).
        """
        x_axis, y_axis = np.array([side, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
        toward_giver = np.array([*ts.TOWARD_BASE[giver], 0.0])
        # the finger axis sign that puts the giver's fingers on its side of the ring's centre
        local = self._in_hand.get(giver, np.array([0.0, -ts.RING_RADIUS, 0.0]))
        finger = y_axis if facing_rotation(x_axis, y_axis) @ local @ toward_giver < 0 else -y_axis
        giver_rotation = facing_rotation(x_axis, finger)
        take_grasp = point - ts.RING_RADIUS * toward_giver
        _, take_current = self.motion[receiver].pose()
        nearer = y_axis if take_current[:, 1] @ y_axis >= 0.0 else -y_axis
        return giver_rotation, take_grasp, [facing_rotation(-x_axis, f) for f in (nearer, -nearer)]

    def _drop(self, run: TransferRun) -> ActionGenerator:
        run.phase = "open"
        opened = [name for name in ts.ARMS if self.scene.arm(name).gripper_state() == "closed"]
        for name in opened:
            self.scene.arm(name).open_gripper()
        self._in_hand.clear()
        self.holder.clear()
        yield from self.motion[run.arm or ts.ARMS[0]].wait(0.4)
        # A ring lost from a rim pinch can stay hooked on the open inner finger, through its
        # hole (ring_transfer seed 11, move: the arm's next gesture lifted it off the board):
        # each opened hand draws back along its approach axis, the way that finger came in.
        run.phase = "withdraw"
        yield from parallel(*(self._draw_back(name, run) for name in opened))
        # It can also hang from a hand that was open already: the giver's, whose withdraw
        # took along a ring the receiver missed (seed 1402: carried up, then to start).
        hooked = self._hooked_on(run.ring)
        if hooked is not None:
            run.phase = "unhook"
            yield from self._unhook(hooked, run)
        return "done"

    def _hooked_on(self, color: str | None) -> str | None:
        """The open hand ring ``color`` hangs from, or None (see :meth:`_hangs_at`)."""
        return next(
            (
                name
                for name in ts.ARMS
                if self.scene.arm(name).gripper_state() == "open" and self._hangs_at(color, name)
            ),
            None,
        )

    def _hangs_at(self, color: str | None, arm: str) -> bool:
        """Whether the camera sees ring ``color`` high above the board, where only a hand
        holds it up, its centre within a ring's reach of ``arm``'s grasp point."""
        ring = self._perceived(color)
        if ring is None or ring.pose.center[2] < HOOKED_HEIGHT:
            return False
        distance = np.linalg.norm(self.motion[arm].pose()[0] - np.asarray(ring.pose.center))
        return bool(distance < HOOK_REACH)

    def _unhook(self, arm: str, run: TransferRun) -> ActionGenerator:
        """Lay the ring hanging from open hand ``arm`` on the board, then draw the hand back
        along its approach axis and rise: the finger slides out of the ring's hole while
        the board, not the hand, bears the ring. Drawn back in the air, the hand swings the
        hanging ring along. The hand goes as low as it has collision-free IK for."""
        motion = self.motion[arm]
        lowest = lowest_point(self._perceived(run.ring))
        position, rotation = motion.pose()
        logger.info(
            "%s: the %s ring hangs from the %s hand; laid on the board", run.name, run.ring, arm
        )
        for k in range(UNHOOK_STEPS, -1, -1):
            lowered = position - np.array([0.0, 0.0, (lowest + UNHOOK_PRESS) * k / UNHOOK_STEPS])
            if motion.plan(lowered, rotation).success:
                break
        yield from motion.line(run, None, lowered, rotation)
        yield from motion.wait(0.3)
        yield from self._draw_back(arm, run)
        risen = motion.pose()[0] + np.array([0.0, 0.0, CLEAR_VIEW_LIFT])
        yield from motion.line(run, None, risen, rotation)

    def _draw_back(self, arm: str, run: TransferRun) -> ActionGenerator:
        motion = self.motion[arm]
        position, rotation = motion.pose()
        yield from motion.line(run, None, position - WITHDRAW_DISTANCE * rotation[:, 2])

    def _hold(self, run: TransferRun) -> ActionGenerator:
        run.phase = "hold"
        for motion in self.motion.values():
            motion.hold()
        yield
        return "done"


def _about_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of_finger_axis(axis: np.ndarray) -> float:
    """The yaw of a horizontal finger axis (3,), for :func:`~sim.executor.down_rotation`."""
    return math.atan2(float(axis[1]), float(axis[0]))


@dataclasses.dataclass
class _NoRun:
    """Stands in for an :class:`TransferRun` where a motion reports no phase or progress."""

    phase: str = ""
    progress: float = 0.0


_NO_RUN = _NoRun()
