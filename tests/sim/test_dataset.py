"""Expert episodes as Minari datasets: round trip, metadata, reproducibility, interruption."""

from __future__ import annotations

import gymnasium as gym
import minari
import numpy as np
import pytest

import sim.envs
from sim.envs.dataset import DATASET_IDS, datasets_root, episode_metadata, plan_episodes, record
from surgkb.cli import main

# Short episodes keep this in `make test`: in its first 70 steps seed 5 has its moved ring
# re-targeted (step 4) and its dropped ring re-grasped and carried again (steps 39 to 65).
STEPS = 70
PLAN = [(5, "move"), (5, "drop")]


def _load(root, level="motion"):
    with datasets_root(root):
        return minari.load_dataset(DATASET_IDS[level])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("datasets")
    return root, record(root, PLAN, level="motion", max_steps=STEPS)


def test_a_recorded_dataset_loads_from_its_datasets_root(recorded, monkeypatch):
    root, recording = recorded
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    dataset = minari.load_dataset("surgkb/PegAndRingMotion/expert-v0")
    assert recording.episodes == dataset.total_episodes == 2
    assert dataset.total_steps == recording.steps == 2 * STEPS
    assert dataset.spec.env_spec.id == sim.envs.MOTION_ENV_ID
    for episode in dataset.iterate_episodes():
        assert len(episode.actions) == STEPS
        assert episode.observations["ee_position"].shape == (STEPS + 1, 3)
        assert all(action in dataset.action_space for action in episode.actions)
        assert episode.truncations[-1] and not episode.terminations.any()
        # the expert moves: the gripper goes somewhere and closes on a ring
        assert np.ptp(episode.observations["ee_position"], axis=0).max() > 0.05
        assert episode.observations["gripper_closed"].any()


def test_each_episode_carries_its_decisions_fault_and_recoveries(recorded):
    root, _ = recorded
    dataset = _load(root)
    move, drop = episode_metadata(dataset)
    assert (move["seed"], move["inject"]) == PLAN[0]
    assert (drop["seed"], drop["inject"]) == PLAN[1]
    assert move["fault"]["kind"] == "move" and move["retargets"] >= 1
    assert move["actions"][0]["action"] == "move_and_grasp" and move["actions"][0]["step"] == 0
    assert drop["fault"]["kind"] == "drop"
    actions = [(a["action"], a["ring"], a["rule"]) for a in drop["actions"]]
    dropped = drop["fault"]["ring"]
    at = actions.index(("drop", dropped, "R5"))  # the reasoner answered the lost ring
    assert actions[at + 1] == ("move_and_grasp", dropped, "R2")
    assert drop["recoveries"] == 1
    assert all(0 <= a["step"] <= STEPS for a in drop["actions"])
    attributes = next(iter(dataset.storage.get_episode_metadata([1])))
    assert attributes["inject"] == "drop" and attributes["fault_injected"]


def test_recording_is_reproducible_per_seed(recorded, tmp_path):
    root, _ = recorded
    again = record(tmp_path, PLAN[:1], level="motion", max_steps=STEPS)
    assert again.episodes == 1
    first = next(_load(root).iterate_episodes([0]))
    second = next(_load(tmp_path).iterate_episodes([0]))
    assert np.array_equal(first.actions, second.actions)
    for key in first.observations:
        assert np.array_equal(first.observations[key], second.observations[key]), key
    assert episode_metadata(_load(root))[0] == episode_metadata(_load(tmp_path))[0]


def test_an_interrupted_recording_keeps_its_complete_episodes(tmp_path, monkeypatch):
    from sim.envs.motion import PegAndRingMotionEnv

    step = PegAndRingMotionEnv.step
    calls = {"n": 0}

    def interrupted_step(self, action):
        calls["n"] += 1
        if calls["n"] == 12 + 5:  # in the second episode
            raise KeyboardInterrupt
        return step(self, action)

    monkeypatch.setattr(PegAndRingMotionEnv, "step", interrupted_step)
    recording = record(tmp_path, [(32, "none"), (33, "none")], level="motion", max_steps=12)
    assert recording.interrupted and recording.episodes == 1
    dataset = _load(tmp_path)
    assert dataset.total_episodes == 1 and dataset.total_steps == 12
    assert [m["seed"] for m in episode_metadata(dataset)] == [32]


def test_task_level_episodes_record_the_expert_choices(tmp_path):
    recording = record(tmp_path, [(34, "none")], level="task", max_steps=2)
    dataset = _load(tmp_path, "task")
    episode = next(dataset.iterate_episodes())
    assert recording.steps == len(episode.actions) == 2
    table = gym.make(sim.envs.TASK_ENV_ID, expert=None).unwrapped.actions
    names = [table.choice(a)[0] for a in episode.actions]
    assert names == ["move_and_grasp", "carry_and_leave"]
    (metadata,) = episode_metadata(dataset)
    assert [a["rule"] for a in metadata["actions"]][:2] == ["R2", "R3"]


def test_plan_gives_each_fault_the_same_seeds():
    assert plan_episodes(2, 5, ["none", "move"]) == [
        (5, "none"),
        (6, "none"),
        (5, "move"),
        (6, "move"),
    ]
    with pytest.raises(ValueError, match="episodes must be >= 1"):
        plan_episodes(0, 5, ["none"])


def test_the_command_records_and_refuses_to_overwrite(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a relative --out, as typed
    args = ["dataset", "--episodes", "1", "--seed", "35", "--inject", "none"]
    args += ["--max-steps", "3", "--out", "data"]
    assert main(args) == 0
    assert "dataset surgkb/PegAndRingMotion/expert-v0 in" in capsys.readouterr().out
    assert _load(tmp_path / "data").total_steps == 3
    assert main(args) == 2
    error = capsys.readouterr().err.strip()
    assert (
        len(error.splitlines()) == 1 and "already holds surgkb/PegAndRingMotion/expert-v0" in error
    )


@pytest.mark.parametrize(
    ("arguments", "named"),
    [
        (["--episodes", "0"], "--episodes"),
        (["--seed", "-1"], "--seed"),
        (["--inject", "none,fire"], "--inject"),
        (["--task", "ring_transfer"], "--task"),
        (["--level", "joint"], "--level"),
        (["--max-steps", "x"], "--max-steps"),
    ],
)
def test_bad_arguments_name_themselves_in_one_line(tmp_path, capsys, arguments, named):
    with pytest.raises(SystemExit) as exited:
        main(["dataset", "--out", str(tmp_path), *arguments])
    assert exited.value.code == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and named in error and "Traceback" not in error
