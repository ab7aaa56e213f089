"""A scripted block-sorting episode: two blocks, a failed pick retried."""

from __future__ import annotations

from knowledge.harness import Episode, Step
from knowledge.types import Observation

BINS = [
    {"name": "left", "accepts": "red", "position": [0.5, -0.2, 0.0]},
    {"name": "right", "accepts": "blue", "position": [0.5, 0.2, 0.0]},
]


def observation(bins_of: dict, holding=False, last=None) -> Observation:
    blocks = [
        {"name": "a", "color": "blue", "position": [0.4, 0.0, 0.0], "bin": bins_of.get("a")},
        {"name": "b", "color": "red", "position": [0.4, 0.1, 0.0], "bin": bins_of.get("b")},
    ]
    return Observation.from_json(
        {
            "hand": {"holding": holding},
            "blocks": blocks,
            "bins": BINS,
            "last_action": None
            if last is None
            else dict(zip(("name", "block", "status"), last, strict=True)),
        },
        task="block_sorting",
    )


def episodes() -> list[Episode]:
    steps = [
        Step(observation({}), "pick", {"block": "a"}),
        Step(observation({}, last=("pick", "a", "failed")), "pick", {"block": "a"}),
        Step(
            observation({}, holding=True, last=("pick", "a", "done")),
            "place",
            {"block": "a", "bin": "right"},
        ),
        Step(observation({"a": "right"}, last=("place", "a", "done")), "pick", {"block": "b"}),
        Step(
            observation({"a": "right"}, holding=True, last=("pick", "b", "done")),
            "place",
            {"block": "b", "bin": "left"},
        ),
        Step(observation({"a": "right", "b": "left"}, last=("place", "b", "done")), "end"),
    ]
    return [Episode("sort two blocks, one pick retried", tuple(steps))]
