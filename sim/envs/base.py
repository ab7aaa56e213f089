"""What both peg-and-ring environments share: the seeded scene, its lifecycle, ground truth.

``reset(seed=s)`` builds the layout of ``surgkb scene --seed s`` (and of ``surgkb run --seed
s``), so an environment's episode and a service-driven one start alike; ``reset()`` without a
seed draws the layout's seed from the environment's ``np_random``. A scene whose pybullet
client is gone (disconnected, its physics server crashed) is replaced by a fresh one at the
next ``reset``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import logging
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import pybullet

from sim import scene as scene_module
from sim.scene import PegRingScene

logger = logging.getLogger(__name__)

MAX_LAYOUT_SEED = 2**31 - 1
"""Layout seeds drawn by ``reset()`` without a seed lie in [0, MAX_LAYOUT_SEED)."""

FAULT_STREAM = 7
"""The fault's generator is ``default_rng([layout_seed, FAULT_STREAM])``, as in ``sim.episode``."""


@functools.cache
def shared_kinematics() -> Any:
    """One pinocchio model of the Panda per process (loading the URDF takes a while)."""
    from motion.kinematics import PandaKinematics

    return PandaKinematics()


@functools.cache
def shared_gestures() -> dict:
    """The two gestures' DMPs, fitted once per process."""
    from sim.executor import load_gestures

    return load_gestures()


def client_alive(scene: PegRingScene | None) -> bool:
    """Whether ``scene`` still has a connected pybullet client."""
    if scene is None or scene.client is None:
        return False
    try:
        return bool(scene.client.isConnected())
    except pybullet.error:
        return False


def rings_on_peg(truth: dict) -> int:
    """How many rings of a ``ground_truth()`` rest around the peg of their color."""
    return sum(bool(ring["on_peg"]) for ring in truth["rings"])


class SceneEnv(gym.Env):
    """A ``gym.Env`` around one :class:`~sim.scene.PegRingScene`, rebuilt when its client died.

    Subclasses call :meth:`_reset_scene` from ``reset`` and read ``self.scene``.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.scene: PegRingScene | None = None
        self.layout_seed: int | None = None
        self.colors = scene_module.COLORS

    def _reset_scene(self, seed: int | None) -> PegRingScene:
        """The scene of this episode's layout; ``super().reset(seed=seed)`` comes first."""
        self.layout_seed = (
            int(seed) if seed is not None else int(self.np_random.integers(0, MAX_LAYOUT_SEED))
        )
        if client_alive(self.scene):
            try:
                self.scene.reset(self.layout_seed)
                return self.scene
            except pybullet.error as exc:
                logger.warning("pybullet client failed on reset (%s): starting a fresh one", exc)
        elif self.scene is not None:
            logger.warning("pybullet client is gone: starting a fresh one")
        self._close_scene()
        self.scene = PegRingScene(self.layout_seed)
        return self.scene

    def fault_rng(self) -> np.random.Generator:
        """The generator of this episode's fault (the same stream as ``surgkb run``'s)."""
        return np.random.default_rng([self.layout_seed, FAULT_STREAM])

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the scene camera's RGB frame, (height, width, 3) uint8 (``scene.camera``)."""
        if self.render_mode != "rgb_array" or self.scene is None:
            return None
        return self.scene.render().rgb

    def _close_scene(self) -> None:
        if self.scene is not None:
            with contextlib.suppress(pybullet.error):  # already disconnected
                self.scene.close()
            self.scene = None

    def close(self) -> None:
        self._close_scene()
        super().close()


def episode_result(
    config: Any, log: Any, scene: PegRingScene, fault: dict | None, corrections: list, wall: float
) -> Any:
    """An environment episode as :class:`sim.episode.EpisodeResult`, its outcome from the
    scene's ground truth now (every ring around the peg of its color)."""
    from sim.episode import EpisodeResult, ring_outcomes

    truth = scene.ground_truth()
    rings = ring_outcomes(truth)
    return EpisodeResult(
        config=config,
        session_id="in-process",
        log=log,
        success=all(r["on_its_peg"] for r in rings),
        rings=rings,
        pegs=[{k: p[k] for k in ("color", "position", "height")} for p in truth["pegs"]],
        sim_time=scene.time,
        wall_time=wall,
        fault=fault,
        corrections=corrections,
    )


@dataclasses.dataclass
class EpisodeRecord:
    """One environment episode as ``surgkb run`` reports one, and how the environment ended.

    Attributes
    ----------
    result : EpisodeResult
        The decisions (``result.log.records``), fault, outcome and ground truth.
    steps : int
        Environment steps taken.
    terminated, truncated : bool
        The environment's last flags.
    step_period : float or None
        Simulated seconds per environment step, when constant (the motion level): each
        decision's ``step`` is then the step it was taken at.
    """

    result: Any
    steps: int
    terminated: bool
    truncated: bool
    step_period: float | None = None

    def metadata(self) -> dict:
        """The episode's ``result.json`` without its wall-clock fields, and the above."""
        from sim.evaluate import deterministic_part

        summary = deterministic_part(self.result.summary())
        if self.step_period is not None:
            for item in (*summary["actions"], *summary["timeline"]):
                item["step"] = round(item["time"] / self.step_period)
        summary.update(steps=self.steps, terminated=self.terminated, truncated=self.truncated)
        return summary
