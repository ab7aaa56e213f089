"""Slow: the environments' experts against the service-driven episode, and behaviour cloning.

The task-level environment, followed by its ``info["expert_action"]``, must reproduce the
episode ``surgkb run`` drives over HTTP for the same seed and fault, decision for decision and
at the same simulated times; the motion-level expert must take the same decisions.
"""

from __future__ import annotations

import gymnasium as gym
import pytest

import sim.envs
from sim.envs.dataset import DATASET_IDS, datasets_root, record
from sim.envs.expert import MotionExpert
from sim.envs.imitation import evaluate, fit_policy
from sim.episode import EpisodeConfig, run_episode
from surgkb.launcher import ServiceProcess

pytestmark = pytest.mark.slow

# As tests/sim/test_episode_faults.py: a frame every 0.2 s halves the renders.
PERIOD = 0.2
SEED, INJECT = 2, "drop"


def _starts(records) -> list[tuple]:
    return [
        (r.time, r.decision["action"], r.decision["ring"], r.decision["rule"])
        for r in records
        if r.event in ("start", "retarget")
    ]


@pytest.fixture(scope="module")
def http_episode():
    with ServiceProcess(backends=("asp",)) as service:
        config = EpisodeConfig(backend="asp", seed=SEED, inject=INJECT, control_period=PERIOD)
        return run_episode(config, service.url, keep_trajectories=False)


def test_the_task_level_expert_reproduces_the_service_driven_episode(http_episode):
    env = gym.make(sim.envs.TASK_ENV_ID, control_period=PERIOD)
    try:
        _, info = env.reset(seed=SEED, options={"inject": INJECT})
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(info["expert_action"])
            done = terminated or truncated
        assert terminated and info["is_success"]
        record = env.unwrapped.episode_record()
    finally:
        env.close()
    assert http_episode.success and http_episode.recoveries == 1
    assert _starts(record.result.log.records) == _starts(http_episode.log.records)
    assert record.result.fault == http_episode.fault
    assert record.result.recoveries == 1


def test_the_motion_level_expert_takes_the_same_decisions(http_episode):
    env = gym.make(sim.envs.MOTION_ENV_ID, control_period=PERIOD)
    expert = MotionExpert(env)
    try:
        episode = expert.run_episode(SEED, INJECT)
    finally:
        expert.close()
        env.close()
    assert episode.terminated and episode.result.success
    decisions = [step[1:] for step in _starts(episode.result.log.records)]
    # The environment's success test ends its episode as the last ring is released, before
    # the reasoner's `end` (R4, once the retreat is done).
    assert episode.result.log.outcome == "terminated"
    assert decisions == [step[1:] for step in _starts(http_episode.log.records)][:-1]
    assert episode.result.fault["kind"] == "drop" and episode.result.recoveries == 1


def test_behaviour_cloning_of_the_task_level_expert_on_a_held_out_seed(tmp_path):
    train = [(50, "none"), (51, "drop")]
    recording = record(tmp_path, train, level="task", env_kwargs={"control_period": PERIOD})
    assert recording.episodes == 2 and recording.successes == 2
    with datasets_root(tmp_path):
        import minari

        classifier = fit_policy(minari.load_dataset(DATASET_IDS["task"]))
    # A held-out drop episode: the path of a fault-free one, plus the drop and the re-grasp.
    (result,) = evaluate(classifier, [61], "drop", control_period=PERIOD)
    assert result["success"] and result["agreement"] >= 0.5, result
