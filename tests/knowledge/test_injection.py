"""Hostile identifiers never become code: rejected at parsing and by every backend."""

from __future__ import annotations

import copy

import pytest
from pegring import relabel, start_observation

from knowledge.types import InvalidObservation, Observation

HOSTILE = [
    "red.\n#script (python)\nimport os\n#end.",
    "red :- blue",
    ":-",
    "red'",
    '"red"',
    "red blue",
    "Red",
    "RED",
    "http://example.org/onto#red",
    "<http://example.org/red>",
    "red\n",
    "_red",
    "1red",
    "",
]


@pytest.mark.parametrize("color", HOSTILE, ids=repr)
def test_hostile_color_is_rejected_by_the_parser(color):
    data = copy.deepcopy(start_observation().to_json())
    data["rings"][0]["color"] = color
    data["pegs"][0]["color"] = color
    with pytest.raises(InvalidObservation) as info:
        Observation.from_json(data)
    assert {e["field"] for e in info.value.errors} == {"rings[0].color", "pegs[0].color"}


@pytest.mark.parametrize("color", HOSTILE, ids=repr)
def test_hostile_color_built_in_code_is_rejected_by_the_backend(backend, color):
    bad = relabel(start_observation(), {"red": color})
    with pytest.raises(InvalidObservation):
        backend.decide(bad)
    with pytest.raises(InvalidObservation):
        backend.check(bad)
    assert backend.decide(start_observation()).ring == "green"  # and nothing leaked


@pytest.mark.parametrize("field", ["sequence", "last_action"])
def test_hostile_names_in_sequence_and_last_action(field):
    data = start_observation().with_sequence(["green", "red", "blue"]).to_json()
    if field == "sequence":
        data["sequence"][0] = "green).\n#script"
    else:
        data["last_action"] = {"name": "drop", "ring": "x:-y", "status": "done"}
    with pytest.raises(InvalidObservation):
        Observation.from_json(data)
