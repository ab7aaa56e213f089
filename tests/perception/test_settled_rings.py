"""A ring seen settled on its own peg stays there in the Perceiver's belief until it is carried."""

from __future__ import annotations

import numpy as np

from perception.objects import RingPose
from perception.pipeline import Cluster, Perceiver, RingDetection

BOARD = np.array([0.0, 0.0, 1.0, 0.0])  # the board's plane, z = 0


def _ring(color: str, center, on_peg: bool) -> RingDetection:
    center = np.asarray(center, dtype=float)
    return RingDetection(
        color=color,
        pose=RingPose(
            center=center, axis=np.array([0.0, 0.0, 1.0]), radius=0.02, tube_radius=0.005
        ),
        grasp_point=center + np.array([0.02, 0.0, 0.0]),
        on_peg=on_peg,
        around_peg=color if on_peg else None,
        cluster=Cluster("ring", color, np.zeros((0, 3)), np.zeros((0, 2), dtype=int)),
    )


def _same(rings, expected) -> bool:
    """Identity, not equality: detections hold arrays."""
    return len(rings) == len(expected) and all(a is b for a, b in zip(rings, expected, strict=True))


def test_a_settled_ring_mis_fitted_or_unseen_is_kept_on_its_peg():
    perceiver = Perceiver()
    on_peg = _ring("red", [0.5, 0.1, 0.01], on_peg=True)
    blue = _ring("blue", [0.4, -0.1, 0.005], on_peg=False)
    rings, overridden = perceiver._with_settled((on_peg, blue), None, BOARD, [])
    assert _same(rings, (on_peg, blue)) and _same(overridden, ())

    misfit = _ring("red", [0.5, 0.1, -0.02], on_peg=False)  # the arm hid half of it
    diagnostics: list[str] = []
    rings, overridden = perceiver._with_settled((misfit, blue), None, BOARD, diagnostics)
    assert _same(rings, (on_peg, blue)) and _same(overridden, (misfit,))
    assert "red ring, settled on its peg" in diagnostics[0]

    rings, overridden = perceiver._with_settled((blue,), None, BOARD, [])  # red not seen at all
    assert _same(rings, (on_peg, blue)) and _same(overridden, ())

    a_few_mm_off = _ring("red", [0.503, 0.1, 0.01], on_peg=True)
    rings, overridden = perceiver._with_settled((a_few_mm_off, blue), None, BOARD, [])
    assert rings[0] is on_peg and _same(overridden, ())  # within the tolerance: not a correction


def test_carrying_a_settled_ring_forgets_it_and_a_ring_on_no_peg_never_settles():
    perceiver = Perceiver()
    on_peg = _ring("red", [0.5, 0.1, 0.01], on_peg=True)
    perceiver._with_settled((on_peg,), None, BOARD, [])
    lifted = _ring("red", [0.5, 0.1, 0.15], on_peg=False)
    rings, overridden = perceiver._with_settled((lifted,), "red", BOARD, [])
    assert _same(rings, (lifted,)) and _same(overridden, ())
    rings, _ = perceiver._with_settled((), None, BOARD, [])
    assert _same(rings, ())

    carried_over_its_peg = _ring("green", [0.45, 0.0, 0.01], on_peg=True)
    perceiver._with_settled((carried_over_its_peg,), "green", BOARD, [])
    assert perceiver._with_settled((), None, BOARD, [])[0] == ()
    perceiver.reset()
    perceiver._with_settled((on_peg,), None, BOARD, [])
    perceiver.reset()
    assert perceiver._with_settled((), None, BOARD, [])[0] == ()


def test_a_ring_on_its_peg_settles_only_once_down_near_the_board():
    perceiver = Perceiver()
    at_the_top = _ring("red", [0.5, 0.1, 0.09], on_peg=True)  # let go, still at the peg's top
    perceiver._with_settled((at_the_top,), None, BOARD, [])
    up_with_the_hand = _ring("red", [0.5, 0.12, 0.3], on_peg=False)
    rings, overridden = perceiver._with_settled((up_with_the_hand,), None, BOARD, [])
    assert _same(rings, (up_with_the_hand,)) and _same(overridden, ())

    down = _ring("red", [0.5, 0.1, 0.01], on_peg=True)
    perceiver._with_settled((down,), None, BOARD, [])
    rings, overridden = perceiver._with_settled((up_with_the_hand,), None, BOARD, [])
    assert _same(rings, (down,)) and _same(overridden, (up_with_the_hand,))
