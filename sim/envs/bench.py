"""``surgkb bench learning``: steps per second of both environments and the recording rate.

Seeds from :data:`FIRST_SEED` on, which no test or tuning of the environments used. Every
row gives wall and process-CPU time per step: on a shared machine the wall clock counts the
time other processes held the cores, the CPU time does not.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable

import gymnasium as gym

from sim.envs import MOTION_ENV_ID, TASK_ENV_ID
from sim.scene import SCENE_CAMERA

FIRST_SEED = 1000


def _timed(run: Callable[[], tuple[int, float, int, int]]) -> dict:
    """``run() -> (steps, simulated seconds, episodes, successes)``, timed."""
    wall, cpu = time.perf_counter(), time.process_time()
    steps, sim_s, episodes, successes = run()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return {
        "episodes": episodes,
        "success": successes,
        "steps": steps,
        "sim_s": round(sim_s, 1),
        "steps_per_s": steps / wall,
        "wall_ms_per_step": 1000.0 * wall / steps,
        "cpu_ms_per_step": 1000.0 * cpu / steps,
        "sim_per_wall": sim_s / wall,
    }


def _task_level(seeds: list[int], policy: str) -> tuple[int, float, int, int]:
    env = gym.make(TASK_ENV_ID)
    env.action_space.seed(0)
    steps = successes = 0
    sim_s = 0.0
    try:
        for seed in seeds:
            _, info = env.reset(seed=seed)
            done = False
            while not done:
                action = info["expert_action"] if policy == "expert" else env.action_space.sample()
                _, _, terminated, truncated, info = env.step(action)
                steps += 1
                done = terminated or truncated
            successes += bool(info.get("is_success"))
            sim_s += info["sim_time"]
    finally:
        env.close()
    return steps, sim_s, len(seeds), successes


def _motion_random(seeds: list[int], steps_per_episode: int, obs_mode: str):
    env = gym.make(MOTION_ENV_ID, obs_mode=obs_mode, max_episode_steps=steps_per_episode)
    env.action_space.seed(0)
    steps = 0
    sim_s = 0.0
    try:
        for seed in seeds:
            env.reset(seed=seed)
            done = False
            while not done:
                _, _, terminated, truncated, info = env.step(env.action_space.sample())
                steps += 1
                done = terminated or truncated
            sim_s += info["sim_time"]
    finally:
        env.close()
    return steps, sim_s, len(seeds), 0


def _recording(plan: list[tuple[int, str]]):
    from sim.envs.dataset import record

    with tempfile.TemporaryDirectory() as out:
        recording = record(out, plan, level="motion")
    return recording.steps, recording.sim_time, recording.episodes, recording.successes


def run(quick: bool) -> dict:
    """The rows (``quick``: one episode per row, shorter random ones)."""
    n = 1 if quick else 3
    seeds = list(range(FIRST_SEED, FIRST_SEED + n))
    random_steps = 50 if quick else 200
    cases = [
        ("PegAndRing-v0", "expert", lambda: _task_level(seeds, "expert")),
        ("PegAndRing-v0", "random (mostly refused)", lambda: _task_level(seeds[:1], "random")),
        (
            "PegAndRingMotion-v0 state",
            "random",
            lambda: _motion_random(seeds, random_steps, "state"),
        ),
        (
            "PegAndRingMotion-v0 state+rgb 120x160",
            "random",
            lambda: _motion_random(seeds, random_steps, "state+rgb"),
        ),
        (
            "surgkb dataset (motion, DataCollector)",
            "expert",
            lambda: _recording(
                [(seed, inject) for seed in seeds for inject in ("none", "drop", "move")][: 3 * n]
            ),
        ),
    ]
    camera = f"{SCENE_CAMERA.width}x{SCENE_CAMERA.height}"
    rows = [{"environment": name, "policy": policy, **_timed(case)} for name, policy, case in cases]
    return {
        "title": "Learning: environment steps per second and recording rate",
        "rows": rows,
        "notes": [
            f"Seeds {seeds[0]}..{seeds[-1]} (not used by any test). A task-level step is one "
            "decision executed to its end: a camera frame and perception every 0.1 s of it; a "
            "refused choice executes nothing. A motion-level step is 0.1 s (24 physics steps, "
            f"IK at each); the expert's steps also render and perceive the {camera} camera.",
            "The random policies sample the action space (seeded): at the task level until the "
            "step limit (200) or the end, at the motion level for the episode's step count.",
        ],
    }
