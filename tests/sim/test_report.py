"""The report draws a timeline that holds rejected frames (a Decision made in code names no
parameters)."""

from __future__ import annotations

import numpy as np

from knowledge.types import Decision
from sim.report import snapshot_figure, timeline_figure


def test_a_timeline_with_a_rejected_frame_is_drawn():
    carry = Decision.from_json(
        {"action": "carry_and_leave", "arm": "left", "ring": "red", "peg": "red", "rule": "Q4"}
    )
    rejected = Decision(action="hold", rule="rejected", because=("ring red is on two pegs",))
    summary = {
        "sim_time": 2.0,
        "task": "ring_transfer",
        "handovers": 0,
        "timeline": [
            {"time": 0.0, "event": "start", "decision": carry.to_json()},
            {"time": 1.0, "event": "rejected", "decision": rejected.to_json()},
        ],
    }
    assert len(timeline_figure(summary)) > 1000  # a PNG, base64
    html = snapshot_figure(
        {"time": 1.0, "decision": rejected.to_json(), "image": np.zeros((8, 8, 3), np.uint8)}
    )
    assert "hold()" in html and "rejected" in html
