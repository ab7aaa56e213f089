"""The expert of ``surgkb/PegAndRingMotion-v0``: the reasoner and the DMPs, through its actions.

:class:`MotionExpert` runs the project's own closed loop, the :class:`~sim.worker.Worker`
unchanged, against an in-process reasoner (:class:`~sim.envs.reasoner.InProcessClient`): every
control period it renders the scene camera, perceives, decides, and keeps, re-targets or
replaces the running action, whose motion comes from the :class:`~sim.executor.Executor`'s
DMPs and IK. The executor does not move the robot itself: it commands a
:class:`PlanningScene`, which keeps the period's last joint command, and the expert turns that
into the environment's action (the Cartesian displacement to the commanded grasp-frame pose,
the commanded gripper state) and steps the environment with it. Whatever wraps the
environment (Minari's ``DataCollector``) sees an ordinary policy acting.

Faults are the expert's, as in ``surgkb run``: the same :class:`~sim.episode.FaultInjector`
at the same seeded moment of the same action drops the carried ring or moves the approached
one in the environment's scene.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from sim import scene as scene_module
from sim.envs.base import EpisodeRecord, episode_result, shared_gestures, shared_kinematics
from sim.envs.motion import MAX_ROTATION, MAX_TRANSLATION, wrap_angle
from sim.envs.reasoner import InProcessClient
from sim.episode import SETTLE_AFTER_END, EpisodeConfig, FaultInjector, SimPlant
from sim.executor import yaw_of
from sim.worker import Worker

logger = logging.getLogger(__name__)


class PlanningScene:
    """A scene stand-in through which the executor plans one control period ahead.

    Reads (poses, joint positions, finger opening, contacts, ground truth) are the real
    scene's, as they were at the start of the period; ``step`` only counts planned steps;
    joint targets and gripper commands are kept (the last of each) for the expert to send as
    the period's action. The executor's closed-loop waits (settling at a goal, the hand's
    opening after a grasp) thus see the real robot, one period late at most.
    """

    def __init__(self, scene: Any) -> None:
        self._scene = scene
        self._planned_steps = 0
        self.commanded_q: np.ndarray | None = None
        self.gripper_command: str | None = None

    def begin_period(self) -> None:
        self._planned_steps = 0

    @property
    def time(self) -> float:
        return self._scene.time + self._planned_steps * scene_module.DT

    def step(self, n: int = 1) -> None:
        self._planned_steps += n

    def set_arm_targets(self, q: Any, qd: Any = None) -> None:
        self.commanded_q = np.asarray(q, dtype=float)

    def open_gripper(self) -> None:
        self.gripper_command = "open"

    def close_gripper(self) -> None:
        self.gripper_command = "closed"

    def gripper_state(self) -> str:
        return self.gripper_command or self._scene.gripper_state()

    def arm_positions(self) -> np.ndarray:
        return self._scene.arm_positions()

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self._scene.ee_pose()

    def gripper_width(self) -> float:
        return self._scene.gripper_width()


class _EnvPlant(SimPlant):
    """The worker's plant while an environment executes the motion: its time runs out when
    the environment's episode is over (terminated or truncated), which ends the worker's loop."""

    over = False

    @property
    def time(self) -> float:
        return np.inf if self.over else self.scene.time


class MotionExpert:
    """Drives a (possibly wrapped) ``PegAndRingMotion-v0`` with the reasoner and the DMPs.

    Parameters
    ----------
    env : gymnasium.Env
        A ``PegAndRingMotionEnv``, or a wrapper of one (e.g. ``minari.DataCollector``):
        the expert calls its ``reset`` and ``step``.
    backend : str
        ``"asp"`` or ``"owl"``.
    max_time, hold_timeout : float
        As in ``surgkb run``: the worker's simulated time budget and longest stand-still.
    """

    def __init__(
        self, env: gym.Env, backend: str = "asp", max_time: float = 90.0, hold_timeout: float = 3.0
    ) -> None:
        from knowledge.backends import create_backend

        self.env = env
        self.backend = create_backend(backend)
        self.max_time = float(max_time)
        self.hold_timeout = float(hold_timeout)

    def run_episode(
        self, seed: int, inject: str = "none", on_step: Callable[[int], None] | None = None
    ) -> EpisodeRecord:
        """Reset the environment with ``seed`` and drive it until the worker stops or the
        environment's episode is over; after ``end``, hold still up to ``SETTLE_AFTER_END``
        for the environment's success test. ``on_step(n)`` follows every step (progress)."""
        from perception.pipeline import Perceiver
        from sim.executor import Executor

        started = time.perf_counter()
        self.env.reset(seed=seed)
        motion_env = self.env.unwrapped
        scene = motion_env.scene
        config = EpisodeConfig(
            backend=self.backend.name,
            seed=seed,
            inject=inject,
            control_period=motion_env.control_period,
            max_time=self.max_time,
            hold_timeout=self.hold_timeout,
        )
        planning = PlanningScene(scene)
        injector = FaultInjector(inject, scene, motion_env.fault_rng(), len(motion_env.colors))
        executor = Executor(planning, shared_kinematics(), shared_gestures(), on_step=injector)
        plant = _EnvPlant(scene, Perceiver(), executor)
        client = InProcessClient(self.backend)
        episode = {"steps": 0, "terminated": False, "truncated": False}

        def act(_run: Any) -> None:
            action = self.action(motion_env, planning)
            _, _, terminated, truncated, _ = self.env.step(action)
            planning.begin_period()
            episode["steps"] += 1
            if on_step is not None:
                on_step(episode["steps"])
            episode["terminated"] |= terminated
            episode["truncated"] |= truncated
            plant.over = terminated or truncated

        worker = Worker(
            plant, client, config.worker_config(), physics_dt=scene_module.DT, on_tick=act
        )
        log = worker.run(client.create_session(self.backend.name))
        if plant.over:
            # The environment's success test (or its step limit) ended the episode first.
            log.outcome = "terminated" if episode["terminated"] else "truncated"
        settle = round(SETTLE_AFTER_END / motion_env.control_period)
        while log.outcome == "end" and not plant.over and settle > 0:
            act(None)  # the last command, held
            settle -= 1
        wall = time.perf_counter() - started
        return EpisodeRecord(
            episode_result(config, log, scene, injector.injected, plant.corrections, wall),
            episode["steps"],
            episode["terminated"],
            episode["truncated"],
            step_period=motion_env.control_period,
        )

    @staticmethod
    def action(motion_env: Any, planning: PlanningScene) -> np.ndarray:
        """The environment action that takes the grasp frame to the period's last commanded
        pose and the hand to its commanded state, shape (5,), float32."""
        position, yaw = motion_env.ee()
        target, target_yaw = position, yaw
        if planning.commanded_q is not None:
            pose = motion_env.kinematics.fk(planning.commanded_q)
            target, target_yaw = pose[:3, 3], yaw_of(pose[:3, :3])
        closed = planning.gripper_state() == "closed"
        action = np.array(
            [
                *((target - position) / MAX_TRANSLATION),
                wrap_angle(target_yaw - yaw) / MAX_ROTATION,
                1.0 if closed else -1.0,
            ]
        )
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def close(self) -> None:
        self.backend.close()
