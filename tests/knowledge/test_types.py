"""Parsing and validation of observations (from the task's vocabulary) and decisions."""

from __future__ import annotations

import copy
import dataclasses
import math
import pickle

import pytest

from knowledge.backends import BACKENDS, create_backend
from knowledge.types import (
    BackendUnavailable,
    Decision,
    InconsistentObservation,
    InvalidObservation,
    Observation,
    UnknownTask,
    to_millimetres,
)
from knowledge.vocabulary import MAX_ITEMS

EXAMPLE = {
    "robot": {"ee_at_start": True, "gripper": "open"},
    "rings": [
        {
            "color": "red",
            "position": [0.45, -0.10, 0.02],
            "grasp_point": [0.40, -0.10, 0.02],
            "on_peg": False,
        }
    ],
    "pegs": [{"color": "red", "position": [0.55, 0.15, 0.0], "height": 0.10}],
    "sequence": ["red"],
    "tracking": None,
    "last_action": {"name": "carry_and_leave", "ring": "red", "status": "running"},
}


def fields_of(data) -> set[str]:
    with pytest.raises(InvalidObservation) as info:
        Observation.from_json(data)
    return {e["field"] for e in info.value.errors}


def test_design_example_parses_and_round_trips():
    obs = Observation.from_json(EXAMPLE)
    assert obs.task == "peg_and_ring"
    assert obs.rings[0].grasp_point == (0.40, -0.10, 0.02)
    assert obs.last_action.name == "carry_and_leave"
    assert Observation.from_json(obs.to_json()) == obs
    assert Observation.from_json({**EXAMPLE, "task": "peg_and_ring"}) == obs
    assert pickle.loads(pickle.dumps(obs)) == obs


def test_validated_checks_what_from_json_did_not_make():
    parsed = Observation.from_json(EXAMPLE)
    assert parsed.validated() is parsed
    built = dataclasses.replace(parsed, tracking=True)
    assert built.validated() == built and built.validated() is not built
    bad = dataclasses.replace(parsed, sequence=("red", "not a color"))
    with pytest.raises(InvalidObservation, match="sequence"):
        bad.validated()


def test_updated_replaces_parts_by_their_json_and_checks_them():
    obs = Observation.from_json(EXAMPLE)
    moved = obs.updated(tracking=False, last_action=None)
    assert (moved.tracking, moved.last_action) == (False, None)
    with pytest.raises(InvalidObservation, match="tracking"):
        obs.updated(tracking="yes")


def test_grasp_point_defaults_to_position_and_optional_keys_default_to_none():
    data = copy.deepcopy(EXAMPLE)
    del data["rings"][0]["grasp_point"], data["sequence"], data["tracking"], data["last_action"]
    del data["pegs"][0]["height"]
    obs = Observation.from_json(data)
    assert obs.rings[0].grasp_point == obs.rings[0].position
    assert obs.sequence is None and obs.tracking is None and obs.last_action is None
    assert obs.pegs[0].height is None


def test_every_problem_is_listed_with_its_field_path():
    data = copy.deepcopy(EXAMPLE)
    data["robot"]["gripper"] = "half"
    data["rings"][0]["color"] = "Red"
    data["rings"][0]["position"] = [0.1, math.nan, 0.0]
    data["rings"][0]["on_peg"] = 1
    data["pegs"][0]["position"] = [0.1, 0.2]
    data["tracking"] = "yes"
    data["extra"] = 3
    assert fields_of(data) == {
        "robot.gripper",
        "rings[0].color",
        "rings[0].position[1]",
        "rings[0].on_peg",
        "pegs[0].position",
        "tracking",
        "extra",
    }


@pytest.mark.parametrize(
    "bad",
    [
        "red\n",
        "red blue",
        "red;#script",
        "a:-b",
        "'red'",
        '"red"',
        "RED",
        "http://x.org/red",
        "",
        "r" * 33,
    ],
)
def test_identifiers_are_strict(bad):
    data = copy.deepcopy(EXAMPLE)
    data["sequence"] = [bad]
    assert fields_of(data) == {"sequence[0]"}


def test_string_subclasses_are_stored_as_plain_strings():
    """numpy's str_ (what rng.permutation of colors gives) is a str, but owlready2 cannot
    store it: identifiers and choices come out as plain strings."""
    import numpy as np

    data = copy.deepcopy(EXAMPLE)
    data["rings"][0]["color"] = np.str_(data["rings"][0]["color"])
    data["robot"]["gripper"] = np.str_(data["robot"]["gripper"])
    obs = Observation.from_json(data)
    assert type(obs.rings[0].color) is str and type(obs.to_json()["robot"]["gripper"]) is str


def test_last_action_ring_arity_and_names():
    data = copy.deepcopy(EXAMPLE)
    data["last_action"] = {"name": "move_and_grasp", "status": "done"}
    assert fields_of(data) == {"last_action.ring"}
    data["last_action"] = {"name": "end", "ring": "red", "status": "done"}
    assert fields_of(data) == {"last_action.ring"}
    data["last_action"] = {"name": "hold", "status": "done"}
    assert fields_of(data) == {"last_action.name"}


def test_missing_required_fields_too_many_rings_and_another_task():
    assert fields_of({}) == {"robot", "rings", "pegs"}
    data = copy.deepcopy(EXAMPLE)
    data["rings"] = data["rings"] * (MAX_ITEMS + 1)
    assert fields_of(data) == {"rings"}
    assert fields_of([1, 2]) == {""}
    with pytest.raises(UnknownTask, match="nothing_like_it"):
        Observation.from_json({**EXAMPLE, "task": "nothing_like_it"})


def test_booleans_are_not_numbers_and_numbers_are_bounded():
    data = copy.deepcopy(EXAMPLE)
    data["rings"][0]["position"] = [True, 0.0, 1e9]
    assert fields_of(data) == {"rings[0].position[0]", "rings[0].position[2]"}


def test_millimetres_round_half_to_even():
    assert to_millimetres((0.0005, 0.0015, -0.4504)) == (0, 2, -450)


def test_decision_round_trip_parameters_and_same_choice():
    data = {
        "action": "carry_and_leave",
        "ring": "red",
        "peg": "red",
        "target": [0.55, 0.15, 0.12],
        "obstacle_radius": 0.08,
        "rule": "R3",
        "because": ["a"],
        "backend": "asp",
        "elapsed_ms": 0.4,
        "order": None,
    }
    d = Decision.from_json(data)
    assert (d.ring, d.peg, d.arguments) == ("red", "red", (("ring", "red"), ("peg", "red")))
    assert d.to_json() == data and Decision.from_json(d.to_json()) == d
    other = Decision.from_json({**data, "because": ["b"], "backend": "owl", "elapsed_ms": 9})
    assert d.same_choice(other)
    assert not d.same_choice(Decision.from_json({**data, "ring": "blue"}))
    held = d.holding(["budget"])
    assert (held.action, held.ring, held.target, held.because) == ("hold", None, None, ("budget",))
    with pytest.raises(AttributeError, match="arm"):
        _ = d.arm
    with pytest.raises(ValueError, match="action"):
        Decision("Fly")
    with pytest.raises(ValueError, match=r"decision\.ring"):
        Decision.from_json({**data, "ring": "x:-y"})


def test_errors_carry_their_payload():
    assert InconsistentObservation(["two rings of color red"]).conflicts == (
        "two rings of color red",
    )
    assert BackendUnavailable("no", "pip install x").hint == "pip install x"


def test_registry_rejects_unknown_names():
    assert set(BACKENDS) == {"asp", "owl"}
    with pytest.raises(ValueError, match="backend must be one of"):
        create_backend("prolog")
