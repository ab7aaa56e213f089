"""Each task's request model converts to exactly what the knowledge layer's parser reads."""

from __future__ import annotations

import numpy as np
import pytest
from servicekit import scenarios, space

from knowledge import harness
from knowledge.tasks import get_task, installed_tasks
from knowledge.types import InvalidObservation, Observation
from service.observations import TaskModels

MODELS = TaskModels(installed_tasks())


def _as_sent(observation: Observation) -> list[dict]:
    """``observation``'s JSON, and the same with optional fields left out and integer coordinates."""
    full = observation.to_json()
    sparse = {key: value for key, value in full.items() if value is not None}
    sparse["rings"] = [
        {key: value for key, value in ring.items() if key != "grasp_point"}
        for ring in full["rings"]
    ]
    sparse["pegs"] = [
        {"color": peg["color"], "position": [round(v) for v in peg["position"]]}
        for peg in full["pegs"]
    ]
    return [full, sparse]


@pytest.mark.parametrize("source", ["space sample", "episodes"])
def test_to_domain_agrees_with_the_knowledge_parser(source):
    if source == "space sample":  # 1,500 seeded states of the 39,168
        states = harness.space_states(get_task("peg_and_ring"), None)
        picked = np.random.default_rng(30).choice(len(states), 1500, replace=False)
        observations = [states[i] for i in picked]
    else:
        observations = [
            step.observation for episode in scenarios.episodes() for step in episode.steps
        ]
    for observation in observations:
        for data in _as_sent(observation):
            assert MODELS.to_domain("peg_and_ring", data) == Observation.from_json(data)


def test_every_installed_task_has_a_model_and_errors_name_fields():
    assert set(MODELS.models) == set(installed_tasks())
    with pytest.raises(InvalidObservation) as info:
        MODELS.to_domain(
            "peg_and_ring", {"robot": {"ee_at_start": 1, "gripper": "open"}}, ("observation",)
        )
    fields = {e["field"] for e in info.value.errors}
    assert {"observation.robot.ee_at_start", "observation.rings", "observation.pegs"} <= fields
    with pytest.raises(InvalidObservation) as info:
        MODELS.to_domain(
            "peg_and_ring",
            {
                **space.exhaustive().__next__().to_json(),
                "last_action": {"name": "end", "ring": "red", "status": "done"},
            },
        )
    assert [e["field"] for e in info.value.errors] == ["last_action.ring"]
