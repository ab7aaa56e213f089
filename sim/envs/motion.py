"""``surgkb/PegAndRingMotion-v0``: peg-and-ring at the motion level, one control period per step.

As in panda-gym and SurRoL, an action moves the gripper in Cartesian space: ``(dx, dy, dz,
dyaw, gripper)`` in [-1, 1], scaled by :data:`MAX_TRANSLATION` and :data:`MAX_ROTATION`, is a
displacement of the grasp frame (pointing down; yaw turns the fingers' closing direction about
the vertical, which a rim grasp needs, as SurRoL's ``dyaw``) from where it is, reached along a
straight line over the control period (0.1 s: 24 physics steps, IK at every one); ``gripper``
> 0 closes the hand, otherwise it opens. Targets are kept inside :data:`WORKSPACE_LOW` ..
:data:`WORKSPACE_HIGH`.

Observations are ground truth, as panda-gym's: the grasp frame's position, velocity and yaw,
the finger opening and command, and each ring's pose, velocity and ``on_peg``, each peg's
position (``obs_mode="state"``); or the scene camera's RGB image at ``image_size``
(``"rgb"``); or both (``"state+rgb"``).

Reward +1 for every ring that comes to rest around its peg, -1 for one that leaves it; the
episode terminates with ``info["is_success"]`` when every ring is around its peg and none is
in the hand: the success test of ``surgkb run``, from ground truth.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.error import InvalidAction

from knowledge.vocabulary import MAX_COORDINATE
from sim import scene as scene_module
from sim.envs.base import SceneEnv, rings_on_peg, shared_kinematics
from sim.executor import command_cartesian, quaternion_to_matrix, yaw_of

MAX_TRANSLATION = 0.1
"""Metres per control period at action 1 (1 m/s): the DMPs' fastest stretches ask for about
7 cm per period (measured on the expert's actions), which then fit without clipping."""

MAX_ROTATION = 0.5
"""Radians of wrist yaw per control period at action 1 (5 rad/s; the expert turns at most
about 1.5 rad/s)."""

WORKSPACE_LOW = np.array([0.25, -0.35, 0.005])
WORKSPACE_HIGH = np.array([0.72, 0.35, 0.35])
"""Box of grasp-frame targets (metres): the rings' and pegs' area (x 0.35..0.65, y
-0.25..0.25) and 7-10 cm around it, from 5 mm above the board (the finger tips touch it) up
to 35 cm. Pointing down, the Panda reaches x = 0.72 at y = +-0.32 only low over the board
(measured with ``PandaKinematics.ik``): a box twice as large had IK chase unreachable targets
for most of a random policy's steps."""

IK_ITERATIONS = 10
"""IK iterations per physics step: seeded at the last step's joints, a target a few mm away
converges in one to three; an unreachable one gets this much effort per step, not 200."""

OBS_MODES = ("state", "rgb", "state+rgb")
MAX_SPEED = 10.0
"""Bound of the observed velocities (m/s), far above anything the arm or a falling ring
reaches in this scene; faster readings (a physics blow-up) are clipped to it."""
MAX_GRIPPER_WIDTH = 2 * scene_module.FINGER_OPEN + 0.02
"""Upper bound of the observed finger opening (metres): the commanded 6 cm and some slack."""


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class PegAndRingMotionEnv(SceneEnv):
    """Peg-and-ring at the motion level (see the module docstring).

    Parameters
    ----------
    obs_mode : str
        ``"state"``, ``"rgb"`` or ``"state+rgb"``.
    image_size : (int, int)
        ``(height, width)`` of the ``rgb`` observation, rendered with the scene camera's
        40 degree vertical field of view.
    control_period : float
        Simulated seconds per step.
    render_mode : str or None
        ``"rgb_array"``: ``render()`` returns the scene camera's RGB frame (``scene.SCENE_CAMERA``).
    """

    def __init__(
        self,
        obs_mode: str = "state",
        image_size: tuple[int, int] = (120, 160),
        control_period: float = 0.1,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(render_mode)
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {list(OBS_MODES)}, got {obs_mode!r}")
        height, width = (int(v) for v in image_size)
        if height < 1 or width < 1:
            raise ValueError(f"image_size must be two positive ints, got {image_size!r}")
        if not control_period > 0:
            raise ValueError(f"control_period must be positive, got {control_period!r}")
        self.obs_mode = obs_mode
        self.image_size = (height, width)
        self.pixel_camera = dataclasses.replace(
            scene_module.SCENE_CAMERA, width=width, height=height
        )
        self.control_period = float(control_period)
        self.steps_per_period = max(1, round(control_period / scene_module.DT))
        self.action_space = spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)
        self.observation_space = self._observation_space()
        self.kinematics = shared_kinematics()

    def _observation_space(self) -> spaces.Dict:
        n = len(self.colors)
        entries: dict[str, spaces.Space] = {}
        if "state" in self.obs_mode:

            def box(shape: tuple, low: float = -MAX_COORDINATE, high: float = MAX_COORDINATE):
                return spaces.Box(low, high, shape=shape, dtype=np.float32)

            entries.update(
                ee_position=box((3,)),
                ee_velocity=box((3,), -MAX_SPEED, MAX_SPEED),
                ee_yaw=box((1,), -math.pi, math.pi),
                gripper_width=box((1,), 0.0, MAX_GRIPPER_WIDTH),
                gripper_closed=spaces.Discrete(2),
                ring_position=box((n, 3)),
                ring_orientation=box((n, 4), -1.0, 1.0),
                ring_velocity=box((n, 3), -MAX_SPEED, MAX_SPEED),
                ring_on_peg=spaces.MultiBinary(n),
                peg_position=box((n, 3)),
            )
        if "rgb" in self.obs_mode:
            entries["rgb"] = spaces.Box(0, 255, shape=(*self.image_size, 3), dtype=np.uint8)
        return spaces.Dict(entries)

    # -- episode -------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        scene = self._reset_scene(seed)
        self._q = np.asarray(scene.arm_positions(), dtype=float)
        self._command = self.ee()  # the grasp frame's last commanded pose: (position, yaw)
        self._previous_position = self._command[0]
        self._placed = rings_on_peg(scene.ground_truth())
        return self._observation(), self._info()

    def step(self, action: Any):
        if self.scene is None:
            raise RuntimeError("call reset() before step()")
        try:
            array = np.asarray(action, dtype=np.float32)
        except (TypeError, ValueError):
            array = None
        if array is None or not self.action_space.contains(array):
            raise InvalidAction(
                f"action must be 5 numbers in [-1, 1] (dx, dy, dz, dyaw, gripper), got {action!r}"
            )
        scene = self.scene
        if array[4] > 0 and scene.gripper_state() != "closed":
            scene.close_gripper()
        elif array[4] <= 0 and scene.gripper_state() != "open":
            scene.open_gripper()
        position, yaw = self.ee()
        self._previous_position = position
        goal = np.clip(position + array[:3] * MAX_TRANSLATION, WORKSPACE_LOW, WORKSPACE_HIGH)
        goal_yaw = yaw + float(array[3]) * MAX_ROTATION
        start, start_yaw = self._command
        turn = wrap_angle(goal_yaw - start_yaw)
        for k in range(1, self.steps_per_period + 1):
            s = k / self.steps_per_period
            self._q = command_cartesian(
                scene,
                self.kinematics,
                self._q,
                start + s * (goal - start),
                start_yaw + s * turn,
                max_iterations=IK_ITERATIONS,
            )
            scene.step()
        self._command = (goal, start_yaw + turn)
        truth = scene.ground_truth()
        placed = rings_on_peg(truth)
        reward = float(placed - self._placed)
        self._placed = placed
        success = placed == len(self.colors) and not any(r["in_gripper"] for r in truth["rings"])
        info = self._info()
        info["is_success"] = success
        return self._observation(truth), reward, success, False, info

    # -- observation ---------------------------------------------------------------------

    def ee(self) -> tuple[np.ndarray, float]:
        """The grasp frame's measured position (3,) and finger-axis yaw."""
        position, quaternion = self.scene.ee_pose()
        return np.asarray(position, dtype=float), yaw_of(quaternion_to_matrix(quaternion))

    def _observation(self, truth: dict | None = None) -> dict:
        observation: dict[str, Any] = {}
        if "state" in self.obs_mode:
            truth = truth or self.scene.ground_truth()
            position, yaw = self.ee()
            rings = truth["rings"]
            client = self.scene.client
            state = {
                "ee_position": position,
                "ee_velocity": (position - self._previous_position) / self.control_period,
                "ee_yaw": [wrap_angle(yaw)],
                "gripper_width": [self.scene.gripper_width()],
                "ring_position": [r["position"] for r in rings],
                "ring_orientation": [r["orientation"] for r in rings],
                "ring_velocity": [
                    client.getBaseVelocity(self.scene.rings[r["color"]])[0] for r in rings
                ],
                "peg_position": [p["position"] for p in truth["pegs"]],
            }
            for key, value in state.items():
                space = self.observation_space[key]
                observation[key] = np.clip(value, space.low, space.high).astype(space.dtype)
            observation["gripper_closed"] = int(self.scene.gripper_state() == "closed")
            observation["ring_on_peg"] = np.array([r["on_peg"] for r in rings], dtype=np.int8)
        if "rgb" in self.obs_mode:
            observation["rgb"] = self.scene.render(self.pixel_camera).rgb
        return observation

    def _info(self) -> dict:
        return {
            "sim_time": round(self.scene.time, 6),
            "rings_on_peg": self._placed,
            "layout_seed": self.layout_seed,
        }
