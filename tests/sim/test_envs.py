"""The Gymnasium environments: API conformance, determinism, the checker as judge, bad input."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import InvalidAction
from gymnasium.utils.env_checker import check_env

import sim.envs
from knowledge.types import Observation
from sim.envs.reasoner import InProcessClient, ReasonerSession, task_checker
from sim.envs.spaces import ActionTable, encode_observation, observation_space
from sim.worker import ServiceError

# Seeds of these tests; the README's measurements use others.
SEED = 11


def _equal(a, b) -> bool:
    return gym.utils.env_checker.data_equivalence(a, b, exact=True)


@pytest.fixture(scope="module")
def task_env():
    env = gym.make(sim.envs.TASK_ENV_ID, control_period=0.2)
    yield env
    env.close()


@pytest.fixture(scope="module")
def motion_env():
    env = gym.make(sim.envs.MOTION_ENV_ID)
    yield env
    env.close()


def test_both_environments_are_registered_with_step_limits():
    assert gym.spec(sim.envs.TASK_ENV_ID).max_episode_steps == sim.envs.TASK_MAX_EPISODE_STEPS
    assert gym.spec(sim.envs.MOTION_ENV_ID).max_episode_steps == sim.envs.MOTION_MAX_EPISODE_STEPS


@pytest.mark.parametrize("env_id", [sim.envs.TASK_ENV_ID, sim.envs.MOTION_ENV_ID])
def test_check_env_passes_without_warnings(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # gymnasium's checker warns rather than fails
            check_env(env.unwrapped)
    finally:
        env.close()


def test_pixel_observations_pass_check_env():
    env = gym.make(sim.envs.MOTION_ENV_ID, obs_mode="state+rgb", image_size=(48, 64))
    try:
        check_env(env.unwrapped)
        observation, _ = env.reset(seed=SEED)
        assert observation["rgb"].shape == (48, 64, 3)
        assert observation["rgb"].std() > 10  # the board, the arm, the rings: not a blank frame
    finally:
        env.close()


# -- task level --------------------------------------------------------------------------


def test_reset_gives_the_layout_of_the_seed_and_the_expert_action(task_env):
    observation, info = task_env.reset(seed=SEED)
    assert observation in task_env.observation_space
    base = task_env.unwrapped
    assert info["layout_seed"] == SEED and base.scene.seed == SEED
    assert observation["rings"]["mask"].tolist() == [1, 1, 1]
    name, ring = base.actions.choice(info["expert_action"])
    assert name == "move_and_grasp" and ring == info["expert_decision"]["ring"]
    # The expert's choice is the one the checker accepts, with the reasoner's own parameters.
    decision, problems = base.judge(info["expert_action"])
    assert problems == []
    assert decision.rule == info["expert_decision"]["rule"] == "R2"
    assert list(decision.target) == info["expert_decision"]["target"]
    assert list(decision.order) == info["expert_decision"]["order"]


def test_a_refused_choice_costs_the_penalty_and_changes_nothing(task_env):
    observation, info = task_env.reset(seed=SEED)
    base = task_env.unwrapped
    wrong = base.actions.index("carry_and_leave", info["expert_decision"]["ring"])
    time_before = info["sim_time"]
    after, reward, terminated, truncated, info = task_env.step(wrong)
    assert reward == -base.invalid_penalty
    assert not terminated and not truncated
    assert info["sim_time"] == time_before
    assert _equal(after, observation)
    assert any("R3: precondition fails" in reason for reason in info["refused"]), info["refused"]
    for name in ("end", "hold", "move_to_start"):
        _, reward, _, _, info = task_env.step(base.actions.index(name, None))
        assert reward < 0 and info["refused"]
    empty_slot = gym.make(sim.envs.TASK_ENV_ID, max_rings=4, expert=None).unwrapped
    try:
        empty_slot.reset(seed=SEED)
        _, reward, _, _, info = empty_slot.step(empty_slot.actions.choices.index(("drop", 3)))
        assert info["refused"] == ["drop: its ring slot holds no ring of this task"]
    finally:
        empty_slot.close()


def test_the_expert_step_grasps_and_hands_over_the_next_choice(task_env):
    _, info = task_env.reset(seed=SEED)
    ring = info["expert_decision"]["ring"]
    observation, reward, terminated, truncated, info = task_env.step(info["expert_action"])
    assert reward == 0.0 and not terminated and not truncated
    assert observation["robot"]["gripper"] == 1  # closed on the ring
    assert observation["last_action"]["status"] == 1 + ("running", "done", "failed").index("done")
    assert task_env.unwrapped.actions.choice(info["expert_action"]) == ("carry_and_leave", ring)
    assert info["sim_time"] > 1.0
    assert task_env.unwrapped.scene.held_ring() == ring


def test_actions_outside_the_space_raise_invalid_action(task_env, motion_env):
    task_env.reset(seed=SEED)
    for bad in (-1, task_env.action_space.n, 2.5, "move_and_grasp", None):
        with pytest.raises(InvalidAction):
            task_env.step(bad)
    motion_env.reset(seed=SEED)
    for bad in ([0, 0, 0, 0, 1.5], [0, 0, 0, 0], [np.nan, 0, 0, 0, 0], "up"):
        with pytest.raises(InvalidAction):
            motion_env.step(bad)


def test_reset_after_a_crashed_client_starts_a_fresh_one():
    for env_id in (sim.envs.TASK_ENV_ID, sim.envs.MOTION_ENV_ID):
        env = gym.make(env_id)
        try:
            first, _ = env.reset(seed=SEED)
            env.unwrapped.scene.client.disconnect()  # what a dead physics server looks like
            again, _ = env.reset(seed=SEED)
            assert env.unwrapped.scene.client.isConnected()
            assert _equal(first, again)
        finally:
            env.close()


# -- motion level ------------------------------------------------------------------------


def test_motion_steps_move_the_gripper_by_the_commanded_displacement(motion_env):
    from sim.envs.motion import MAX_TRANSLATION

    observation, _ = motion_env.reset(seed=SEED)
    start = observation["ee_position"].copy()
    for _ in range(5):
        observation, *_ = motion_env.step(np.array([0.2, 0.0, -0.2, 0.0, -1.0], np.float32))
    moved = observation["ee_position"] - start
    expected = 5 * 0.2 * MAX_TRANSLATION
    assert moved[0] == pytest.approx(expected, abs=0.01)
    assert moved[2] == pytest.approx(-expected, abs=0.01)
    assert abs(moved[1]) < 0.005
    observation, *_ = motion_env.step(np.array([0, 0, 0, 0, 1.0], np.float32))
    assert observation["gripper_closed"] == 1


def test_motion_episodes_repeat_exactly_per_seed():
    envs = [gym.make(sim.envs.MOTION_ENV_ID) for _ in range(2)]
    try:
        first = [env.reset(seed=SEED)[0] for env in envs]
        assert _equal(*first)
        actions = np.random.default_rng(0).uniform(-1, 1, size=(15, 5)).astype(np.float32)
        for action in actions:
            a, b = (env.step(action) for env in envs)
            assert _equal(a, b)
    finally:
        for env in envs:
            env.close()


# -- spaces and the in-process reasoner ----------------------------------------------------


def test_action_table_is_a_bijection_over_actions_and_ring_slots():
    table = ActionTable(("red", "green", "blue"), max_rings=3)
    assert len(table) == 3 * 3 + 3
    for index in range(len(table)):
        name, ring = table.choice(index)
        assert table.index(name, ring) == index
    with pytest.raises(ValueError, match="ring must be one of"):
        table.index("drop", "pink")


def test_observation_encoding_stays_in_the_space_and_names_unknown_colors():
    data = {
        "robot": {"ee_at_start": False, "gripper": "closed"},
        "rings": [{"color": "blue", "position": [0.5, 0.1, 0.05], "on_peg": False}],
        "pegs": [{"color": "blue", "position": [0.6, 0.1, 0.0], "height": 0.1}],
        "sequence": ["blue"],
        "tracking": True,
        "last_action": {"name": "carry_and_leave", "ring": "blue", "status": "running"},
    }
    space = observation_space(3)
    encoded = encode_observation(Observation.from_json(data), ("red", "green", "blue"), 3)
    assert encoded in space
    assert encoded["rings"]["mask"].tolist() == [0, 0, 1]
    assert encoded["sequence"].tolist() == [3, 0, 0]
    assert encoded["tracking"] == 2
    assert encoded["last_action"] == {"name": 3, "ring": 3, "status": 1}
    with pytest.raises(ValueError, match="ring color 'blue' is not one of"):
        encode_observation(Observation.from_json(data), ("red", "green"), 3)


def test_in_process_sessions_fix_the_order_and_reject_like_the_service():
    from knowledge.backends import create_backend
    from knowledge.tasks import get_task

    full_task = get_task("peg_and_ring").module("scenarios").full_task

    backend = create_backend("asp")
    try:
        client = InProcessClient(backend)
        session_id = client.create_session("asp")
        first = next(s for s in full_task(None).steps if s.action == "move_and_grasp")
        decision = client.decide(session_id, first.observation.to_json())
        assert client.sessions[session_id].order == tuple(decision.order)
        inconsistent = first.observation.to_json()
        inconsistent["sequence"] = ["pink"]
        with pytest.raises(ServiceError) as caught:
            client.decide(session_id, inconsistent)
        assert caught.value.status == 422
        assert "sequence names unknown color pink" in caught.value.problem["conflicts"]
        session = ReasonerSession(backend)
        session.order = ("blue", "red", "green")
        assert session.observation(first.observation.to_json()).sequence == session.order
    finally:
        backend.close()


def test_the_checker_is_reached_through_one_function():
    checker = task_checker()
    assert callable(checker.check_decision) and callable(checker.observation_conflicts)
