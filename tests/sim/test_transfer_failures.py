"""A ring_transfer episode that cannot succeed ends as a reported failure, never a hang.

Every place on the board is in some arm's workspace, so the rings are knocked off the
board's far edge, out of both (and out of the camera's view: the frames that follow are
rejected, the session's sequence names rings no longer seen): the worker must stop at its
hold timeout and ``result.failure`` must say why and where each ring lies. A traced
failure that the executor now recovers from is replayed here too.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim import transfer_executor
from sim import transfer_scene as ts
from sim.episode import EpisodeConfig
from sim.scene import lay_flat
from sim.transfer_episode import run_transfer_episode, shared_reach
from surgkb.launcher import ServiceProcess

SEED = 11  # a 2-ring layout
PERIOD = 0.2
#: 0.35 m beyond the board's far edge (x = 0.85 m); nothing is there to stop their fall
OFF_BOARD = [(ts.BOARD_EXTENT[1] + 0.35, -0.1), (ts.BOARD_EXTENT[1] + 0.35, 0.1)]


@pytest.fixture(scope="module")
def service():
    with ServiceProcess(backends=("asp",)) as running:
        yield running


def test_rings_out_of_both_workspaces_end_the_episode_as_a_failure_with_its_reason(service):
    assert all(shared_reach().point(np.array(xy)) == [] for xy in OFF_BOARD)
    knocked = []

    def knock_off(run, scene) -> None:
        if not knocked:
            for color, xy in zip(scene.rings, OFF_BOARD, strict=True):
                lay_flat(scene.client, scene.rings[color], xy, ts.RING_TUBE_RADIUS)
            knocked.extend(scene.rings)

    config = EpisodeConfig(
        backend="asp", seed=SEED, inject="none", control_period=PERIOD, max_time=30.0
    )
    result = run_transfer_episode(config, service.url, keep_trajectories=False, on_tick=knock_off)
    assert len(knocked) == 2
    assert not result.success
    assert result.log.outcome in ("hold", "rejected")  # stopped by the hold timeout
    assert result.sim_time < config.max_time
    for color in knocked:
        assert f"ring {color} at (" in result.failure
    assert result.failure.count("out of both arms' reach") == 2, result.failure


@pytest.mark.parametrize("follow", [True, False])
def test_the_receiving_hand_follows_a_rim_that_creeps_during_its_reach(
    service, monkeypatch, follow
):
    # Seed 1602: during the receiver's last straight reach the red ring turned in the
    # giver's pinch and its far rim swung 13 mm along the receiver's approach, so the
    # fingers closed short of the tube. Moving again to the rim the camera sees, the hand
    # holds the ring when the giver lets go (11.7 s); without, it closes on nothing.
    if not follow:
        monkeypatch.setattr(transfer_executor, "RIM_FOLLOW_MOVES", 0)
    config = EpisodeConfig(
        backend="asp", seed=1602, inject="none", control_period=0.1, max_time=13.0
    )
    seen = {}

    def watch(run, scene) -> None:
        if run.name == "handover":
            seen["handover"] = (run.arm, run.to_arm, run.ring)
        seen["ring"] = next(r for r in scene.ground_truth()["rings"] if r["color"] == "red")

    run_transfer_episode(config, service.url, keep_trajectories=False, on_tick=watch)
    assert seen.get("handover") == ("right", "left", "red"), "not the traced hand-over"
    assert (seen["ring"]["in_gripper"] == "left") is follow
