"""Turning a Decision into motion of the simulated Panda.

Each action is a generator of joint targets, one per physics step, wrapped in
an :class:`ActionRun` that the worker advances a control period at a time:

- ``move_to_start``: a minimum-jerk joint motion to ``START_Q``.
- ``move_and_grasp``: the ``move_and_grasp`` DMP from the current grasp-frame
  position to a pre-grasp point above the decision's target, the pegs as
  superquadric obstacles inflated by the decision's ``obstacle_radius``, the
  wrist turned so the fingers close across the ring's tube; IK to joints at
  every step; then a straight descent and the fingers close. The goal can
  change online while approaching (:meth:`ActionRun.retarget`).
- ``carry_and_leave``: a straight lift, the ``carry_and_leave`` DMP around the
  pegs to above the peg (the gripper offset so that the *ring's centre*, not
  the grasp point, ends above the peg), a straight descent over the peg, the
  fingers open, a retreat upwards.
- ``drop``: open the fingers. ``end`` and ``hold``: hold still.

Every executed grasp-frame path is kept in :attr:`Executor.trajectories` with
its goals and obstacles, for the report's 3D plots.

What the executors of both tasks share lives here: :class:`DecisionExecutor` (the
entry points, the runs counted per action, the pegs and rings read from the
observation, the trajectories) and :class:`GraspFrameMotion` (an arm's straight
lines, settling, DMPs and joint motion to start); :mod:`sim.transfer_executor`
builds ring_transfer's two arms on them.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass, field

import numpy as np

from knowledge.types import Decision
from sim import scene as scene_module
from sim.timing import StageTimes

logger = logging.getLogger(__name__)

PREGRASP_HEIGHT = 0.04
"""The approach DMP ends this far above the grasp pose (metres); a straight descent follows."""

GRASP_OVER_TUBE = scene_module.RIM_GRASP_HEIGHT - scene_module.RING_TUBE_RADIUS
"""Height of the grasp frame above the tube's centre for a ring lying flat (finger tips clear the board)."""

CARRY_CLEARANCE = 0.06
"""The ring's centre is carried this far above the release point (metres)."""

THREAD_DEPTH = 0.035
"""The ring's centre is lowered this far below the peg's top before the fingers open."""

RETREAT_HEIGHT = 0.06
"""Straight retreat upwards after releasing a ring, metres."""

LIFT_HEIGHT = 0.05
"""Straight lift after a grasp before the carry DMP starts, metres."""

MIN_GRASP_WIDTH = scene_module.RING_TUBE_RADIUS
"""A closed hand narrower than this (metres, half the tube's diameter) holds nothing."""

APPROACH_SPEED = 0.25
"""Mean Cartesian speed (m/s) that sets a DMP's duration from the distance to cover."""

MIN_DMP_DURATION = 1.0
LINE_SPEED = 0.08
"""Speed (m/s) of straight descents, lifts and retreats."""

JOINT_SPEED = 0.8
"""Mean joint speed (rad/s) of ``move_to_start``."""

SETTLE_TOLERANCE = 0.002
"""Grasp-frame position error (metres) accepted before the fingers close or open."""

START_TOLERANCE = 0.005

START_YAW = -math.pi / 2
"""Wrist yaw of ``START_Q``: the fingers close along the base's y axis."""

CLEAR_VIEW_LIFT = 0.05
"""How far (m) the grasp frame rises before the arm swings to the start pose to clear
the camera's view."""


def down_rotation(yaw: float) -> np.ndarray:
    """Rotation (3, 3) of the grasp frame pointing down with its finger axis (y) at ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[-s, c, 0.0], [c, s, 0.0], [0.0, 0.0, -1.0]])


def yaw_of(rotation: np.ndarray) -> float:
    """The finger-axis yaw of a grasp-frame rotation (3, 3)."""
    return math.atan2(rotation[1, 1], rotation[0, 1])


def quaternion_to_matrix(q: Sequence[float]) -> np.ndarray:
    """Rotation (3, 3) of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = (float(v) for v in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def nearest_equivalent_yaw(yaw: float, reference: float) -> float:
    """``yaw`` or ``yaw + pi`` (a symmetric two-finger grasp), wrapped to lie nearest ``reference``."""
    candidates = [
        reference + (c - reference + math.pi) % (2 * math.pi) - math.pi
        for c in (yaw, yaw + math.pi)
    ]
    return min(candidates, key=lambda c: abs(c - reference))


PEG_MARGIN = 0.018
"""Clearance kept between the hand's footprint (``scene.HAND_HALF_EXTENTS``) and a peg's
surface, metres: with the mesh's footprint, 18 mm keeps what the grasp planning kept before
the footprint was defined once (15 mm around one 3 mm wider)."""


def hand_clearance(grasp_xy: np.ndarray, axis: np.ndarray, pegs_xy: np.ndarray) -> float:
    """How far (metres, negative: overlap) the hand's footprint stays from the nearest peg.

    The hand, lowered to grasp a ring lying on the board, reaches below the pegs'
    tops: its footprint is a rectangle centred at ``grasp_xy`` (2,), long along the
    finger ``axis`` (2,, unit). ``pegs_xy`` (n, 2) are the pegs' axes.
    """
    if len(pegs_xy) == 0:
        return math.inf
    half_across, half_along = scene_module.HAND_HALF_EXTENTS
    d = pegs_xy - grasp_xy
    along = np.abs(d @ axis) - half_along
    across = np.abs(d @ np.array([-axis[1], axis[0]])) - half_across
    return float(np.min(np.maximum(along, across)) - scene_module.PEG_RADIUS)


def nearest_clear_direction(
    preferred: np.ndarray,
    clearance_of: Callable[[np.ndarray], float],
    margin: float,
    step_deg: float = 5.0,
) -> np.ndarray:
    """The direction (2,, unit) nearest ``preferred`` (2,) whose ``clearance_of`` (metres) is
    at least ``margin``.

    Candidates turn away from ``preferred`` in ``step_deg`` steps both ways; the first clear
    one wins, else the one with the most clearance.
    """
    base = math.atan2(preferred[1], preferred[0])
    best, best_clearance = None, -math.inf
    for k in range(int(180 / step_deg) + 1):
        for sign in (1, -1) if k else (1,):
            angle = base + sign * math.radians(k * step_deg)
            axis = np.array([math.cos(angle), math.sin(angle)])
            clearance = clearance_of(axis)
            if clearance >= margin:
                return axis
            if clearance > best_clearance:
                best, best_clearance = axis, clearance
    return best


def clear_rim_direction(
    centre_xy: np.ndarray, preferred: np.ndarray, pegs_xy: np.ndarray, step_deg: float = 5.0
) -> np.ndarray:
    """The grasp direction (2,, unit, from the ring's centre) nearest ``preferred`` whose hand
    footprint keeps ``PEG_MARGIN`` from every peg (:func:`nearest_clear_direction`)."""
    return nearest_clear_direction(
        preferred,
        lambda axis: hand_clearance(centre_xy + axis * scene_module.RING_RADIUS, axis, pegs_xy),
        PEG_MARGIN,
        step_deg,
    )


def command_cartesian(
    scene: object,
    kinematics: object,
    q_previous: np.ndarray,
    position: np.ndarray,
    yaw: float,
    max_iterations: int = 200,
) -> np.ndarray:
    """Command the grasp frame to ``position`` (3,), pointing down with finger-axis ``yaw``.

    IK is seeded at the previous command ``q_previous`` (7,), so the joints follow the path
    continuously; the joint velocity sent along is the one that reaches the new target in one
    physics step. Returns the commanded joint positions (7,).
    """
    result = kinematics.ik(
        position, down_rotation(yaw), q0=q_previous, max_iterations=max_iterations
    )
    if not result.success:
        logger.debug("IK inexact at %s (error %.4f)", np.round(position, 4), result.error)
    q = np.asarray(result.q, dtype=float)
    scene.set_arm_targets(q, (q - q_previous) / scene_module.DT)
    return q


def minimum_jerk(fraction: float) -> float:
    """The minimum-jerk profile ``10 t^3 - 15 t^4 + 6 t^5`` on [0, 1]."""
    t = min(max(fraction, 0.0), 1.0)
    return t * t * t * (10.0 + t * (-15.0 + 6.0 * t))


def joint_path(start: np.ndarray, goal: np.ndarray) -> list[np.ndarray]:
    """The configurations (7,) a minimum-jerk joint motion from ``start`` to ``goal`` (7,)
    commands, one per physics step, no joint faster than ``JOINT_SPEED`` on average."""
    goal = np.asarray(goal, dtype=float)
    n = max(2, math.ceil(np.max(np.abs(goal - start)) / JOINT_SPEED / scene_module.DT))
    return [start + minimum_jerk(k / n) * (goal - start) for k in range(1, n + 1)]


def load_gestures() -> dict:
    """The two gestures' DMPs, fitted on the shipped demonstrations (cached by motion)."""
    from motion.demonstrations import GESTURES, fitted_dmp

    return {gesture: fitted_dmp(gesture) for gesture in GESTURES}


def open_hand(hand: object) -> None:
    """Open ``hand``'s fingers (a scene's or an arm's) unless its last command already did."""
    if hand.gripper_state() != "open":
        hand.open_gripper()


def holds_something(hand: object) -> bool:
    """Whether ``hand``'s closed fingers (a scene's or an arm's) stopped on something."""
    return hand.gripper_width() >= MIN_GRASP_WIDTH


@dataclass
class Trajectory:
    """One executed gesture, for the report (the paper's Fig. 5, lower row).

    Attributes
    ----------
    gesture : str
    ring : str
    executed : list of (3,) points
        The measured grasp-frame positions, one per physics step.
    goals : list of (3,) points
        The DMP goal, each time it was set (a moved ring adds one).
    obstacles : list of dict
        ``{"center", "axes"}`` of the superquadrics.
    outcome : str
        ``"done"``, ``"failed"``, or ``"abandoned"`` (the decision changed, e.g. a drop).
    """

    gesture: str
    ring: str | None
    start_time: float
    outcome: str = "abandoned"  # until the action finishes: "done" | "failed"
    executed: list = field(default_factory=list)
    goals: list = field(default_factory=list)
    obstacles: list = field(default_factory=list)
    pegs: list = field(default_factory=list)

    def to_json(self) -> dict:
        return {
            "gesture": self.gesture,
            "ring": self.ring,
            "start_time": self.start_time,
            "outcome": self.outcome,
            "executed": np.round(np.asarray(self.executed), 5).tolist(),
            "goals": np.round(np.asarray(self.goals), 5).tolist(),
            "obstacles": self.obstacles,
            "pegs": self.pegs,
        }


ActionGenerator = Generator[None, None, str]


class ActionRun:
    """One executing action; the worker advances it a control period at a time.

    Attributes
    ----------
    name, ring : str, str or None
        The action and its ring.
    index : int
        How many actions of this name ran before it in the episode.
    status : str
        ``"running"``, ``"done"`` or ``"failed"``.
    phase : str
        The current phase (e.g. ``"approach"``, ``"descend"``, ``"carry"``).
    progress : float
        Fraction of the current phase done, in [0, 1] (for a DMP: of the distance
        from its start to its goal).
    target : tuple or None
        The decision target the action pursues.
    atomic : bool
        True in the committed last part of an action (fingers closing on a ring;
        lowering a ring onto its peg and opening): no rule of the task model covers
        a half-closed hand or a ring threaded on its peg while still held, so the
        worker does not ask the reasoner until this part is over.
    """

    def __init__(
        self,
        scene: object,
        decision: Decision,
        index: int,
        body: Callable[[ActionRun], ActionGenerator],
        on_step: Callable[[ActionRun], None] | None = None,
        times: StageTimes | None = None,
    ) -> None:
        self.scene = scene
        self.on_step = on_step
        self.times = times or StageTimes()
        self.name = decision.action
        # a hold made in code names no parameters; the service's name them all
        self.ring = getattr(decision, "ring", None)
        self.peg = getattr(decision, "peg", None)
        self.obstacle_radius = decision.obstacle_radius
        self.index = index
        self.target = decision.target
        self.status = "running"
        self.phase = "start"
        self.progress = 0.0
        self.goal_changes: list[tuple[float, float, float]] = []
        self.accepts_target = False
        self.atomic = False
        self._body = body(self)

    def advance(self, n_steps: int) -> str:
        """Run ``n_steps`` physics steps; after the action finished the arm holds still."""
        for _ in range(n_steps):
            if self.status == "running":
                try:
                    next(self._body)
                except StopIteration as stop:
                    self.status = stop.value or "done"
                    logger.debug(
                        "%s(%s) %s at %.2f s", self.name, self.ring, self.status, self.scene.time
                    )
            with self.times.measure("physics"):
                self.scene.step()
            if self.on_step is not None:
                self.on_step(self)
        return self.status

    def pursues(self, decision: Decision) -> bool:
        """Whether ``decision`` asks for what this run does (its action, on its ring)."""
        return (self.name, self.ring) == (decision.action, getattr(decision, "ring", None))

    def last_action(self) -> dict:
        """This run as the ``last_action`` of the next observation."""
        return {"name": self.name, "ring": self.ring, "status": self.status}

    def retarget(self, target: tuple[float, float, float]) -> bool:
        """Change the goal online; refused outside the approach phase."""
        if not self.accepts_target or self.status != "running":
            return False
        self.target = tuple(float(v) for v in target)
        self.goal_changes.append(self.target)
        return True


class GraspGoal:
    """The grasp pose (position (3,), wrist orientation) a ``move_and_grasp`` approaches,
    solved again by ``solve()`` once the run has been re-targeted (the ring moved)."""

    def __init__(self, run: ActionRun, solve: Callable[[], tuple[np.ndarray, object]]) -> None:
        self.run = run
        self.solve = solve
        self.pose = solve()

    def pregrasp(self) -> np.ndarray:
        """The approach's goal (3,): ``PREGRASP_HEIGHT`` above the grasp position."""
        if self.run.goal_changes:
            self.run.goal_changes.clear()
            self.pose = self.solve()
        return self.pose[0] + np.array([0.0, 0.0, PREGRASP_HEIGHT])


class GraspFrameMotion:
    """One arm's motions, as generators that yield once per physics step.

    The straight line, the settling, the DMP and the joint motion to start are the same for
    every arm; a subclass says what the wrist's orientation is (a yaw for the peg-and-ring
    hand, which always points down; a rotation (3, 3) for ring_transfer's, which turns a ring
    upright), how it is measured (:meth:`pose`), commanded with a grasp-frame position
    (:meth:`command`) and turned along a path (:meth:`turn`, :meth:`turn_seconds`).

    Attributes
    ----------
    arm : object
        What moves: ``arm_positions``, ``set_arm_targets`` and ``ee_pose`` of one Panda.
    q : ndarray, shape (7,)
        The last commanded joint positions.
    """

    name = "arm"
    start_q: np.ndarray
    start_position: np.ndarray
    """The start configuration (7,) and where it puts the grasp frame (3,)."""

    def __init__(self, arm: object, kinematics: object, times: StageTimes) -> None:
        self.arm = arm
        self.kinematics = kinematics
        self.times = times
        self.q = np.asarray(arm.arm_positions(), dtype=float)

    # -- what differs between arms ---------------------------------------------------------

    def pose(self) -> tuple[np.ndarray, object]:
        """Measured grasp-frame position (3,) and wrist orientation."""
        raise NotImplementedError

    def command(self, position: np.ndarray, orientation: object) -> None:
        """Send the joints of the grasp frame at ``position`` (3,) and ``orientation``."""
        raise NotImplementedError

    def turn(self, start: object, goal: object) -> Callable[[float], object]:
        """The wrist orientation from ``start`` to ``goal`` as a function of the fraction (0..1)."""
        raise NotImplementedError

    def turn_seconds(self, start: object, goal: object) -> float:
        """The least time (s) a straight line takes to turn the wrist from ``start`` to ``goal``."""
        return 0.0

    # -- joints ----------------------------------------------------------------------------

    def sync(self) -> None:
        """Take the measured joints as the commanded ones (before a new action)."""
        self.q = np.asarray(self.arm.arm_positions(), dtype=float)

    def hold(self) -> None:
        """Hold the arm still where it is."""
        self.sync()
        self.arm.set_arm_targets(self.q)

    def command_joints(self, q: np.ndarray) -> None:
        """Send joint positions ``q`` (7,) with the velocity that reaches them in one step."""
        q = np.asarray(q, dtype=float)
        self.arm.set_arm_targets(q, (q - self.q) / scene_module.DT)
        self.q = q

    # -- motions ---------------------------------------------------------------------------

    def line(
        self,
        run: ActionRun,
        phase: str | None,
        goal: np.ndarray,
        orientation: object = None,
        trajectory: Trajectory | None = None,
    ) -> ActionGenerator:
        """A straight minimum-jerk segment of the grasp frame to ``goal`` (3,), the wrist
        turning to ``orientation`` (default: as it is) on the way, then settling there.
        ``phase`` None leaves the run's phase and progress as they are."""
        if phase is not None:
            run.phase, run.progress = phase, 0.0
        path = self.line_path(goal, orientation)
        for k, (position, turned) in enumerate(path, start=1):
            self.command(position, turned)
            if phase is not None:
                run.progress = k / len(path)
            yield
            self.record(trajectory)
        yield from self.settle(goal, trajectory)

    def line_path(self, goal: np.ndarray, orientation: object = None) -> list[tuple]:
        """The grasp-frame positions (3,) and wrist orientations that :meth:`line` commands,
        one per physics step, from the measured pose to ``goal`` (3,) and ``orientation``."""
        start, start_orientation = self.pose()
        orientation = start_orientation if orientation is None else orientation
        duration = max(
            float(np.linalg.norm(goal - start)) / LINE_SPEED,
            self.turn_seconds(start_orientation, orientation),
        )
        n = max(2, math.ceil(duration / scene_module.DT))
        turn = self.turn(start_orientation, orientation)
        fractions = (minimum_jerk(k / n) for k in range(1, n + 1))
        return [(start + s * (goal - start), turn(s)) for s in fractions]

    def settle(
        self,
        goal: np.ndarray,
        trajectory: Trajectory | None = None,
        max_steps: int = 120,
        tolerance: float = SETTLE_TOLERANCE,
    ) -> ActionGenerator:
        """Wait, at most ``max_steps``, until the grasp frame is within ``tolerance`` of
        ``goal`` (3,)."""
        for _ in range(max_steps):
            if np.linalg.norm(self.pose()[0] - goal) < tolerance:
                break
            yield
            self.record(trajectory)

    def wait(self, seconds: float, trajectory: Trajectory | None = None) -> ActionGenerator:
        for _ in range(round(seconds / scene_module.DT)):
            yield
            self.record(trajectory)

    def dmp(
        self,
        run: ActionRun,
        gesture_dmp: object,
        phase: str,
        pose_of: Callable[[], tuple[np.ndarray, object]],
        obstacles: list,
        trajectory: Trajectory,
    ) -> ActionGenerator:
        """Follow a gesture's DMP to the goal position (3,) of ``pose_of()``, re-read every
        step (online re-planning), the wrist turning to its orientation with a minimum-jerk
        profile over the DMP's time. A new orientation object is turned to from the one
        commanded at that step, over the DMP's remaining time (or the wrist's least turning
        time, if longer): the wrist never jumps."""
        run.phase, run.progress = phase, 0.0
        start, start_orientation = self.pose()
        goal, orientation = pose_of()
        duration = max(MIN_DMP_DURATION, float(np.linalg.norm(goal - start)) / APPROACH_SPEED)
        dmp_run = gesture_dmp.runner(start, goal, duration, dt=scene_module.DT, obstacles=obstacles)
        trajectory.goals.append(goal.tolist())
        trajectory.obstacles = [
            {"center": o.center.tolist(), "axes": o.axes.tolist()} for o in obstacles
        ]
        turn = self.turn(start_orientation, orientation)
        turn_start, turn_time = 0.0, dmp_run.tau

        def turned() -> object:
            return turn(minimum_jerk(min(1.0, (dmp_run.state.t - turn_start) / turn_time)))

        while not dmp_run.done:
            new_goal, new_orientation = pose_of()
            if np.linalg.norm(new_goal - goal) > 1e-6:
                goal = new_goal
                trajectory.goals.append(goal.tolist())
                logger.info(
                    "%s %s: DMP goal changed online to %s", self.name, phase, np.round(goal, 4)
                )
            if new_orientation is not orientation:
                commanded, orientation = turned(), new_orientation
                turn, turn_start = self.turn(commanded, orientation), dmp_run.state.t
                turn_time = max(
                    dmp_run.tau - turn_start,
                    self.turn_seconds(commanded, orientation),
                    scene_module.DT,
                )
            x = dmp_run.step(goal=goal)
            self.command(x, turned())
            # Progress is the share of the way covered (the DMP reaches most of its
            # goal early and then converges slowly), so "mid-carry" is mid-way.
            covered = 1.0 - np.linalg.norm(goal - x) / max(np.linalg.norm(goal - start), 1e-6)
            run.progress = float(np.clip(covered, 0.0, 1.0))
            yield
            self.record(trajectory)

    def to_start(self, run: ActionRun | None = None) -> ActionGenerator:
        """A minimum-jerk joint motion to ``start_q``, then settling at ``start_position``;
        the run's progress (if given) follows the joints."""
        yield from self.to_joints(self.start_q, run)
        yield from self.settle(self.start_position, None, 240, START_TOLERANCE)

    def to_joints(
        self,
        goal: np.ndarray,
        run: ActionRun | None = None,
        trajectory: Trajectory | None = None,
    ) -> ActionGenerator:
        """A minimum-jerk joint motion from the measured joints to ``goal`` (7,); the run's
        progress (if given) follows the joints."""
        path = joint_path(np.asarray(self.arm.arm_positions(), dtype=float), goal)
        for k, q in enumerate(path, start=1):
            self.command_joints(q)
            if run is not None:
                run.progress = k / len(path)
            yield
            self.record(trajectory)

    def record(self, trajectory: Trajectory | None) -> None:
        if trajectory is not None:
            trajectory.executed.append(self.pose()[0].tolist())


class PandaMotion(GraspFrameMotion):
    """The peg-and-ring Panda's motions: the hand points down, its orientation is the
    finger axis' yaw, and IK (:func:`command_cartesian`) follows the previous command."""

    name = "panda"
    start_q = scene_module.START_Q
    start_position = scene_module.START_EE_POSITION

    def pose(self) -> tuple[np.ndarray, float]:
        position, quaternion = self.arm.ee_pose()
        return np.asarray(position, dtype=float), yaw_of(quaternion_to_matrix(quaternion))

    def command(self, position: np.ndarray, yaw: float) -> None:
        with self.times.measure("ik"):
            self.q = command_cartesian(self.arm, self.kinematics, self.q, position, yaw)

    def turn(self, start: float, goal: float) -> Callable[[float], float]:
        return lambda fraction: start + fraction * (goal - start)


class DecisionExecutor:
    """What the executor of every task does with a decision, whatever its arms: start the
    action's generator in a run, count the runs per action, read the pegs and rings from
    the observation and keep every executed gesture for the report.

    A subclass names its ``ACTIONS`` (action ``name`` runs the generator method ``_name``;
    ``end``, the task's final action, holds still like ``hold``), the decision a ``HOLD`` is,
    the key that names a peg in the observation (``PEG_KEY``), the run and trajectory types
    it makes, and how its arms take the measured joints as commanded (:meth:`_sync`).

    Attributes
    ----------
    observation : dict or None
        The last observation (a re-targeted approach re-reads the ring from it).
    times : StageTimes
        Seconds spent in physics and IK, for the episode's ``stages``.
    trajectories : list of dict
        Every executed gesture, finished or not (:meth:`Trajectory.to_json`).
    """

    ACTIONS: tuple[str, ...]
    HOLD: Decision
    PEG_KEY = "color"
    run_type: type[ActionRun] = ActionRun
    trajectory_type: type[Trajectory] = Trajectory

    def __init__(
        self,
        scene: object,
        gestures: dict | None,
        on_step: Callable[[ActionRun], None] | None,
        times: StageTimes,
    ) -> None:
        self.scene = scene
        self.gestures = gestures or load_gestures()
        self.on_step = on_step
        self.times = times
        self.observation: dict | None = None
        self._trajectories: list[Trajectory] = []
        self._counts: Counter[str] = Counter()

    # -- entry points --------------------------------------------------------------------

    def execute(self, decision: Decision, observation: dict | None = None) -> ActionRun:
        """Start executing ``decision``; ``observation`` is the one it was taken on."""
        if observation is not None:
            self._observe(observation)
        if decision.action not in self.ACTIONS:
            raise ValueError(
                f"decision.action must be one of {list(self.ACTIONS)}, got {decision.action!r}"
            )
        self._check(decision)
        index = self._counts[decision.action]
        self._counts[decision.action] += 1
        self._sync()
        return self._start(decision, index, getattr(self, f"_{decision.action}"))

    def hold(self) -> ActionRun:
        return self.execute(self.HOLD)

    def clear_view(self) -> ActionRun:
        """A hold that first takes the arms out of the camera's view (up, then to start),
        the grippers as they are: what an arm hides, perception cannot report."""
        self._sync()
        return self._start(self.HOLD, 0, self._clear_view)

    @property
    def trajectories(self) -> list[dict]:
        return [t.to_json() for t in self._trajectories]

    def _start(
        self, decision: Decision, index: int, body: Callable[[ActionRun], ActionGenerator]
    ) -> ActionRun:
        return self.run_type(self.scene, decision, index, body, self.on_step, self.times)

    def _observe(self, observation: dict) -> None:
        self.observation = observation

    def _check(self, decision: Decision) -> None:
        """Refuse a decision this executor cannot carry out (ValueError naming why)."""

    def _sync(self) -> None:
        raise NotImplementedError

    def _end(self, run: ActionRun) -> ActionGenerator:
        return self._hold(run)

    # -- geometry from the observation ---------------------------------------------------

    def _observed_ring(self, color: str | None) -> dict | None:
        for ring in (self.observation or {}).get("rings", []):
            if ring["color"] == color:
                return ring
        return None

    def _pegs(self) -> list[dict]:
        return list((self.observation or {}).get("pegs", []))

    def _peg(self, name: str | None) -> dict | None:
        return next((p for p in self._pegs() if p.get(self.PEG_KEY) == name), None)

    def _peg_top(self, name: str | None, release: np.ndarray) -> float:
        """Height of peg ``name``'s top; 2 cm below the ``release`` point (3,) of a ring's
        centre when the observation has no such peg."""
        peg = self._peg(name)
        if peg is None:
            return release[2] - 0.02
        return float(peg["position"][2]) + float(peg.get("height") or scene_module.PEG_HEIGHT)

    def _obstacles(self, inflation: float, exclude: str | None = None) -> list:
        """The observed pegs (but ``exclude``) as superquadrics inflated by ``inflation``; a
        peg of unknown height is taken as tall as a peg-and-ring peg (``PEG_HEIGHT``)."""
        from motion.obstacles import peg_obstacle

        return [
            peg_obstacle(
                peg["position"],
                radius=scene_module.PEG_RADIUS,
                height=peg.get("height") or scene_module.PEG_HEIGHT,
                inflation=inflation,
            )
            for peg in self._pegs()
            if peg.get(self.PEG_KEY) != exclude
        ]

    def _gesture(
        self,
        motion: GraspFrameMotion,
        run: ActionRun,
        gesture: str,
        phase: str,
        pose_of: Callable[[], tuple[np.ndarray, object]],
        trajectory: Trajectory,
        exclude: str | None = None,
        inflation: float = 0.08,
    ) -> ActionGenerator:
        """``motion`` follows ``gesture``'s DMP (:meth:`GraspFrameMotion.dmp`) around the
        observed pegs but ``exclude``, inflated by the decision's obstacle radius or else by
        ``inflation`` (metres; the default is a carry's)."""
        obstacles = self._obstacles(run_inflation(run, inflation), exclude)
        return motion.dmp(run, self.gestures[gesture], phase, pose_of, obstacles, trajectory)

    def _approach(
        self,
        run: ActionRun,
        motion: GraspFrameMotion,
        pose_of: Callable[[], tuple[np.ndarray, object]],
        trajectory: Trajectory,
    ) -> ActionGenerator:
        """The ``move_and_grasp`` DMP to ``pose_of()`` (a :meth:`GraspGoal.pregrasp` point),
        the one part of an action that takes a new target (:meth:`ActionRun.retarget`)."""
        run.accepts_target = True
        yield from self._gesture(
            motion, run, "move_and_grasp", "approach", pose_of, trajectory, inflation=0.03
        )
        run.accepts_target = False

    def _close_on(
        self,
        run: ActionRun,
        motion: GraspFrameMotion,
        hand: object,
        grasp: np.ndarray,
        orientation: object,
        trajectory: Trajectory,
    ) -> Generator[None, None, bool]:
        """Descend straight to the ``grasp`` position (3,) and close ``hand``, committed
        (``atomic``: no rule covers a half-closed hand); whether it holds something."""
        yield from motion.line(run, "descend", grasp, orientation, trajectory)
        run.phase, run.atomic = "close", True
        hand.close_gripper()
        yield from motion.wait(0.6, trajectory)
        return holds_something(hand)

    def _begin(self, gesture: str, ring: str | None, **fields: object) -> Trajectory:
        """Start recording ``gesture`` on ``ring``; ``fields`` are the trajectory type's own."""
        pegs = [
            {"color": p["color"], "position": list(p["position"]), "height": p.get("height")}
            for p in self._pegs()
        ]
        trajectory = self.trajectory_type(
            gesture=gesture, ring=ring, start_time=self.scene.time, pegs=pegs, **fields
        )
        self._trajectories.append(trajectory)
        return trajectory


class Executor(DecisionExecutor):
    """Executes decisions on a :class:`~sim.scene.PegRingScene`.

    Parameters
    ----------
    scene : PegRingScene
    kinematics : PandaKinematics or None
        Built from the same URDF as the scene (default: a new one).
    gestures : dict or None
        ``{"move_and_grasp": DMP, "carry_and_leave": DMP}`` (default: fitted on
        the shipped demonstrations).
    on_step : callable or None
        Called with the running action after every physics step (fault injection
        at an exact moment).
    times : StageTimes or None
        Where the physics and IK time is added up (default: a new one, ``times``).

    Attributes
    ----------
    trajectories : list of dict
        Every executed gesture, finished or not (:meth:`Trajectory.to_json`).
    """

    ACTIONS = ("move_to_start", "move_and_grasp", "carry_and_leave", "drop", "end", "hold")
    HOLD = Decision(action="hold")

    def __init__(
        self,
        scene: object,
        kinematics: object = None,
        gestures: dict | None = None,
        on_step: Callable[[ActionRun], None] | None = None,
        times: StageTimes | None = None,
    ):
        super().__init__(scene, gestures, on_step, times or StageTimes())
        if kinematics is None:
            from motion.kinematics import PandaKinematics

            kinematics = PandaKinematics()
        self.kinematics = kinematics
        self.motion = PandaMotion(scene, kinematics, self.times)
        self._grasp_offset = np.zeros(2)  # ring centre minus grasp point (xy) of the held ring

    def _sync(self) -> None:
        self.motion.sync()

    # -- geometry from the observation ---------------------------------------------------

    def _grasp_pose(self, run: ActionRun, yaw_reference: float) -> tuple[np.ndarray, float]:
        """Grasp-frame position (3,) and wrist yaw for the ring at the run's target.

        The fingers must close across the tube, i.e. along the radial direction
        from the ring's centre to the grasp point. When the hand would come down on
        a peg there (a ring lying against a peg), the nearest rim point where it
        does not is grasped instead (:func:`clear_rim_direction`).
        """
        target = np.asarray(run.target, dtype=float)
        ring = self._observed_ring(run.ring)
        centre = np.asarray(ring["position"], dtype=float) if ring else target
        radial = target[:2] - centre[:2]
        if np.linalg.norm(radial) < 1e-3:  # no usable centre: keep the current wrist
            yaw = yaw_reference
        else:
            pegs_xy = np.array([p["position"][:2] for p in self._pegs()]).reshape(-1, 2)
            radial = clear_rim_direction(centre[:2], radial, pegs_xy)
            yaw = nearest_equivalent_yaw(math.atan2(radial[1], radial[0]), yaw_reference)
            self._grasp_offset = -radial * scene_module.RING_RADIUS
            target = np.array([*(centre[:2] + radial * scene_module.RING_RADIUS), target[2]])
        z = max(target[2] + GRASP_OVER_TUBE, scene_module.RIM_GRASP_HEIGHT)
        return np.array([target[0], target[1], z]), yaw

    # -- actions -------------------------------------------------------------------------

    def _move_to_start(self, run: ActionRun) -> ActionGenerator:
        open_hand(self.scene)
        yield from self._joints_to_start(run)
        return "done"

    def _clear_view(self, run: ActionRun) -> ActionGenerator:
        position, yaw = self.motion.pose()
        lifted = position + np.array([0.0, 0.0, CLEAR_VIEW_LIFT])
        yield from self.motion.line(run, "lift", lifted, yaw, None)
        yield from self._joints_to_start(run)
        return "done"

    def _joints_to_start(self, run: ActionRun) -> ActionGenerator:
        run.phase = "joint_motion"
        yield from self.motion.to_start(run)

    def _move_and_grasp(self, run: ActionRun) -> ActionGenerator:
        needs_target(run)
        motion = self.motion
        trajectory = self._begin("move_and_grasp", run.ring)
        open_hand(self.scene)
        _, current_yaw = motion.pose()
        goal = GraspGoal(run, lambda: self._grasp_pose(run, current_yaw))
        # the wrist turns to the grasp pose solved last, a moved ring's too
        yield from self._approach(run, motion, lambda: (goal.pregrasp(), goal.pose[1]), trajectory)
        grasp, yaw = goal.pose
        if not (yield from self._close_on(run, motion, self.scene, grasp, yaw, trajectory)):
            logger.info("move_and_grasp(%s): the hand closed on nothing", run.ring)
            trajectory.outcome = "failed"
            self.scene.open_gripper()
            yield from motion.line(
                run, "back_off", grasp + np.array([0, 0, PREGRASP_HEIGHT]), yaw, None
            )
            return "failed"
        trajectory.outcome = "done"
        return "done"

    def _carry_and_leave(self, run: ActionRun) -> ActionGenerator:
        needs_target(run)
        motion = self.motion
        trajectory = self._begin("carry_and_leave", run.ring)
        release = np.asarray(run.target, dtype=float)  # where the ring's centre is released
        start, yaw = motion.pose()
        peg_top = self._peg_top(run.peg, release)
        # The grasp frame sits at the grasp point; the ring's centre is offset from it.
        offset = np.array([*self._grasp_offset, 0.0])
        above = release + np.array([0.0, 0.0, CARRY_CLEARANCE]) - offset
        above[2] += GRASP_OVER_TUBE
        lift = start + np.array([0.0, 0.0, LIFT_HEIGHT])
        yield from motion.line(run, "lift", lift, yaw, trajectory)
        yield from self._gesture(
            motion, run, "carry_and_leave", "carry", lambda: (above, yaw), trajectory, run.peg
        )
        lower = above.copy()
        lower[2] = peg_top - THREAD_DEPTH + GRASP_OVER_TUBE
        # Committed from here: a ring threaded on its peg while still in the hand is
        # both on_peg and tracked, a state no rule (rightly) accepts.
        run.atomic = True
        yield from motion.line(run, "lower", lower, yaw, trajectory)
        run.phase = "release"
        self.scene.open_gripper()
        yield from motion.wait(0.4, trajectory)
        yield from motion.line(
            run, "retreat", lower + np.array([0.0, 0.0, RETREAT_HEIGHT]), yaw, trajectory
        )
        yield from motion.wait(0.3, trajectory)
        trajectory.outcome = "done"
        return "done"

    def _drop(self, run: ActionRun) -> ActionGenerator:
        run.phase = "open"
        self.scene.open_gripper()
        yield from self.motion.wait(0.4)
        return "done"

    def _hold(self, run: ActionRun) -> ActionGenerator:
        run.phase = "hold"
        self.motion.hold()
        yield
        return "done"


def needs_target(run: ActionRun) -> None:
    """Refuse a run whose decision names no target (ValueError naming the action)."""
    if run.target is None:
        raise ValueError(f"a {run.name} decision needs a target")


def run_inflation(run: ActionRun, default: float) -> float:
    """The decision's obstacle radius, or ``default`` when it gave none."""
    return default if run.obstacle_radius is None else float(run.obstacle_radius)
