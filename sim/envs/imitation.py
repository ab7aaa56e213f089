"""Behaviour cloning of the task-level expert from a Minari dataset, with scikit-learn.

The smallest loop that shows the datasets are usable for learning: flatten each recorded
``PegAndRing-v0`` observation (``gymnasium.spaces.flatten``: one-hot categories, raw
coordinates), fit a decision tree to the expert's choices, and run it as a policy in the
environment on seeds it was not trained on, counting successes, refused choices and agreement
with the expert::

    surgkb dataset --level task --episodes 3 --seed 0 --inject none,drop --out data
    python -m sim.envs.imitation --datasets data --seeds 1000,1001,1002 --inject none,drop
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sim.envs import TASK_ENV_ID


def _step(observations: Any, t: int) -> Any:
    """Step ``t`` of an episode's stacked (nested dict of arrays) observations."""
    if isinstance(observations, dict):
        return {key: _step(value, t) for key, value in observations.items()}
    return observations[t]


def training_arrays(dataset: Any) -> tuple[np.ndarray, np.ndarray]:
    """``X`` (n_steps, n_features): the flattened observation each choice was made on, and
    ``y`` (n_steps,): the choice, over every episode of a task-level dataset."""
    space = dataset.observation_space
    features, choices = [], []
    for episode in dataset.iterate_episodes():
        for t in range(len(episode.actions)):
            features.append(spaces.flatten(space, _step(episode.observations, t)))
            choices.append(int(episode.actions[t]))
    return np.asarray(features, dtype=np.float32), np.asarray(choices)


def fit_policy(dataset: Any, seed: int = 0) -> Any:
    """A decision tree from flattened observations to the expert's choices."""
    from sklearn.tree import DecisionTreeClassifier

    features, choices = training_arrays(dataset)
    return DecisionTreeClassifier(random_state=seed).fit(features, choices)


def evaluate(
    classifier: Any, seeds: Sequence[int], inject: str = "none", **env_kwargs: Any
) -> list[dict]:
    """Run ``classifier`` as the policy of ``PegAndRing-v0`` once per seed.

    The policy takes the classifier's most probable choice; after a refused one it tries the
    next most probable on the same observation (a deterministic policy would otherwise repeat
    the refused choice until the step limit).

    Returns one dict per episode: ``seed``, ``success``, ``steps``, ``refused`` (choices the
    checker refused), ``agreement`` (share of observations whose first choice was the
    expert's).
    """
    env = gym.make(TASK_ENV_ID, **env_kwargs)
    space = env.observation_space
    results = []
    try:
        for seed in seeds:
            observation, info = env.reset(seed=int(seed), options={"inject": inject})
            env.action_space.seed(int(seed))  # choices the classifier never saw, when all failed
            steps = refused = agreed = decided = 0
            ranking: list[int] = []
            terminated = truncated = False
            while not (terminated or truncated):
                if "refused" not in info:
                    features = spaces.flatten(space, observation).astype(np.float32)[None]
                    probabilities = classifier.predict_proba(features)[0]
                    ranking = [int(classifier.classes_[i]) for i in np.argsort(-probabilities)]
                    decided += 1
                    agreed += ranking[0] == info["expert_action"]
                action = ranking.pop(0) if ranking else int(env.action_space.sample())
                observation, _, terminated, truncated, info = env.step(action)
                steps += 1
                refused += "refused" in info
            results.append(
                {
                    "seed": int(seed),
                    "inject": inject,
                    "success": bool(info.get("is_success", False)),
                    "steps": steps,
                    "refused": refused,
                    "agreement": agreed / decided,
                }
            )
    finally:
        env.close()
    return results


def main(argv: Sequence[str] | None = None) -> int:
    import minari

    from sim.envs.dataset import DATASET_IDS, datasets_root

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--datasets", required=True, help="the Minari datasets root")
    parser.add_argument("--seeds", required=True, help="held-out seeds, e.g. 1000,1001")
    parser.add_argument("--inject", default="none", help="faults to evaluate, e.g. none,drop")
    args = parser.parse_args(argv)
    with datasets_root(args.datasets):
        dataset = minari.load_dataset(DATASET_IDS["task"])
    classifier = fit_policy(dataset)
    seeds = [int(s) for s in args.seeds.split(",")]
    for inject in args.inject.split(","):
        for result in evaluate(classifier, seeds, inject):
            print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
