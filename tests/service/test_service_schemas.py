"""The request models convert to exactly what the knowledge layer's parser reads."""

from __future__ import annotations

import pytest
from knowledge.scenarios import episodes, exhaustive_observations

from knowledge.types import Observation
from service.schemas import ObservationIn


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


@pytest.mark.parametrize(
    "source",
    ["exhaustive", "episodes"],
)
def test_to_domain_agrees_with_the_knowledge_parser(source):
    if source == "exhaustive":
        observations = list(exhaustive_observations())
    else:
        observations = [step.observation for episode in episodes() for step in episode.steps]
    for observation in observations:
        for data in _as_sent(observation):
            assert ObservationIn.model_validate(data).to_domain() == Observation.from_json(data)
