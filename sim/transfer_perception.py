"""Perception of the ring_transfer scene: the pipeline's settings, and its accuracy.

The pipeline is :class:`perception.pipeline.Perceiver`, unchanged in its stages; this scene
needs larger rings, four ring colors, the dark grey start pegs as a colorID and a wider
crop. :func:`accuracy` measures it against the scene's ground truth over seeded layouts
(``surgkb perceive --task ring_transfer --accuracy N``).
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable
from typing import Any

import numpy as np

from sim import transfer_scene as ts


def perception_config() -> Any:
    """The perception pipeline's settings for this scene's camera, rings and pegs."""
    from perception.color import DEFAULT_HUE_RANGES, ColorTable
    from perception.pipeline import PerceptionConfig

    return PerceptionConfig(
        colors=ColorTable(
            hue_ranges={**DEFAULT_HUE_RANGES, "yellow": ((18, 35),)},
            # the dark grey pegs render at values 40..100; the board's faces at 130 and up
            achromatic={ts.START_COLOR: (25, 115)},
        ),
        workspace_lower=(ts.BOARD_EXTENT[0] - 0.05, ts.BOARD_EXTENT[2] - 0.05, -0.05),
        workspace_upper=(ts.BOARD_EXTENT[1] + 0.05, ts.BOARD_EXTENT[3] + 0.05, 0.45),
        max_ring_radius=ts.RING_OUTER_RADIUS + 0.03,
        fragment_distance=2.0 * ts.RING_RADIUS + 0.03,
        tracking_gate=2.0 * ts.RING_OUTER_RADIUS + 0.02,
        # a lying ring's top is 2 tube radii (16 mm) above the board; seed 300's ring fell
        # during a hand-over and lay 12 cm below the hand, inside the gate
        tracking_lying_height=0.025,
        # a hand holding the ring holds its tube, a ring radius from its centre
        carried_hidden_reach=ts.RING_OUTER_RADIUS + 0.02,
        start_peg_colors=(ts.START_COLOR,),
    )


def top_view() -> Any:
    """The annotated view's top panel over this scene's board."""
    from perception.drawing import TopView

    x_min, x_max, y_min, y_max = ts.BOARD_EXTENT
    return TopView(x=(x_min, x_max), y=(y_min, y_max), base_axis=False)


def perceive_start(seed: int) -> tuple[dict, Any]:
    """Ground truth and perception of the first frame of seed ``seed``'s scene."""
    from perception.pipeline import Perceiver

    with ts.RingTransferScene(seed) as scene:
        frame = scene.render()
        truth = scene.ground_truth()
        hand = scene.arm(ts.ARMS[0]).ee_pose()[0]
    robot = {"ee_at_start": True, "gripper": "open", "ee_position": hand}
    return truth, Perceiver(perception_config()).perceive(frame, robot)


def match_pegs(truth: dict, perception: Any) -> dict[str, str]:
    """Perceived peg id -> the ground-truth id of the nearest peg of the same color."""
    matched = {}
    for peg in perception.pegs:
        same = [p for p in truth["pegs"] if p["color"] == peg.color]
        if same:
            nearest = min(
                same,
                key=lambda p: np.linalg.norm(np.array(p["position"][:2]) - peg.pose.position[:2]),
            )
            matched[peg.id] = nearest["id"]
    return matched


def accuracy(seeds: Iterable[int]) -> dict:
    """Centre errors (mm, in the board's plane) of rings and pegs against ground truth.

    Returns
    -------
    dict
        ``{"seeds", "rings": {"found", "total", "median_mm", "max_mm"}, "pegs": {...},
        "on_peg": {"correct", "total"}, "diagnostics"}``: a ring's ``on_peg`` is correct when
        it names the perceived peg that is the ground truth's; ``diagnostics`` counts what
        perception could not see (a color the layout does not use is not counted).
    """
    seeds = list(seeds)
    ring_errors, peg_errors = [], []
    rings_total = pegs_total = on_peg_right = on_peg_total = 0
    diagnostics = 0
    for seed in seeds:
        truth, perception = perceive_start(seed)
        ids = match_pegs(truth, perception)
        seen = {r.color: r for r in perception.rings}
        rings_total += len(truth["rings"])
        pegs_total += len(truth["pegs"])
        for ring in truth["rings"]:
            if ring["color"] in seen:
                center = seen[ring["color"]].pose.center
                ring_errors.append(1000 * np.linalg.norm(center[:2] - ring["position"][:2]))
                on_peg_total += 1
                on_peg_right += ids.get(seen[ring["color"]].around_peg) == ring["on_peg"]
        by_id = {p["id"]: p for p in truth["pegs"]}
        for peg in perception.pegs:
            if peg.id in ids:
                true = np.array(by_id[ids[peg.id]]["position"][:2])
                peg_errors.append(1000 * np.linalg.norm(peg.pose.position[:2] - true))
        absent = {
            message
            for c in ts.COLORS
            if c not in {r["color"] for r in truth["rings"]}
            for message in (f"peg: no {c} peg located", f"ring: no {c} ring seen")
        }
        diagnostics += sum(d not in absent for d in perception.diagnostics)

    def summary(errors: list[float], total: int) -> dict:
        return {
            "found": len(errors),
            "total": total,
            "median_mm": round(statistics.median(errors), 2) if errors else None,
            "max_mm": round(max(errors), 2) if errors else None,
        }

    return {
        "seeds": seeds,
        "rings": summary(ring_errors, rings_total),
        "pegs": summary(peg_errors, pegs_total),
        "on_peg": {"correct": on_peg_right, "total": on_peg_total},
        "diagnostics": diagnostics,
    }
