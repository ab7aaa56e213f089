"""Full closed-loop episodes over HTTP: scene -> perception -> service -> DMPs -> scene.

Each test runs real seeded episodes against a real ``surgkb serve`` process and
judges success from the scene's final ground truth only.
"""

from __future__ import annotations

import threading

import pytest

from sim.episode import EpisodeConfig, run_episode
from sim.worker import ServiceClient
from surgkb.launcher import ServiceProcess

pytestmark = pytest.mark.slow

# The tests observe every 0.2 s of simulated time instead of the default 0.1 s:
# half the camera renders, the same decisions at the moments that matter.
PERIOD = 0.2
DROP_SEED = 2
MOVE_SEED = 3


@pytest.fixture(scope="module")
def service():
    with ServiceProcess(backends=("asp", "owl")) as running:
        yield running


def _actions(result) -> list[tuple[str, str | None]]:
    return [
        (r.decision["action"], r.decision["ring"]) for r in result.log.records if r.event == "start"
    ]


@pytest.mark.parametrize("backend", ["asp", "owl"])
def test_full_episode_with_a_drop_recovers_and_succeeds(service, backend):
    config = EpisodeConfig(backend=backend, seed=DROP_SEED, inject="drop", control_period=PERIOD)
    result = run_episode(config, service.url, keep_trajectories=False)
    assert result.fault is not None and result.fault["kind"] == "drop"
    assert result.fault["out_of_hand"] >= result.fault["time"]  # counted once it left the hand
    dropped = result.fault["ring"]
    actions = _actions(result)
    # R5 answered the lost ring with drop, and R2 then went back for that same ring.
    drop_at = actions.index(("drop", dropped))
    assert actions[drop_at + 1] == ("move_and_grasp", dropped)
    assert result.recoveries == 1
    assert result.log.outcome == "end"
    assert result.success, result.rings
    assert all(r["on_its_peg"] for r in result.rings)


def test_moved_ring_is_replanned_at_the_motion_level(service):
    config = EpisodeConfig(backend="asp", seed=MOVE_SEED, inject="move", control_period=PERIOD)
    result = run_episode(config, service.url, keep_trajectories=True)
    moved = result.fault["ring"]
    assert result.fault["kind"] == "move" and not result.fault.get("skipped")
    records = result.log.records
    during = [r for r in records if r.decision["ring"] == moved and r.event == "retarget"]
    assert during, "the approach's goal was never changed"
    # The decision stayed move_and_grasp(moved) from the move until the grasp was done...
    after = [r for r in records if r.time >= result.fault["time"]]
    first_other = next(r for r in after if r.decision["action"] != "move_and_grasp")
    assert first_other.decision["action"] == "carry_and_leave"
    assert first_other.decision["ring"] == moved
    assert first_other.last_action == {"name": "move_and_grasp", "ring": moved, "status": "done"}
    # ...with one approach whose DMP goal moved with the ring, not a fresh start.
    approaches = [
        t for t in result.trajectories if t["gesture"] == "move_and_grasp" and t["ring"] == moved
    ]
    assert len(approaches) == 1 and len(approaches[0]["goals"]) >= 2
    new_goal, ring_to = approaches[0]["goals"][-1], result.fault["to"]
    assert abs(new_goal[0] - ring_to[0]) < 0.05 and abs(new_goal[1] - ring_to[1]) < 0.05
    assert result.success, result.rings


def test_worker_survives_a_service_restart_mid_episode():
    # Its own service: this one is stopped mid-episode and started again on the same
    # port and database while the worker keeps posting (and retrying).
    with ServiceProcess(backends=("asp",)) as own:
        client = ServiceClient(own.url, max_retries=30, backoff=0.1, max_backoff=1.0)
        restarted = threading.Event()
        restarter: list[threading.Thread] = []

        def restart_once(run, scene):
            if scene.time >= 2.5 and not restarter:
                own.stop()
                thread = threading.Thread(target=lambda: (own.start(), restarted.set()))
                restarter.append(thread)
                thread.start()

        config = EpisodeConfig(backend="asp", seed=0, control_period=PERIOD, max_time=6.0)
        result = run_episode(
            config, own.url, client=client, keep_trajectories=False, on_tick=restart_once
        )
        restarter[0].join()
        assert restarted.is_set()
        assert client.retries_used > 0  # the worker met the service down and retried
        trace = client.trace(result.session_id)
        client.close()
    # The session survived the restart: one trace entry per decision, before and after.
    assert len(trace) == len(result.log.records)
    assert result.log.records[-1].time > 2.5
    assert [item["decision"]["action"] for item in trace] == [
        r.decision["action"] for r in result.log.records
    ]
