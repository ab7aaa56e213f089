"""Gymnasium environments of peg-and-ring, registered when this package is imported.

- ``surgkb/PegAndRing-v0`` (:class:`sim.envs.task.PegAndRingEnv`): the task level, one
  decision of the task per step, refused by the task's checker when its preconditions fail,
  the reasoner's choice in ``info["expert_action"]``.
- ``surgkb/PegAndRingMotion-v0`` (:class:`sim.envs.motion.PegAndRingMotionEnv`): the motion
  level, a Cartesian step of the gripper and a gripper command per control period.

The modules import pybullet, pinocchio and the perception pipeline only when an environment
is made.
"""

from gymnasium.envs.registration import register, registry

TASK_ENV_ID = "surgkb/PegAndRing-v0"
MOTION_ENV_ID = "surgkb/PegAndRingMotion-v0"

TASK_MAX_EPISODE_STEPS = 200
"""Decisions per task-level episode: a 3-ring episode takes 7 to 10, and refused choices
take no simulated time, so this is what ends an episode of a policy that keeps choosing
wrong."""

MOTION_MAX_EPISODE_STEPS = 900
"""Control periods of 0.1 s per motion-level episode: the 90 s budget of ``surgkb run``."""

if TASK_ENV_ID not in registry:
    register(
        id=TASK_ENV_ID,
        entry_point="sim.envs.task:PegAndRingEnv",
        max_episode_steps=TASK_MAX_EPISODE_STEPS,
    )
if MOTION_ENV_ID not in registry:
    register(
        id=MOTION_ENV_ID,
        entry_point="sim.envs.motion:PegAndRingMotionEnv",
        max_episode_steps=MOTION_MAX_EPISODE_STEPS,
    )
