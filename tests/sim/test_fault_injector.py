"""The fault injector counts a drop only once a ring has left the hand."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from sim.episode import FaultInjector


class _Scene:
    """What the injector reads and calls, with the hand's content scripted."""

    def __init__(self, held: str | None) -> None:
        self.held = held
        self.time = 1.0
        self.drops = 0

    def ground_truth(self) -> dict:
        return {"pegs": [{"color": "red", "position": [0.9, 0.9, 0.0]}], "rings": []}

    def ee_pose(self):
        return np.array([0.4, 0.0, 0.2]), np.array([1.0, 0.0, 0.0, 0.0])

    def held_ring(self) -> str | None:
        return self.held

    def inject_drop(self) -> str | None:
        self.drops += 1
        return self.held


def _carry(progress: float) -> SimpleNamespace:
    return SimpleNamespace(
        name="carry_and_leave", index=0, status="running", phase="carry", progress=progress,
        ring="red", peg="red",
    )  # fmt: skip


def _injector(scene: _Scene) -> FaultInjector:
    injector = FaultInjector("drop", scene, np.random.default_rng(0), n_rings=1)
    injector.fraction = 0.3
    return injector


def test_a_drop_counts_once_the_ring_has_left_the_hand():
    scene = _Scene(held="red")
    injector = _injector(scene)
    injector(_carry(0.1))
    assert scene.drops == 0 and injector.injected is None  # not its moment yet
    injector(_carry(0.4))
    assert scene.drops == 1 and injector.injected is None  # slipping, still touching
    scene.time = 1.2
    injector(_carry(0.45))
    assert injector.injected is None
    scene.held, scene.time = None, 1.3  # out of the fingers
    injector(_carry(0.5))
    assert injector.injected == {"kind": "drop", "ring": "red", "time": 1.0, "out_of_hand": 1.3}
    injector(_carry(0.6))
    assert scene.drops == 1  # once per episode


def test_a_drop_with_an_empty_hand_is_recorded_as_skipped():
    scene = _Scene(held=None)
    injector = _injector(scene)
    injector(_carry(0.4))
    assert injector.injected == {"kind": "drop", "ring": "red", "skipped": True}
