"""Perception against the simulated scene's ground truth, bad frames, tracking and the CLI."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json

import cv2
import numpy as np
import pytest

from knowledge.types import Observation
from perception.drawing import annotate, write_png
from perception.objects import rim_grasp_point
from perception.pipeline import Perceiver, PerceptionConfig
from sim import scene as S
from sim.scene import PegRingScene
from surgkb.cli import main

SEEDS = range(6)
IDLE = {"ee_at_start": True, "gripper": "open"}


@pytest.fixture(scope="module")
def perceived():
    """(ground truth, frame, perception) of a fresh scene per seed."""
    results = {}
    for seed in SEEDS:
        with PegRingScene(seed) as scene:
            frame = scene.render()
            robot = {**IDLE, "ee_position": scene.ee_pose()[0]}
            results[seed] = (scene.ground_truth(), frame, Perceiver().perceive(frame, robot))
    return results


def _by_color(items):
    return {item["color"]: item for item in items}


def test_every_ring_and_peg_is_found_with_its_color(perceived):
    for truth, _, perception in perceived.values():
        observation = perception.observation
        assert perception.perceived and perception.diagnostics == ()
        assert sorted(_by_color(observation["rings"])) == sorted(_by_color(truth["rings"]))
        assert sorted(_by_color(observation["pegs"])) == sorted(_by_color(truth["pegs"]))
        assert not any(ring["on_peg"] for ring in observation["rings"])
        Observation.from_json(observation)  # the reasoner accepts it as it is


def test_ring_and_peg_positions_within_5_mm_in_the_plane(perceived):
    ring_errors, peg_errors, heights = [], [], []
    for truth, _, perception in perceived.values():
        rings = _by_color(perception.observation["rings"])
        pegs = _by_color(perception.observation["pegs"])
        for ring in truth["rings"]:
            seen = np.array(rings[ring["color"]]["position"])
            ring_errors.append(np.linalg.norm(seen[:2] - np.array(ring["position"][:2])))
        for peg in truth["pegs"]:
            seen = pegs[peg["color"]]
            peg_errors.append(np.linalg.norm(np.array(seen["position"][:2]) - peg["position"][:2]))
            heights.append(seen["height"] - peg["height"])
    assert np.median(ring_errors) < 0.005 and max(ring_errors) < 0.01
    assert np.median(peg_errors) < 0.005 and max(peg_errors) < 0.01
    assert np.max(np.abs(heights)) < 0.005


def test_grasp_points_lie_on_the_rim_nearest_the_base_x_axis(perceived):
    for truth, _, perception in perceived.values():
        rings = _by_color(perception.observation["rings"])
        for ring in truth["rings"]:
            grasp = np.array(rings[ring["color"]]["grasp_point"])
            center = np.array(ring["position"])
            # on the true centreline circle: S.RING_RADIUS from the centre, in its plane
            assert abs(np.linalg.norm(grasp[:2] - center[:2]) - S.RING_RADIUS) < 0.003
            assert abs(grasp[2] - center[2]) < 0.003
            expected = rim_grasp_point(center, np.array([0.0, 0.0, 1.0]), S.RING_RADIUS)
            assert np.linalg.norm(grasp - expected) < 0.006


def test_perception_is_deterministic_and_pegs_are_cached(perceived):
    _, frame, first = perceived[0]
    perceiver = Perceiver()
    robot = {**IDLE, "ee_position": np.array(S.START_EE_POSITION)}
    again = perceiver.perceive(frame, robot)
    assert again.observation == first.observation
    assert any(c.kind == "peg" for c in again.clusters)
    cached = perceiver.perceive(frame, robot)
    assert cached.observation == first.observation
    assert not any(c.kind == "peg" for c in cached.clusters)  # located once, not again
    perceiver.reset()
    assert perceiver.pegs == ()


def test_a_ring_on_its_peg_is_on_peg():
    with PegRingScene(1) as scene:
        peg = _by_color(scene.ground_truth()["pegs"])["green"]
        x, y, _ = peg["position"]
        # resting around the peg, leaning on it
        lean = S.RING_HOLE_RADIUS - S.PEG_RADIUS
        scene.client.resetBasePositionAndOrientation(
            scene.rings["green"], (x + lean, y, S.RING_TUBE_RADIUS), (0, 0, 0, 1)
        )
        scene.step(60)
        assert _by_color(scene.ground_truth()["rings"])["green"]["on_peg"]
        perceiver = Perceiver()
        robot = {**IDLE, "ee_position": scene.ee_pose()[0]}
        rings = _by_color(perceiver.perceive(scene.render(), robot).observation["rings"])
        assert rings["green"]["on_peg"] and not rings["red"]["on_peg"]
        seen = np.array(rings["green"]["position"][:2])
        assert np.linalg.norm(seen - [x + lean, y]) < 0.005
        pegs = _by_color(perceiver.perceive(scene.render(), robot).observation["pegs"])
        assert np.linalg.norm(np.array(pegs["green"]["position"][:2]) - [x, y]) < 0.005


def _recolored(frame, pixels, rgb):
    image = frame.rgb.copy()
    mask = np.zeros(image.shape[:2], dtype=np.uint8)
    mask[pixels[:, 0], pixels[:, 1]] = 1
    # the clusters' pixels are a sparse grid: grow them over the ring's whole image area
    mask = cv2.dilate(mask, np.ones((7, 7), np.uint8)).astype(bool)
    colored = (np.abs(image.astype(int) - image.mean(axis=2, keepdims=True)).max(axis=2)) > 40
    image[mask & colored] = rgb
    return dataclasses.replace(frame, rgb=image)


def test_a_cluster_of_unknown_color_is_reported_and_no_ring_invented(perceived):
    _, frame, first = perceived[0]
    red = next(r for r in first.rings if r.color == "red")
    yellow = _recolored(frame, red.cluster.pixels, (230, 220, 20))
    perception = Perceiver().perceive(yellow, {**IDLE, "ee_position": S.START_EE_POSITION})
    assert [r["color"] for r in perception.observation["rings"]] == ["green", "blue"]
    assert any("unknown color" in d for d in perception.diagnostics)
    assert "ring: no red ring seen" in perception.diagnostics


def test_two_clusters_of_one_color_keep_one_ring_and_say_so(perceived):
    _, frame, first = perceived[0]
    green = next(r for r in first.rings if r.color == "green")
    two_reds = _recolored(frame, green.cluster.pixels, (217, 20, 20))
    perception = Perceiver().perceive(two_reds, {**IDLE, "ee_position": S.START_EE_POSITION})
    colors = [r["color"] for r in perception.observation["rings"]]
    assert colors == ["red", "blue"]
    assert any("separate red clusters" in d for d in perception.diagnostics)
    assert "ring: no green ring seen" in perception.diagnostics


def _covered(frame, ring):
    """``frame`` with a grey arm 30 cm in front of the camera over ``ring`` and around it."""
    mask = np.zeros(frame.depth.shape, dtype=np.uint8)
    mask[ring.cluster.pixels[:, 0], ring.cluster.pixels[:, 1]] = 1
    mask = cv2.dilate(mask, np.ones((15, 15), np.uint8)).astype(bool)
    depth, rgb = frame.depth.copy(), frame.rgb.copy()
    depth[mask], rgb[mask] = 0.3, 200
    return dataclasses.replace(frame, depth=depth, rgb=rgb)


def test_a_ring_hidden_behind_the_arm_stays_where_it_was_seen(perceived):
    _, frame, first = perceived[0]
    robot = {**IDLE, "ee_position": S.START_EE_POSITION}
    perceiver = Perceiver()
    perceiver.perceive(frame, robot)
    red = next(r for r in first.rings if r.color == "red")
    arm_in_front = _covered(frame, red)
    covered = perceiver.perceive(arm_in_front, robot)
    rings = _by_color(covered.observation["rings"])
    assert rings["red"] == _by_color(first.observation["rings"])["red"]
    assert [r.color for r in covered.rings if r.hidden] == ["red"]
    assert any("red ring is hidden" in d for d in covered.diagnostics)
    # carried, it would have moved with the hand: not kept
    lost = perceiver.perceive(arm_in_front, robot, "red")
    assert "red" not in _by_color(lost.observation["rings"])


def test_a_carried_ring_covered_where_the_hand_holds_it_stays_in_the_hand(perceived):
    """ring_transfer's receiving hand covers the ring it closes on (seed 2153)."""
    _, frame, first = perceived[0]
    red = next(r for r in first.rings if r.color == "red")
    at_rim = {"ee_at_start": False, "gripper": "closed", "ee_position": red.grasp_point}
    away = {**at_rim, "ee_position": red.grasp_point + np.array([0.0, 0.0, 0.2])}
    covered = _covered(frame, red)
    config = PerceptionConfig(carried_hidden_reach=0.05)

    def carried_after_first_frame(robot):
        perceiver = Perceiver(config)
        perceiver.perceive(frame, at_rim, "red")
        return perceiver.perceive(covered, robot, "red")

    held = carried_after_first_frame(at_rim)
    assert (
        _by_color(held.observation["rings"])["red"] == _by_color(first.observation["rings"])["red"]
    )
    assert held.observation["tracking"] is True
    assert held.tracking.hidden and held.tracking.centroid is None
    assert any("red ring is hidden in the hand" in d for d in held.diagnostics)
    # the hand went on without it: the ring may have fallen, so it is not kept
    gone = carried_after_first_frame(away)
    assert "red" not in _by_color(gone.observation["rings"])
    assert gone.observation["tracking"] is False
    # without the setting (peg-and-ring), a carried ring not seen is not kept
    default = Perceiver()
    default.perceive(frame, at_rim, "red")
    assert "red" not in _by_color(default.perceive(covered, at_rim, "red").observation["rings"])
    with pytest.raises(ValueError, match="carried_hidden_reach"):
        PerceptionConfig(carried_hidden_reach=0.0)


def test_a_ring_cut_in_two_by_the_fingers_is_one_ring(perceived):
    truth, frame, first = perceived[0]
    red = next(r for r in first.rings if r.color == "red")
    columns = red.cluster.pixels[:, 1]
    middle = int(np.median(columns))
    depth, rgb = frame.depth.copy(), frame.rgb.copy()
    finger = (slice(0, None), slice(middle - 4, middle + 5))  # a grey bar 9 px wide, in front
    depth[finger], rgb[finger] = 0.5, 90
    robot = {**IDLE, "ee_position": S.START_EE_POSITION}
    cut = Perceiver().perceive(dataclasses.replace(frame, depth=depth, rgb=rgb), robot)
    assert not any("separate" in d for d in cut.diagnostics)
    ring = _by_color(cut.observation["rings"])["red"]
    seen = np.array(ring["position"][:2])
    assert np.linalg.norm(seen - _by_color(truth["rings"])["red"]["position"][:2]) < 0.005


def test_a_ring_gone_from_a_visible_place_is_not_reported():
    with PegRingScene(2) as scene:
        perceiver = Perceiver()
        robot = {**IDLE, "ee_position": scene.ee_pose()[0]}
        before = _by_color(perceiver.perceive(scene.render(), robot).observation["rings"])
        scene.client.resetBasePositionAndOrientation(
            scene.rings["blue"], (2.0, 2.0, 0.01), (0, 0, 0, 1)
        )
        after = perceiver.perceive(scene.render(), robot)
        assert "blue" in before and "blue" not in _by_color(after.observation["rings"])
        assert "ring: no blue ring seen" in after.diagnostics


def test_empty_nan_or_planeless_depth_is_not_perceived(perceived):
    _, frame, _ = perceived[0]
    robot = {**IDLE, "ee_position": S.START_EE_POSITION}
    rng = np.random.default_rng(0)
    cases = {
        "all NaN": np.full_like(frame.depth, np.nan),
        "zeros": np.zeros_like(frame.depth),
        "noise": rng.uniform(0.5, 1.5, frame.depth.shape),  # no surface, let alone a board
    }
    for name, depth in cases.items():
        perception = Perceiver().perceive(dataclasses.replace(frame, depth=depth), robot)
        assert not perception.perceived, name
        assert perception.observation["rings"] == [] and perception.observation["pegs"] == []
        expected = "plane" if name == "noise" else "depth"
        assert perception.diagnostics and perception.diagnostics[0].startswith(expected), name
    empty = dataclasses.replace(frame, rgb=frame.rgb[:0, :0], depth=frame.depth[:0, :0])
    perception = Perceiver().perceive(empty, robot)
    assert not perception.perceived and perception.diagnostics[0].startswith("depth")
    with pytest.raises(ValueError, match="agree"):
        Perceiver().perceive(dataclasses.replace(frame, depth=frame.depth[:10]), robot)
    with pytest.raises(ValueError, match="gripper"):
        Perceiver().perceive(frame, {**robot, "gripper": "ajar"})
    with pytest.raises(ValueError, match="carried"):
        Perceiver().perceive(frame, robot, carried="purple")


def _reach(scene: PegRingScene, goal, quaternion, seconds: float) -> None:
    """Smoothstep the grasp frame to ``goal`` with pybullet's IK, then settle."""
    start = scene.ee_pose()[0]
    steps = round(seconds / S.DT)
    for k in range(1, steps + 1):
        s = k / steps
        position = start + s * s * (3 - 2 * s) * (np.asarray(goal) - start)
        q = scene.client.calculateInverseKinematics(
            scene.robot, 11, position.tolist(), list(quaternion), maxNumIterations=50
        )
        scene.set_arm_targets(q[:7])
        scene.step()
    scene.step(60)


def test_tracking_holds_while_carried_and_drops_within_0_2_s(tmp_path):
    with PegRingScene(0) as scene:
        perceiver = Perceiver()

        def perceive(carried):
            robot = {
                "ee_at_start": False,
                "gripper": scene.gripper_state(),
                "ee_position": scene.ee_pose()[0],
            }
            return perceiver.perceive(scene.render(), robot, carried=carried)

        red = _by_color(perceive(None).observation["rings"])["red"]
        grasp, down = np.array(red["grasp_point"]), scene.ee_pose()[1]
        _reach(scene, [grasp[0], grasp[1], 0.08], down, 1.0)
        _reach(scene, [grasp[0], grasp[1], S.RIM_GRASP_HEIGHT], down, 0.8)
        scene.close_gripper()
        scene.step(120)
        assert perceive("red").observation["tracking"] is True  # closed on it, still on the board
        _reach(scene, [grasp[0], grasp[1], 0.15], down, 1.0)
        assert scene.held_ring() == "red"
        carried = perceive("red")
        assert carried.observation["tracking"] is True
        assert perceive("green").observation["tracking"] is False  # not the ring in the hand
        write_png(tmp_path / "carried.png", annotate(scene.render(), carried))

        assert scene.inject_drop() == "red"
        dropped_at, lost_at = scene.time, None
        while scene.time - dropped_at < 0.2 + 1e-9:
            scene.step(12)  # 0.05 s
            if perceive("red").observation["tracking"] is False:
                lost_at = scene.time - dropped_at
                break
        assert lost_at is not None and lost_at <= 0.2 + 1e-9


def test_perceive_command_prints_the_observation_and_writes_the_view(tmp_path):
    image = tmp_path / "view.png"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["perceive", "--seed", "2", "--image", str(image)]) == 0
    observation = json.loads(out.getvalue())
    assert {r["color"] for r in observation["rings"]} == {"red", "green", "blue"}
    assert observation["tracking"] is None and observation["last_action"] is None
    assert image.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_perceive_command_fails_clearly_on_a_blind_camera(monkeypatch, capsys):
    render = PegRingScene.render

    def blind(self):
        frame = render(self)
        return dataclasses.replace(frame, depth=np.full_like(frame.depth, np.nan))

    monkeypatch.setattr(PegRingScene, "render", blind)
    assert main(["perceive", "--seed", "0"]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "could not be perceived" in captured.err and "all NaN" in captured.err
