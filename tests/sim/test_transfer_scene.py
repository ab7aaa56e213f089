"""The ring_transfer scene: layouts, determinism, each arm's workspace, perception, and the
executor's primitives driven by hand-written decisions (no reasoner): an extraction, a
hand-over and a carry, and each fault.

The decisions here are written by hand for the seed's layout, as a test script would; the
episode's real decisions come from the reasoning service (tests/sim/test_transfer_episode).
The loop in :func:`drive` is the worker's: a fresh observation every control period, none
while the action is in its committed part.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pybullet
import pytest
from scipy.spatial.transform import Rotation

from knowledge.backends import create_backend
from knowledge.types import Decision, Observation
from motion.bimanual import arms_collide
from motion.kinematics import IKResult
from perception.pipeline import Perceiver
from sim import transfer_executor
from sim import transfer_scene as ts
from sim.transfer_episode import ReachModel, TransferFaults, TransferPlant
from sim.transfer_executor import (
    EXTRACT_MARGIN,
    STAGING_HEIGHT,
    TransferExecutor,
    arm_kinematics,
    quaternion_to_matrix,
    rim_rise,
    transfer_decision,
)
from sim.transfer_perception import accuracy, perception_config

CONTROL_STEPS = 24  # the worker's 0.1 s control period at 240 Hz


def _other(arm: str) -> str:
    return next(name for name in ts.ARMS if name != arm)


def _truth(scene: ts.RingTransferScene, color: str) -> dict:
    return next(r for r in scene.ground_truth()["rings"] if r["color"] == color)


class Harness:
    """A scene, its perception, reach, executor and plant, driven by hand-written decisions."""

    def __init__(self, seed: int, fault: str = "none", drop_during: str | None = None):
        self.scene = ts.RingTransferScene(seed)
        self.reach = ReachModel()
        self.faults = TransferFaults(
            fault, self.scene, np.random.default_rng([seed, 7]), self.reach, drop_during
        )
        self.executor = TransferExecutor(self.scene, on_step=self.faults)
        self.plant = TransferPlant(
            self.scene, Perceiver(perception_config()), self.executor, self.reach
        )
        self.observation = self.plant.observe(None)
        self.observations: list[dict] = []

    def close(self) -> None:
        self.scene.close()

    def ring(self, color: str) -> dict:
        return next(r for r in self.observation["rings"] if r["color"] == color)

    def peg(self, peg_id: str) -> dict:
        return next(p for p in self.observation["pegs"] if p["id"] == peg_id)

    def drive(self, decision: Decision, stop=None) -> str:
        """Run ``decision`` to its end (or until ``stop(observation)``), observing every
        control period as the worker does; returns the run's status."""
        run = self.plant.execute(decision)
        while run.status == "running":
            run.advance(CONTROL_STEPS)
            while run.status == "running" and run.atomic:
                run.advance(CONTROL_STEPS)
            self.observation = self.plant.observe(run.last_action())
            self.observations.append(self.observation)
            if run.status == "running" and decision.action == "move_and_grasp":
                target = tuple(self.ring(decision.ring)["grasp_point"])
                if np.linalg.norm(np.subtract(target, run.target)) > 0.005:
                    run.retarget(target)  # the worker re-targets a moved ring
            if stop is not None and stop(self.observation):
                return "stopped"
        return run.status

    # hand-written decisions, targets from the observation as the reasoner's would be

    def grasp(self, arm: str, color: str) -> str:
        ring = self.ring(color)
        return self.drive(
            transfer_decision(
                "move_and_grasp",
                arm=arm,
                ring=color,
                target=tuple(ring["grasp_point"]),
                obstacle_radius=0.03,
                rule="Q2",
            )
        )

    def extract(self, arm: str, color: str) -> str:
        ring = self.ring(color)
        peg = self.peg(ring["on_peg"])
        above = (*peg["position"][:2], peg["position"][2] + peg["height"] + 0.02)
        return self.drive(
            transfer_decision(
                "extract", arm=arm, ring=color, target=above, obstacle_radius=0.03, rule="Q3"
            )
        )

    def handover_decision(self, arm: str, color: str) -> Decision:
        return transfer_decision(
            "handover",
            arm=arm,
            to_arm=_other(arm),
            ring=color,
            target=ts.HANDOVER_POINT,
            obstacle_radius=0.08,
            rule="Q5",
        )

    def hand_over(self, arm: str, color: str, stop=None) -> str:
        return self.drive(self.handover_decision(arm, color), stop)

    def carry(self, arm: str, color: str, stop=None) -> str:
        peg = self.peg(color)
        release = (*peg["position"][:2], peg["position"][2] + peg["height"] + 0.02)
        return self.drive(
            transfer_decision(
                "carry_and_leave",
                arm=arm,
                ring=color,
                peg=color,
                target=release,
                obstacle_radius=0.08,
                rule="Q4",
            ),
            stop,
        )


@pytest.fixture
def harness(request):
    made = []

    def make(*args, **kwargs) -> Harness:
        made.append(Harness(*args, **kwargs))
        return made[-1]

    yield make
    for item in made:
        item.close()


# -- the scene ------------------------------------------------------------------------------


def test_start_q_points_both_grippers_down_beside_the_board():
    with ts.RingTransferScene(0) as scene:
        for name in ts.ARMS:
            position, quaternion = scene.arm(name).ee_pose()
            np.testing.assert_allclose(position, ts.START_EE_POSITION[name], atol=1e-3)
            assert quaternion_to_matrix(quaternion)[:, 2] @ [0, 0, -1] > math.cos(0.01)
            np.testing.assert_allclose(
                arm_kinematics(name).fk(ts.START_Q)[:3, 3], position, atol=1e-3
            )
            assert scene.arm(name).gripper_width() == pytest.approx(2 * ts.FINGER_OPEN, abs=1e-3)


def test_layouts_need_an_extraction_of_every_ring_and_at_least_one_hand_over():
    counts = set()
    for seed in range(100):
        layout = ts.sample_transfer_layout(np.random.default_rng(seed))
        counts.add(len(layout.colors))
        assert len(set(layout.colors)) == len(layout.colors) and set(layout.colors) <= set(
            ts.COLORS
        )
        assert layout.handovers_needed(), seed
        assert sorted(layout.ring_start.values()) == sorted(layout.start_pegs)  # one ring each
        feet = np.array([*layout.start_pegs.values(), *layout.target_pegs.values()])
        gaps = np.linalg.norm(feet[:, None] - feet[None], axis=-1) + np.eye(len(feet))
        assert gaps.min() >= 2 * ts.RING_OUTER_RADIUS + 0.04
        assert np.all((feet[:, 0] >= ts.ZONE_X[0]) & (feet[:, 0] <= ts.ZONE_X[1]))
        assert np.all((np.abs(feet[:, 1]) >= ts.ZONE_Y[0]) & (np.abs(feet[:, 1]) <= ts.ZONE_Y[1]))
    assert counts == {2, 3, 4}


def test_rings_start_threaded_on_their_grey_pegs():
    with ts.RingTransferScene(5) as scene:
        scene.step(120)
        truth = scene.ground_truth()
        for ring in truth["rings"]:
            assert ring["on_peg"] == scene.layout.ring_start[ring["color"]]
            assert not ring["on_target"] and ring["in_gripper"] is None
        grey = [p for p in truth["pegs"] if p["color"] == ts.START_COLOR]
        assert len(grey) == len(truth["rings"]) and all(p["height"] < 0.045 for p in grey)


def test_opening_lets_go_of_what_holds_the_fingers_wider_than_the_opening():
    # Seed 1723, move (traced at 2c8cc8a): a ring wedged 3.8 cm across a closed hand that
    # opens to 3.2 cm; "open" squeezed it again, and the retreat lifted it off its peg.
    with ts.RingTransferScene(0) as scene:
        arm, client = scene.arm("left"), scene.client
        arm.reset_fingers(0.0195)  # the pads 0.5 mm off the ball: it cannot fall first
        position, quaternion = arm.ee_pose()
        sphere = client.createCollisionShape(pybullet.GEOM_SPHERE, radius=0.019)
        ball = client.createMultiBody(ts.RING_MASS, sphere, -1, position, quaternion)
        arm.close_gripper()
        scene.step(120)
        assert arm.pinches(ball) and arm.gripper_width() == pytest.approx(0.038, abs=0.002)
        arm.open_gripper()
        scene.step(120)
        assert not arm.pinches(ball)
        assert client.getBasePositionAndOrientation(ball)[0][2] < position[2] - 0.1  # it fell
        assert arm.gripper_width() == pytest.approx(2 * ts.FINGER_OPEN, abs=1e-3)  # and back


def _trace(scene: ts.RingTransferScene) -> np.ndarray:
    joints = [
        s[:2]
        for arm in scene.arms.values()
        for s in scene.client.getJointStates(arm.body, range(12))
    ]
    rings = [
        np.concatenate(
            [*scene.client.getBasePositionAndOrientation(r), *scene.client.getBaseVelocity(r)]
        )
        for r in scene.rings.values()
    ]
    return np.concatenate([np.ravel(joints), np.ravel(rings)])


def _swing(scene: ts.RingTransferScene, k: int, phase: float = 0.0) -> None:
    """Both arms swinging, their hands closing and opening; a ring tossed at the start."""
    if k == 0:
        ring = next(iter(scene.rings.values()))
        xy = scene.client.getBasePositionAndOrientation(ring)[0][:2]
        scene.client.resetBasePositionAndOrientation(
            ring, (*xy, 0.12), pybullet.getQuaternionFromEuler((0.6, 0.3, phase))
        )
        scene.client.resetBaseVelocity(ring, (0.1, -0.2, 0.5), (3.0, 1.0, 2.0))
    for i, arm in enumerate(scene.arms.values()):
        wave = math.sin(2 * math.pi * k / 300 + phase + i)
        arm.set_arm_targets(ts.START_Q + np.array([0.4, 0.3, 0.0, 0.3, 0.0, -0.2, 0.3]) * wave)
        if k == 100:
            arm.close_gripper()
        if k == 220:
            arm.open_gripper()


def test_same_seed_same_physics_at_every_step_and_scenes_do_not_interfere():
    with ts.RingTransferScene(3) as a, ts.RingTransferScene(3) as b, ts.RingTransferScene(4) as c:
        assert a.ground_truth() == b.ground_truth() != c.ground_truth()
        moved = []
        for k in range(300):
            _swing(c, k, phase=1.0)  # another world stepping in between
            c.step(2)
            _swing(a, k)
            _swing(b, k)
            a.step()
            b.step()
            np.testing.assert_array_equal(_trace(a), _trace(b), err_msg=f"step {k}")
            moved.append(_trace(a))
        moved = np.array(moved)
        assert np.ptp(moved[:, 0]) > 0.5  # the first arm's first joint swung
        assert np.ptp(moved[:, -13 * len(a.rings) + 2]) > 0.05  # the tossed ring fell


def test_a_frame_is_the_whole_scene_s_frame_pixel_for_pixel():
    # ``render`` draws the board and pegs once and the moving bodies every frame; the twin
    # scene is drawn whole by TinyRenderer at the same states: arms swinging over the board,
    # hands closing, a ring tossed into the air
    with ts.RingTransferScene(5) as composed, ts.RingTransferScene(5) as whole:
        frames = []
        for k in range(120):
            for scene in (composed, whole):
                _swing(scene, k)
                scene.step(2)
            if k % 20 == 0:
                frame, reference = composed.render(), ts.CAMERA.render(whole.client)
                np.testing.assert_array_equal(frame.rgb, reference.rgb, err_msg=f"step {k}")
                np.testing.assert_array_equal(frame.depth, reference.depth, err_msg=f"step {k}")
                frames.append(frame)
        assert np.isfinite(frames[0].depth).mean() > 0.5  # the board fills the view
        assert np.any(frames[0].rgb != frames[-1].rgb)  # and the arms moved in it


# -- each arm's workspace and perception ----------------------------------------------------


def test_each_arm_reaches_its_own_side_and_both_reach_the_centre():
    reach = ReachModel()
    for seed in (0, 1, 2):
        with ts.RingTransferScene(seed) as scene:
            truth = scene.ground_truth()
        for peg in truth["pegs"]:
            side = [ts.side_of(peg["position"])]
            assert reach.peg(peg["position"], peg["height"]) == side
            # a ring threaded on it (on its target, at the end) stays in the workspace
            assert reach.ring([*peg["position"][:2], ts.RING_TUBE_RADIUS]) == side
        for ring in truth["rings"]:
            assert reach.ring(ring["position"]) == [ts.side_of(ring["position"])]
    assert reach.point(np.array(ts.HANDOVER_POINT[:2])) == list(ts.ARMS)
    assert reach.point(np.array([0.5, 0.6])) == []  # beyond the board: nobody


def test_reach_of_a_place_does_not_depend_on_what_was_asked_before():
    # An evaluation's worker keeps one ReachModel for all its episodes: the answer for a
    # place must be the same whether it is the first question or follows any other. Along
    # 2 cm crossing the left arm's workspace edge, millimetre by millimetre, a model asked
    # in turn answers as a model asked only that place.
    asked_in_turn = ReachModel()
    answers = []
    for y in np.linspace(-0.16, -0.14, 21):
        xy = np.array([0.5, y])
        alone = ReachModel(asked_in_turn.kinematics).point(xy)
        assert asked_in_turn.point(xy) == alone, f"y = {y:.3f}"
        answers.append(tuple(alone))
    assert set(answers) == {("right",), ("left", "right")}  # the line crosses the edge


def test_perception_finds_rings_grey_and_colored_pegs_and_which_peg_each_ring_is_on():
    result = accuracy(range(6))
    assert result["rings"]["found"] == result["rings"]["total"] > 0
    assert result["pegs"]["found"] == result["pegs"]["total"]
    assert result["on_peg"]["correct"] == result["on_peg"]["total"] == result["rings"]["total"]
    assert result["rings"]["max_mm"] < 3.0 and result["pegs"]["max_mm"] < 3.0
    assert result["diagnostics"] == 0


def test_a_ring_lying_below_the_hand_is_not_tracked_as_in_it():
    # The tracking gate holds a whole 13.6-cm ring pinched at its rim, so it also holds a
    # ring that fell and lies right below the hand (seed 300's hand-over). A ring in the
    # hand has its rim between the fingers, not on the board far below them.
    with ts.RingTransferScene(0) as scene:
        color = scene.layout.colors[0]
        centre = np.array([0.5, 0.0, ts.RING_TUBE_RADIUS])
        scene.client.resetBasePositionAndOrientation(
            scene.rings[color], centre.tolist(), (0.0, 0.0, 0.0, 1.0)
        )
        scene.step(24)
        frame = scene.render()
    rim = centre + np.array([ts.RING_RADIUS, 0.0, 0.0])

    def tracked(config, hand):
        robot = {"ee_at_start": False, "gripper": "closed", "ee_position": hand}
        return Perceiver(config).perceive(frame, robot, carried=color).tracking.tracked

    above = rim + np.array([0.0, 0.0, 0.12])
    config = perception_config()
    assert tracked(config, rim) is True
    assert tracked(dataclasses.replace(config, tracking_lying_height=None), above) is True
    assert tracked(config, above) is False


def test_the_rim_of_a_tilted_ring_rises_on_one_side_and_falls_on_the_other():
    tilt = math.radians(9.4)  # seed 301's ring, propped on a grey peg
    axis = np.array([0.0, -math.sin(tilt), math.cos(tilt)])  # tilted about x, up towards +y
    assert rim_rise(np.array([0.0, 1.0]), axis) == pytest.approx(math.sin(tilt))
    assert rim_rise(np.array([0.0, -1.0]), axis) == pytest.approx(-math.sin(tilt))
    assert rim_rise(np.array([1.0, 0.0]), axis) == pytest.approx(0.0, abs=1e-12)
    assert rim_rise(np.array([0.6, 0.8]), np.array([0.0, 0.0, 1.0])) == 0.0  # lying flat


def test_the_observation_has_the_task_s_shape(harness):
    h = harness(1)
    observation = h.observation
    assert observation["task"] == "ring_transfer"
    assert [a["name"] for a in observation["arms"]] == list(ts.ARMS)
    assert all(a["at_start"] and a["gripper"] == "open" for a in observation["arms"])
    grey = [p for p in observation["pegs"] if p["color"] == ts.START_COLOR]
    assert len(grey) == len(observation["rings"])
    ids = {p["id"] for p in observation["pegs"]}
    for ring in observation["rings"]:
        assert ring["on_peg"] in ids and ring["on_peg"].startswith(ts.START_COLOR)
        assert ring["reach"] == [ts.side_of(ring["position"])]
    assert observation["tracking"] is None and observation["last_action"] is None
    assert observation["handover_point"] == list(ts.HANDOVER_POINT)


# -- the primitives -------------------------------------------------------------------------


def test_an_extraction_a_hand_over_then_the_receiver_threads_the_ring_on_its_peg(harness):
    h = harness(0)
    color = h.scene.layout.handovers_needed()[0]
    giver = h.ring(color)["reach"][0]
    receiver = _other(giver)
    start_peg = h.ring(color)["on_peg"]
    assert h.peg(color)["reach"] == [receiver]
    assert h.grasp(giver, color) == "done"
    assert _truth(h.scene, color)["in_gripper"] == giver
    # the extraction lifts the ring off its grey peg
    assert h.extract(giver, color) == "done"
    truth = _truth(h.scene, color)
    assert truth["on_peg"] is None and truth["in_gripper"] == giver
    bottom = truth["position"][2] - ts.RING_TUBE_RADIUS
    assert bottom > ts.START_PEG_HEIGHT + EXTRACT_MARGIN / 2
    assert h.ring(color)["on_peg"] is None  # perception agrees
    assert h.peg(start_peg)["color"] == ts.START_COLOR
    assert h.hand_over(giver, color) == "done"
    truth = _truth(h.scene, color)
    assert truth["in_gripper"] == receiver and h.scene.held_ring(giver) is None
    arms = {a["name"]: a for a in h.observation["arms"]}
    assert arms[giver]["gripper"] == "open" and arms[giver]["at_start"]
    assert arms[receiver]["gripper"] == "closed"
    # tracking saw the ring in a hand all along the hand-over
    during = [o for o in h.observations if o["last_action"]["name"] == "handover"]
    assert during and all(o["tracking"] for o in during if o["last_action"]["status"] == "running")
    assert h.carry(receiver, color) == "done"
    h.scene.step(240)
    truth = _truth(h.scene, color)
    assert truth["on_target"] and truth["in_gripper"] is None
    assert h.executor.predicted_contacts().get(f"{receiver}:other_arm", 0) == 0
    # the task's rules accept what the plant saw on the way, and would have kept each
    # running action going (the decision the service gives the worker), this ring first
    backend = create_backend("asp")
    try:
        kept = []
        for observation in h.observations[::4]:
            last = observation["last_action"]
            seen = [r["color"] for r in observation["rings"]]
            order = [color, *(c for c in seen if c != color)]
            given = Observation.from_json({**observation, "sequence": order}, task="ring_transfer")
            decision = backend.decide(given)
            if last["status"] == "running":
                kept.append((decision.action, decision.arm) == (last["name"], last["arm"]))
        assert kept and all(kept), kept
    finally:
        backend.close()


def test_the_giver_lets_go_with_its_fingers_free_to_open_as_wide_as_they_go(harness, monkeypatch):
    # Seeds 1910 and 2033 (traced at 87082fe): the ring turned in the giver's pinch while
    # the receiver came, the giver's open inner finger, 8 mm from the tube, pressed on it,
    # and the withdraw dragged the ring out of the receiver's hand and hung it on the
    # giver's. Opened wide, a finger the ring presses on goes on opening; one that touches
    # nothing comes back to the usual opening at once (this hand-over's fingers do).
    h = harness(0)
    color = h.scene.layout.handovers_needed()[0]
    giver = h.ring(color)["reach"][0]
    assert h.grasp(giver, color) == "done" and h.extract(giver, color) == "done"
    hand, opened = h.scene.arm(giver), []
    open_gripper = hand.open_gripper

    def recorded(wide=False):
        opened.append(wide)
        open_gripper(wide)

    monkeypatch.setattr(hand, "open_gripper", recorded)
    assert h.hand_over(giver, color) == "done"
    assert opened == [True]
    assert hand.gripper_width() == pytest.approx(2 * ts.FINGER_OPEN, abs=1e-3)
    assert _truth(h.scene, color)["in_gripper"] == _other(giver)


def _ring_yaw(scene: ts.RingTransferScene, color: str) -> float:
    """Degrees about the vertical of an upright ring's normal (ground truth)."""
    _, quaternion = scene.client.getBasePositionAndOrientation(scene.rings[color])
    normal = quaternion_to_matrix(quaternion)[:, 2]
    normal = normal if normal[0] >= 0.0 else -normal
    return math.degrees(math.atan2(normal[1], normal[0]))


@pytest.mark.xfail(
    strict=True,
    reason="known: a rim pinch with friction anchors lets an upright ring turn now and then "
    "(35.8 degrees here); without anchors a ring laid flat sags in the receiver's pinch",
)
def test_a_presented_ring_holds_still_in_the_giver_s_pinch(harness):
    # Seed 1001's first hand-over: the red ring turns 35 degrees about the pinched tube
    # while the receiver comes, touched by nothing else, and the receiving hand closes on
    # nothing (the hand-over then sets the ring down). See the README, "ring_transfer in
    # simulation", on friction anchors.
    h = harness(1001)
    color = "red"
    giver = h.ring(color)["reach"][0]
    assert h.grasp(giver, color) == "done" and h.extract(giver, color) == "done"
    run = h.plant.execute(h.handover_decision(giver, color))
    yaws = []
    while run.status == "running" and run.phase != "reach_in":
        run.advance(CONTROL_STEPS)
        h.observation = h.plant.observe(run.last_action())
        if run.phase == "receive":
            yaws.append(_ring_yaw(h.scene, color))
    assert run.phase == "reach_in" and len(yaws) > 10  # 1 s or more of the receiver coming
    turned = max(abs(yaw - yaws[0]) for yaw in yaws)
    assert turned < 3.0, f"the ring turned {turned:.1f} degrees in the pinch"


def _no_receiving_pose(h: Harness, receiver: str, monkeypatch) -> None:
    receiving = h.executor.motion[receiver]
    nowhere = IKResult(q=receiving.q, success=False, error=math.inf, iterations=0)
    monkeypatch.setattr(receiving, "plan", lambda position, rotation: nowhere)


def _receiver_aims_above_the_ring(h: Harness, receiver: str, monkeypatch) -> None:
    seen = h.executor._opposite_rim

    def above(*args):  # the rim as seen, 10 cm higher: the hand closes on nothing
        rim = seen(*args)
        return None if rim is None else (rim[0] + np.array([0.0, 0.0, 0.10]), rim[1])

    monkeypatch.setattr(h.executor, "_opposite_rim", above)


def _rim_seen_at_the_giver_s_fingers(h: Harness, receiver: str, monkeypatch) -> None:
    seen = h.executor._opposite_rim

    def beside(color, held_at, planned):  # a ring turned in the pinch (seed 1613)
        rim = seen(color, held_at, planned)
        return None if rim is None else (np.asarray(held_at, dtype=float), rim[1])

    monkeypatch.setattr(h.executor, "_opposite_rim", beside)


@pytest.mark.parametrize(
    "failure", [_no_receiving_pose, _receiver_aims_above_the_ring, _rim_seen_at_the_giver_s_fingers]
)
def test_a_hand_over_that_cannot_receive_sets_the_ring_down_where_both_arms_reach(
    harness, monkeypatch, failure
):
    h = harness(0)
    color = h.scene.layout.handovers_needed()[0]
    giver = h.ring(color)["reach"][0]
    assert h.grasp(giver, color) == "done" and h.extract(giver, color) == "done"
    failure(h, _other(giver), monkeypatch)
    assert h.hand_over(giver, color) == "failed"
    # the receiving hand never went where it touches the other arm
    assert h.executor.predicted_contacts().get(f"{_other(giver)}:other_arm", 0) == 0
    _set_down_for_a_fresh_grasp(h, color)


def test_a_set_down_shows_the_rules_no_ring_let_go_until_the_hand_is_clear(harness, monkeypatch):
    # Seed 2077, drop (traced at ae08b31): the rules' drop (Q6) saw the ring let go while the
    # set-down ran and stopped the hand at the board, the ring still on its finger and too
    # low to be seen hanging; three grasps closed on nothing.
    h = harness(0)
    color, giver, receiver = _extracted_for_its_hand_over(h)
    _no_receiving_pose(h, receiver, monkeypatch)
    assert h.hand_over(giver, color) == "failed"
    running = [
        o
        for o in h.observations
        if o["last_action"]["name"] == "handover" and o["last_action"]["status"] == "running"
    ]
    assert running and all(o["tracking"] for o in running)
    assert h.executor.motion[giver].pose()[0][2] > STAGING_HEIGHT  # withdrawn from the ring
    _set_down_for_a_fresh_grasp(h, color)


def _set_down_for_a_fresh_grasp(h: Harness, color: str) -> None:
    """The ring lies flat on the board at the hand-over point, tracked by no hand, and the
    rules take it from there: Q6 opens every hand (then Q2 grasps it afresh)."""
    h.scene.step(240)
    truth = _truth(h.scene, color)
    assert truth["in_gripper"] is None and truth["on_peg"] is None
    assert np.linalg.norm(np.subtract(truth["position"][:2], ts.HANDOVER_POINT[:2])) < 0.02
    assert truth["position"][2] < 2 * ts.RING_TUBE_RADIUS  # lying flat on the board
    h.observation = h.plant.observe(h.observations[-1]["last_action"])
    assert h.observation["tracking"] is False and h.ring(color)["reach"] == list(ts.ARMS)
    backend = create_backend("asp")
    try:
        order = [color, *(r["color"] for r in h.observation["rings"] if r["color"] != color)]
        given = Observation.from_json({**h.observation, "sequence": order}, task="ring_transfer")
        decision = backend.decide(given)
        assert (decision.action, decision.rule) == ("drop", "Q6")
    finally:
        backend.close()


def test_a_carry_with_no_threading_pose_sets_the_ring_down_where_both_arms_reach(
    harness, monkeypatch
):
    # Seed 1902, move (traced at 7afeb68): after its hand-over the ring hung far off level
    # in the receiver's pinch, no threading pose over its peg was collision-free, and three
    # carries failed the same way before the retry budget held the episode.
    h = harness(0)
    color = h.scene.layout.handovers_needed()[0]
    giver = h.ring(color)["reach"][0]
    assert h.grasp(giver, color) == "done" and h.extract(giver, color) == "done"
    assert h.hand_over(giver, color) == "done"
    monkeypatch.setattr(h.executor, "_thread_shift", lambda *args: None)
    assert h.carry(_other(giver), color) == "failed"
    _set_down_for_a_fresh_grasp(h, color)


def _turn_in_the_pinch(h: Harness, arm: str, color: str, angle: float) -> None:
    """Turn the ring held by ``arm`` by ``angle`` (radians) about the pinched tube, as a
    rim pinch lets it turn now and then, and let the pinch settle."""
    client, ring = h.scene.client, h.scene.rings[color]
    centre, quaternion = (np.asarray(v) for v in client.getBasePositionAndOrientation(ring))
    normal = quaternion_to_matrix(quaternion)[:, 2]
    radial = np.asarray(h.scene.arm(arm).ee_pose()[0]) - centre
    radial -= (radial @ normal) * normal
    radial /= np.linalg.norm(radial)
    tube = centre + ts.RING_RADIUS * radial  # the pinched point of the centreline
    turn = Rotation.from_rotvec(angle * np.cross(normal, radial))
    client.resetBasePositionAndOrientation(
        ring, tube + turn.apply(centre - tube), (turn * Rotation.from_quat(quaternion)).as_quat()
    )
    h.scene.step(CONTROL_STEPS)
    h.observation = h.plant.observe(None)
    assert _truth(h.scene, color)["in_gripper"] == arm


def test_a_ring_turned_in_the_giver_s_pinch_is_set_down_off_the_hand(harness, monkeypatch):
    # Seed 1804, move (traced at 3175590): after a missed hand-over the giver set the yellow
    # ring down turned 70 degrees in its pinch. Lowered as if it lay flat, its low rim was
    # pressed into the board and out of the fingers, the hand slid into its hole, and the
    # ring rode up on the hand like a bracelet until the re-grasps threw it off the board.
    h = harness(0)
    color = h.scene.layout.handovers_needed()[0]
    giver = h.ring(color)["reach"][0]
    assert h.grasp(giver, color) == "done" and h.extract(giver, color) == "done"
    _no_receiving_pose(h, _other(giver), monkeypatch)
    # brought higher than usual over the hand-over point, where it has room to turn
    monkeypatch.setattr(transfer_executor, "STAGING_HEIGHT", 0.13)
    run = h.plant.execute(h.handover_decision(giver, color))
    while not (run.phase == "bring" and run.progress > 0.95):
        run.advance(CONTROL_STEPS)
        h.observation = h.plant.observe(run.last_action())
    _turn_in_the_pinch(h, giver, color, math.radians(-65))  # its far side down
    while run.status == "running":
        run.advance(CONTROL_STEPS)
        h.observation = h.plant.observe(run.last_action())
    assert run.status == "failed"
    h.scene.step(240)
    truth = _truth(h.scene, color)
    assert truth["in_gripper"] is None and truth["position"][2] < 2 * ts.RING_TUBE_RADIUS
    assert not h.scene.client.getContactPoints(h.scene.rings[color], h.scene.arm(giver).body)


def _hang_from_the_giver_s_open_hand(h: Harness) -> tuple[str, str]:
    """Present a ring for its hand-over and open the giver's hand: the upright ring stays
    hooked on the open inner finger, through its hole. Returns the ring and the giver."""
    color = h.scene.layout.handovers_needed()[0]
    giver = h.ring(color)["reach"][0]
    assert h.grasp(giver, color) == "done" and h.extract(giver, color) == "done"
    run = h.plant.execute(h.handover_decision(giver, color))
    while run.status == "running" and run.phase != "look":
        run.advance(CONTROL_STEPS)
        h.observation = h.plant.observe(run.last_action())
    h.scene.arm(giver).open_gripper()
    h.scene.step(10 * CONTROL_STEPS)
    h.observation = h.plant.observe(run.last_action())
    truth = _truth(h.scene, color)
    assert truth["in_gripper"] is None and truth["position"][2] > 0.1  # it hangs
    return color, giver


def _lies_where_an_arm_grasps_it(h: Harness, color: str) -> None:
    h.scene.step(240)
    truth = _truth(h.scene, color)
    assert truth["in_gripper"] is None and truth["position"][2] < 2 * ts.RING_TUBE_RADIUS
    assert h.reach.point(np.array(truth["position"][:2]))


@pytest.mark.parametrize("unhook", [True, False])
def test_a_drop_lays_a_ring_hanging_from_an_open_hand_on_the_board(harness, monkeypatch, unhook):
    # Seed 1402 (traced at d6be2a4): the receiver missed, and the giver's withdraw took the
    # ring along on its open fingers; carried to start after Q6's drop, it was flung off
    # the board by the re-grasps. The drop finds it hanging and lays it on the board.
    h = harness(0)
    color, giver = _hang_from_the_giver_s_open_hand(h)
    if not unhook:
        monkeypatch.setattr(h.executor, "_hooked_on", lambda color: None)
    assert h.drive(transfer_decision("drop", arm=giver, ring=color, rule="Q6")) == "done"
    if unhook:
        _lies_where_an_arm_grasps_it(h, color)
    else:
        h.scene.step(240)
        assert _truth(h.scene, color)["position"][2] > 0.1  # still hanging


def test_a_hand_over_sets_down_a_ring_hanging_from_the_giver_s_open_hand(harness, monkeypatch):
    # Seed 1503 (traced at 2ed98be): the receiver missed, the giver's fingers lost the
    # ring, and it stayed jammed against the giver's hand body, where the fingers' contact
    # check does not see it; the set-down saw an empty hand and skipped, and three retries
    # found no receiving pose (`hold`). A hand-over with no receiving pose sets down a ring
    # the camera sees hanging from the giver as one it holds.
    h = harness(0)
    color, giver = _hang_from_the_giver_s_open_hand(h)
    monkeypatch.setattr(transfer_executor, "holds_something", lambda hand: False)
    _no_receiving_pose(h, _other(giver), monkeypatch)
    assert h.hand_over(giver, color) == "failed"
    _lies_where_an_arm_grasps_it(h, color)


# -- faults ---------------------------------------------------------------------------------


def test_drop_during_a_carry_is_a_physical_slip_that_tracking_sees(harness):
    h = harness(0, fault="drop", drop_during="carry_and_leave")
    # the first carry, as soon as the ring is away from the pegs: over the centre strip,
    # where the test lays the ring (a ring dropped during a hand-over lies there)
    h.faults.occurrence, h.faults.fraction = 0, 0.0
    color = h.scene.layout.handovers_needed()[0]
    h.scene.client.resetBasePositionAndOrientation(
        h.scene.rings[color], (0.5, 0.0, ts.RING_TUBE_RADIUS), (0.0, 0.0, 0.0, 1.0)
    )
    h.observation = h.plant.observe(None)
    assert h.ring(color)["reach"] == list(ts.ARMS) and h.ring(color)["on_peg"] is None
    arm = h.peg(color)["reach"][0]
    assert h.grasp(arm, color) == "done"
    status = h.carry(arm, color, stop=lambda o: o["tracking"] is False)
    assert status == "stopped" and h.faults.injected["ring"] == color
    assert h.observation["last_action"]["status"] == "running"  # mid-carry, not released
    assert h.scene.arm(arm).gripper_state() == "closed"  # the command stayed closed
    h.scene.step(240)
    truth = _truth(h.scene, color)
    assert truth["in_gripper"] is None and truth["position"][2] < 2 * ts.RING_TUBE_RADIUS
    assert truth["on_peg"] is None
    assert h.reach.point(np.array(truth["position"][:2]))  # someone can grasp it again


def test_drop_during_a_hand_over_lands_where_an_arm_reaches(harness):
    h = harness(2, fault="drop", drop_during="handover")
    h.faults.occurrence = 0
    color = h.scene.layout.handovers_needed()[0]
    giver = h.ring(color)["reach"][0]
    assert h.grasp(giver, color) == "done" and h.extract(giver, color) == "done"
    status = h.hand_over(giver, color, stop=lambda o: o["tracking"] is False)
    assert status == "stopped" and h.faults.injected["during"] == "handover"
    h.drive(transfer_decision("drop", arm=giver, ring=color, rule="Q6"))
    h.scene.step(240)
    truth = _truth(h.scene, color)
    assert truth["in_gripper"] is None and truth["on_peg"] is None
    h.observation = h.plant.observe(None)
    reach = h.ring(color)["reach"]
    assert reach and set(reach) == set(h.reach.point(np.array(truth["position"][:2])))


def test_a_ring_moved_during_its_approach_is_grasped_where_it_lies_now(harness):
    h = harness(1, fault="move")
    h.faults.occurrence = 0
    color = h.scene.layout.colors[0]
    arm = h.ring(color)["reach"][0]
    assert h.grasp(arm, color) == "done"
    moved = h.faults.injected
    assert moved["ring"] == color and np.linalg.norm(np.subtract(moved["to"], moved["from"])) > 0.05
    truth = _truth(h.scene, color)
    assert truth["in_gripper"] == arm
    assert np.linalg.norm(np.subtract(truth["position"][:2], moved["to"])) < 0.02
    assert h.ring(color)["on_peg"] is None  # it lies free now: no extraction needed


def test_a_ring_moved_beside_a_tall_peg_is_approached_with_the_hand_clear_of_it(harness):
    # Seed 1731, move (traced at 2c8cc8a): the red ring was moved beside the tall yellow
    # peg; the hand kept its first grasp rotation until the descent, its side on the peg
    # (22 commanded configurations touching it), and pybullet threw the ring off the board.
    h = harness(1731, fault="move")
    assert h.grasp("right", "red") == "done"
    assert h.faults.injected["ring"] == "red"
    assert h.executor.predicted_contacts() == {}
    assert _truth(h.scene, "red")["in_gripper"] == "right"


def test_a_new_wrist_orientation_is_turned_to_from_where_the_wrist_is(harness, monkeypatch):
    # a moved ring's grasp rotation arrives mid-approach: the wrist turns on, never jumps
    h = harness(0)
    motion = h.executor.motion["left"]
    start, rotation = motion.pose()
    goal = start + np.array([0.0, -0.15, -0.15])
    turned = rotation @ Rotation.from_euler("z", 0.5).as_matrix()  # 0.5 rad of yaw
    halfway = [None]

    def pose_of():
        return goal, rotation if halfway[0] is None else turned

    commanded = []
    command = motion.command
    monkeypatch.setattr(motion, "command", lambda p, r: (commanded.append(r), command(p, r)))
    run = dataclasses.make_dataclass("Run", [("phase", str, ""), ("progress", float, 0.0)])()
    trajectory = transfer_executor.ArmTrajectory("move_and_grasp", None, 0.0, arm="left")
    gesture = h.executor.gestures["move_and_grasp"]
    for _ in motion.dmp(run, gesture, "approach", pose_of, [], trajectory):
        h.scene.step()
        if halfway[0] is None and run.progress > 0.5:
            halfway[0] = len(commanded)
    steps = [transfer_executor.rotation_angle(a, b) for a, b in itertools.pairwise(commanded)]
    assert halfway[0] is not None and max(steps) < 0.02
    assert transfer_executor.rotation_angle(commanded[-1], turned) < 1e-3


@pytest.mark.parametrize(
    "step, miss, followed",
    [
        (0.5, 0.0, False),  # stretched at its workspace's edge, IK can flip (seed 1996)
        (0.5 * transfer_executor.IK_JUMP, 0.0, True),
        (0.01, 2 * transfer_executor.IK_MISS, False),  # at a joint limit (seed 1902)
        (0.01, 0.5 * transfer_executor.IK_MISS, True),
    ],
)
def test_an_ik_solution_that_jumps_or_misses_its_goal_is_not_followed(
    harness, monkeypatch, step, miss, followed
):
    h = harness(0)
    motion = h.executor.motion["right"]
    position, rotation = motion.pose()
    before = motion.q.copy()
    solve = motion.kinematics.ik

    def ik(target, orientation, q0):
        found = solve(target, orientation, q0=q0)
        moved = found.q + np.array([0, 0, step, 0, 0, 0, 0])
        return dataclasses.replace(found, q=moved, error=found.error + miss)

    monkeypatch.setattr(motion.kinematics, "ik", ik)
    motion.command(position, rotation)
    if followed:
        assert abs(motion.q[2] - before[2] - step) < 5e-3
    else:
        assert np.array_equal(motion.q, before)


def test_a_line_is_reached_only_if_every_point_on_it_has_an_exact_ik_solution(harness):
    h = harness(0)
    motion = h.executor.motion["left"]
    position, rotation = motion.pose()
    assert motion.line_reaches(position - np.array([0.0, 0.0, 0.05]), rotation)
    assert not motion.line_reaches(position + np.array([0.0, 0.0, 3.0]), rotation)


def _extracted_for_its_hand_over(h: Harness) -> tuple[str, str, str]:
    """Grasp and extract the first ring that needs a hand-over; returns the ring, the giver
    and the receiver."""
    color = h.scene.layout.handovers_needed()[0]
    giver = h.ring(color)["reach"][0]
    assert h.grasp(giver, color) == "done" and h.extract(giver, color) == "done"
    return color, giver, _other(giver)


def test_a_received_ring_is_turned_flat_the_other_way_round_if_the_wrist_must(harness, monkeypatch):
    # Seed 1902, move (traced at 7afeb68): the receiver's wrist met its joint limit while it
    # turned the ring flat, and the IK that followed drove the hand into the board.
    h = harness(0)
    color, giver, receiver = _extracted_for_its_hand_over(h)
    taking = h.executor.motion[receiver]
    asked, turned_to = [], []
    line = taking.line

    def first_way_refused(goal, rotation):
        asked.append(rotation)
        return len(asked) > 1

    def recorded(run, phase, goal, orientation=None, trajectory=None):
        if run.phase == "turn":
            turned_to.append(orientation)
        return line(run, phase, goal, orientation, trajectory)

    monkeypatch.setattr(taking, "line_reaches", first_way_refused)
    monkeypatch.setattr(taking, "line", recorded)
    assert h.hand_over(giver, color) == "done"
    assert len(asked) == 2 and np.allclose(asked[1][:, 1], -asked[0][:, 1])
    assert np.allclose(asked[1][:, 2], [0.0, 0.0, -1.0])  # both flat, fingers the other way
    assert len(turned_to) == 1 and turned_to[0] is asked[1]
    assert _truth(h.scene, color)["in_gripper"] == receiver


def test_a_received_ring_no_line_turns_flat_is_turned_by_a_joint_motion(harness, monkeypatch):
    # seed 1902, move: at the receiver's pose neither way round of a straight turn was open
    h = harness(0)
    color, giver, receiver = _extracted_for_its_hand_over(h)
    taking = h.executor.motion[receiver]
    monkeypatch.setattr(taking, "line_reaches", lambda goal, rotation: False)
    assert h.hand_over(giver, color) == "done"
    _, rotation = taking.pose()
    assert rotation[:, 2] @ np.array([0.0, 0.0, -1.0]) > 0.99  # the hand points down
    truth = _truth(h.scene, color)
    normal = quaternion_to_matrix(truth["orientation"])[:, 2]
    assert truth["in_gripper"] == receiver and abs(normal[2]) > 0.9  # the ring lies flat
    assert h.carry(receiver, color) == "done"
    h.scene.step(240)
    assert _truth(h.scene, color)["on_target"]


@pytest.mark.parametrize("turns", [False, True])
def test_a_grasp_the_wrist_cannot_turn_to_along_the_way_starts_from_start(
    harness, monkeypatch, turns
):
    # Seed 2014, none (traced at e2f6e67): the giver's hand, left facing the centre after a
    # failed hand-over, could not turn down along the approach: its wrist at a joint limit,
    # the arm held still, and three grasps closed on nothing.
    h = harness(3)
    color = h.observation["rings"][0]["color"]
    arm = h.ring(color)["reach"][0]
    motion = h.executor.motion[arm]
    facing = transfer_executor.facing_rotation(np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    side = 1.0 if arm == "left" else -1.0
    away = arm_kinematics(arm).sample_ik([0.45, 0.15 * side, 0.2], facing, q_prev=ts.START_Q)
    assert away.success
    h.scene.reset_arm(arm, away.q)
    motion.sync()
    h.observation = h.plant.observe(None)
    checked, risen = [], []
    rise = motion.rise_to_start

    def line_reaches(goal, rotation):
        checked.append(rotation[:, 2] @ np.array([0.0, 0.0, -1.0]))
        return turns

    def recorded():
        risen.append(motion.pose()[1][:, 2] @ np.array([1.0, 0.0, 0.0]))
        return rise()

    monkeypatch.setattr(motion, "line_reaches", line_reaches)
    monkeypatch.setattr(motion, "rise_to_start", recorded)
    assert h.grasp(arm, color) == "done"
    assert len(checked) == 1 and checked[0] > 0.99  # towards the grasp, pointing down
    if turns:
        assert risen == []
    else:  # it rose to start from its hand facing +x
        assert len(risen) == 1 and risen[0] > 0.99
    assert _truth(h.scene, color)["in_gripper"] == arm


def test_an_arm_in_the_parked_arm_s_way_goes_to_start_first(harness, monkeypatch):
    # Seed 2033, none (traced at e9d95ea): Q2 chose the right arm while it rose to start,
    # and parking the left arm sent its hand through the right one's; the ring was flung
    # off the board.
    h = harness(3)
    kinematics = {name: arm_kinematics(name) for name in ts.ARMS}
    for name, position in (("left", [0.62, 0.04, 0.15]), ("right", [0.6, -0.12, 0.3])):
        h.scene.reset_arm(name, kinematics[name].sample_ik(position, q_prev=ts.START_Q).q)
        h.executor.motion[name].sync()
    h.observation = h.plant.observe(None)
    left, right = h.executor.motion["left"], h.executor.motion["right"]
    assert not arms_collide(kinematics["left"], left.q, kinematics["right"], right.q)
    assert not left.rises_to_start_clear() and right.rises_to_start_clear()
    risen = []

    def recorded(name, rise):
        def rise_to_start():
            risen.append(name)
            return rise()

        return rise_to_start

    for name, motion in h.executor.motion.items():
        monkeypatch.setattr(motion, "rise_to_start", recorded(name, motion.rise_to_start))
    color = next(r["color"] for r in h.observation["rings"] if "right" in r["reach"])
    assert h.grasp("right", color) == "done"
    assert risen == ["right", "left"]
    assert "left:other_arm" not in h.executor.predicted_contacts()
    assert _truth(h.scene, color)["in_gripper"] == "right"


def test_clearing_the_view_takes_both_arms_back_to_start(harness):
    h = harness(3)
    for name, xy in (("left", (0.45, 0.2)), ("right", (0.55, -0.2))):
        q = arm_kinematics(name).sample_ik([*xy, 0.12], q_prev=ts.START_Q).q
        h.scene.reset_arm(name, q)
    h.observation = h.plant.observe(None)
    assert not any(a["at_start"] for a in h.observation["arms"])
    run = h.plant.clear_view()
    while run.status == "running":
        run.advance(CONTROL_STEPS)
    assert run.status == "done"
    assert all(a["at_start"] for a in h.plant.observe(None)["arms"])
