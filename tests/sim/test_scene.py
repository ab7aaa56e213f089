"""The simulated peg-and-ring scene: determinism, independence, layouts, grasping, faults, camera.

Motions here use pybullet's own inverse kinematics on the scene's client (the project's
pinocchio kinematics lives in motion/ and is tested there): a straight line of the grasp frame
with a minimum-jerk time law, solved for joints at every physics step.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math

import numpy as np
import pybullet
import pybullet_data
import pytest
from pybullet_utils.bullet_client import BulletClient

from sim import scene as S
from sim.scene import PegRingScene
from surgkb.cli import main

_LOWER = [-2.9671, -1.8326, -2.9671, -3.0718, -2.9671, -0.0175, -2.9671]
_UPPER = [2.9671, 1.8326, 2.9671, -0.0698, 2.9671, 3.7525, 2.9671]
_GRASPTARGET = 11


def _down(yaw: float) -> tuple:
    """Gripper pointing down, fingers closing along +-(cos(yaw - pi/2), sin(yaw - pi/2)).

    A pinch turned by pi is the same grasp, so the yaw is wrapped into [-pi/4, 3pi/4): joint 7
    (about pi/4 - yaw + q1) then stays within pi/2 of the middle of its range.
    """
    yaw = (yaw + math.pi / 4) % math.pi - math.pi / 4
    return pybullet.getQuaternionFromEuler((math.pi, 0.0, yaw))


def _ik(client, robot: int, position, quaternion, iterations: int = 30) -> np.ndarray:
    """pybullet's damped least squares IK from the arm's current joints (no null-space task:
    with one, pybullet trades millimetres of position for the rest pose)."""
    q = client.calculateInverseKinematics(
        robot,
        _GRASPTARGET,
        list(position),
        list(quaternion),
        maxNumIterations=iterations,
        residualThreshold=1e-7,
    )
    return np.array(q[:7])


def _move(scene: PegRingScene, goal, quaternion, peak_speed: float = 0.3) -> dict:
    """Move the grasp frame on a straight line to ``goal``; returns the peak speed/acceleration."""
    start = scene.ee_pose()[0]
    goal = np.asarray(goal, dtype=float)
    distance = float(np.linalg.norm(goal - start))
    duration = max(1.875 * distance / peak_speed, 0.25)  # min-jerk peak speed = 1.875 d / T
    n = round(duration / S.DT)
    q_previous = scene.arm_positions()
    for k in range(1, n + 1):
        s = k / n
        x = start + (10 * s**3 - 15 * s**4 + 6 * s**5) * (goal - start)
        q = _ik(scene.client, scene.robot, x, quaternion)
        scene.set_arm_targets(q, (q - q_previous) / S.DT)
        q_previous = q
        scene.step()
    scene.set_arm_targets(q_previous)
    scene.step(60)
    return {"speed": 1.875 * distance / duration, "acceleration": 5.77 * distance / duration**2}


def _ring(scene: PegRingScene, color: str) -> dict:
    return next(r for r in scene.ground_truth()["rings"] if r["color"] == color)


def _peg(scene: PegRingScene, color: str) -> dict:
    return next(p for p in scene.ground_truth()["pegs"] if p["color"] == color)


def _tilt(quaternion) -> float:
    """Angle between the ring's axis and the vertical, radians."""
    axis = np.array(pybullet.getMatrixFromQuaternion(quaternion)).reshape(3, 3)[:, 2]
    return float(np.arccos(min(1.0, abs(axis[2]))))


def _grasp_and_lift(scene: PegRingScene, color: str, lift_to: float = 0.2) -> tuple:
    """Grasp ``color``'s rim at the paper's grasp point and lift it; returns (offset, quat).

    ``offset`` (3,) is the ring's centre relative to the grasp frame's position, measured in
    the hand after lifting.
    """
    centre = np.array(_ring(scene, color)["position"])
    rim = S.paper_grasp_point(centre[:2])
    radial = (rim - centre[:2]) / S.RING_RADIUS
    quaternion = _down(math.atan2(radial[1], radial[0]) + math.pi / 2.0)
    _move(scene, [*rim, 0.12], quaternion)
    _move(scene, [*rim, S.RIM_GRASP_HEIGHT], quaternion, peak_speed=0.1)
    scene.close_gripper()
    scene.step(120)
    _move(scene, [*rim, lift_to], quaternion, peak_speed=0.2)
    offset = np.array(_ring(scene, color)["position"]) - scene.ee_pose()[0]
    return offset, quaternion


def _trace(scene: PegRingScene) -> np.ndarray:
    """Everything that moves: arm and finger joints, ring poses and velocities."""
    joints = [s[:2] for s in scene.client.getJointStates(scene.robot, range(12))]
    rings = []
    for ring in scene.rings.values():
        pose = scene.client.getBasePositionAndOrientation(ring)
        rings.append(np.concatenate([*pose, *scene.client.getBaseVelocity(ring)]))
    return np.concatenate([np.ravel(joints), np.ravel(rings)])


def _drive(scene: PegRingScene, k: int, phase: float = 0.0) -> None:
    """A joint motion swinging the hand over the board, closing and opening the gripper;
    at the first step the red ring is tossed up tilted, so it falls and bounces on the board."""
    if k == 0:
        ring = scene.rings["red"]
        xy = scene.client.getBasePositionAndOrientation(ring)[0][:2]
        tilted = pybullet.getQuaternionFromEuler((0.6, 0.3, phase))
        scene.client.resetBasePositionAndOrientation(ring, (*xy, 0.08), tilted)
        scene.client.resetBaseVelocity(ring, (0.1, -0.2, 0.5), (3.0, 1.0, 2.0))
    q = S.START_Q + np.array([0.5, 0.35, 0.0, 0.4, 0.0, -0.2, 0.3]) * math.sin(
        2 * math.pi * k / 400 + phase
    )
    scene.set_arm_targets(q)
    if k == 150:
        scene.close_gripper()
    if k == 300:
        scene.open_gripper()


def test_start_q_points_the_gripper_down_above_the_board():
    with PegRingScene(0) as scene:
        position, quaternion = scene.ee_pose()
        z_axis = np.array(pybullet.getMatrixFromQuaternion(quaternion)).reshape(3, 3)[:, 2]
        np.testing.assert_allclose(position, S.START_EE_POSITION, atol=1e-3)
        assert z_axis @ [0.0, 0.0, -1.0] > math.cos(math.radians(0.5))
        scene.step(240)  # the position control holds it there
        np.testing.assert_allclose(scene.ee_pose()[0], S.START_EE_POSITION, atol=2e-3)
        assert scene.gripper_state() == "open"
        assert scene.gripper_width() == pytest.approx(2 * S.FINGER_OPEN, abs=1e-3)


def test_same_seed_same_physics_at_every_step_and_scenes_do_not_interfere():
    with PegRingScene(3) as alone:
        reference = []
        for k in range(300):
            _drive(alone, k)
            alone.step()
            reference.append(_trace(alone))
    with PegRingScene(3) as a, PegRingScene(3) as b, PegRingScene(4) as other:
        assert a.ground_truth() == b.ground_truth()
        assert a.ground_truth() != other.ground_truth()
        for k in range(300):
            _drive(other, k, phase=1.0)  # a different motion in a third world, in between
            other.step(2)
            _drive(a, k)
            _drive(b, k)
            a.step()
            b.step()
            np.testing.assert_array_equal(_trace(a), _trace(b), err_msg=f"step {k}")
            np.testing.assert_array_equal(_trace(a), reference[k], err_msg=f"step {k}")
        assert a.time == pytest.approx(300 * S.DT)
        # the motion was not trivial: the arm travelled, a finger moved, the ring bounced
        trace = np.array(reference)
        assert np.ptp(trace[:, 0]) > 0.5 and np.ptp(trace[:, 18]) > 0.01
        red_z = trace[:, 26]
        assert red_z.max() > 0.08 and red_z[-1] < 0.03


def test_reset_rebuilds_the_same_world_as_a_fresh_scene():
    with PegRingScene(5) as fresh, PegRingScene(9) as reused:
        reused.step(100)
        reused.reset(5)
        assert reused.time == 0.0
        for k in range(200):
            _drive(fresh, k)
            _drive(reused, k)
            fresh.step()
            reused.step()
        np.testing.assert_array_equal(_trace(fresh), _trace(reused))


def _reachability_client() -> tuple[BulletClient, int]:
    client = BulletClient(connection_mode=pybullet.DIRECT)
    client.setAdditionalSearchPath(pybullet_data.getDataPath())
    robot = client.loadURDF("franka_panda/panda.urdf", useFixedBase=True)
    return client, robot


def _reach_error(client, robot: int, position, quaternion) -> tuple[float, float]:
    """Position error (m) and pointing error (rad) of pybullet's IK for one pose."""
    for joint, value in enumerate(S.START_Q):
        client.resetJointState(robot, joint, value)
    for _ in range(3):  # re-seed from the previous answer, as IK users do
        q = _ik(client, robot, position, quaternion, iterations=200)
        for joint, value in enumerate(q):
            client.resetJointState(robot, joint, value)
    state = client.getLinkState(robot, _GRASPTARGET, computeForwardKinematics=True)
    z_axis = np.array(client.getMatrixFromQuaternion(state[5])).reshape(3, 3)[:, 2]
    within = all(lo - 1e-3 <= v <= hi + 1e-3 for lo, v, hi in zip(_LOWER, q, _UPPER, strict=True))
    assert within, q
    return float(np.linalg.norm(np.subtract(state[4], position))), float(np.arccos(-z_axis[2]))


def test_layouts_are_valid_and_reachable_over_many_seeds():
    client, robot = _reachability_client()
    orders_differ = 0
    try:
        for seed in range(40):
            layout = S.sample_layout(np.random.default_rng(seed))
            pegs = np.array([layout.peg_xy[c] for c in S.COLORS])
            rings = np.array([layout.ring_xy[c] for c in S.COLORS])
            for xy in (*pegs, *rings):
                assert S.WORKSPACE_X[0] <= xy[0] <= S.WORKSPACE_X[1]
                assert S.WORKSPACE_Y[0] <= xy[1] <= S.WORKSPACE_Y[1]
            ring_ring = np.linalg.norm(rings[:, None] - rings[None], axis=-1)
            assert ring_ring[np.triu_indices(3, 1)].min() > 2 * S.RING_OUTER_RADIUS
            ring_peg = np.linalg.norm(rings[:, None] - pegs[None], axis=-1)
            assert ring_peg.min() > S.RING_OUTER_RADIUS + S.PEG_RADIUS
            for centre in rings:  # the hand grasping by the paper's rule stands on no peg
                grasp = S.paper_grasp_point(centre)
                assert abs(grasp[1]) < abs(centre[1]) and abs(centre[1]) > S.RING_RADIUS
                gap = np.maximum(np.abs(pegs - grasp) - S.HAND_HALF_EXTENTS, 0.0)
                assert np.linalg.norm(gap, axis=1).min() > S.PEG_RADIUS
            orders_differ += S._distance_order(layout.peg_xy) != S._distance_order(layout.ring_xy)
            if seed >= 12:
                continue  # IK on the first seeds only: the layouts above are the same kind
            # every rim point of every ring at grasp height, and the grasp frame over every peg
            # as it is when a ring held there is released, gripper down, fingers radial
            angles = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
            radials = S.RING_RADIUS * np.c_[np.cos(angles), np.sin(angles)]
            poses = [
                ([*(centre + radial), S.RIM_GRASP_HEIGHT], angle)
                for centre in rings
                for radial, angle in zip(radials, angles, strict=True)
            ] + [
                ([*(peg + radial), S.PEG_HEIGHT], angle)
                for peg in pegs
                for radial, angle in zip(radials[::2], angles[::2], strict=True)
            ]
            for position, angle in poses:
                error, pointing = _reach_error(client, robot, position, _down(angle + math.pi / 2))
                assert error < 5e-3 and pointing < math.radians(3), (seed, position, error)
    finally:
        client.disconnect()
    assert orders_differ == 40


def test_scene_matches_its_layout_and_objects_rest_on_the_board():
    with PegRingScene(11) as scene:
        layout = S.sample_layout(np.random.default_rng(11))
        scene.step(240)
        truth = scene.ground_truth()
        assert [r["color"] for r in truth["rings"]] == list(S.COLORS)
        for peg in truth["pegs"]:
            np.testing.assert_allclose(peg["position"][:2], layout.peg_xy[peg["color"]])
            assert peg["position"][2] == 0.0
            assert (peg["height"], peg["radius"]) == (S.PEG_HEIGHT, S.PEG_RADIUS)
        for ring in truth["rings"]:
            np.testing.assert_allclose(
                ring["position"][:2], layout.ring_xy[ring["color"]], atol=1e-4
            )
            assert ring["position"][2] == pytest.approx(S.RING_TUBE_RADIUS, abs=5e-4)
            assert _tilt(ring["orientation"]) < 1e-3
            assert not ring["on_peg"] and ring["around_peg"] is None and not ring["in_gripper"]


def test_ring_around_peg_needs_the_peg_through_the_hole():
    peg = np.array([0.5, 0.0])
    clearance = S.RING_HOLE_RADIUS - S.PEG_RADIUS
    assert S.ring_around_peg(np.array([0.5, 0.0, S.RING_TUBE_RADIUS]), peg)
    assert S.ring_around_peg(np.array([0.5 + clearance, 0.0, S.RING_TUBE_RADIUS]), peg)
    assert not S.ring_around_peg(np.array([0.5 + S.RING_RADIUS, 0.0, S.RING_TUBE_RADIUS]), peg)
    assert not S.ring_around_peg(np.array([0.5, 0.0, S.PEG_HEIGHT + 0.01]), peg)


def test_a_ring_grasped_by_its_rim_is_carried_and_released_onto_its_peg():
    with PegRingScene(0) as scene:
        color = "green"
        offset, quaternion = _grasp_and_lift(scene, color)
        assert _ring(scene, color)["in_gripper"]
        assert scene.gripper_width() > 2 * S.RING_TUBE_RADIUS  # the tube is between the fingers
        peg = np.array(_peg(scene, color)["position"])
        above = peg - offset
        above[2] = S.PEG_HEIGHT + 0.1
        motion = _move(scene, above, quaternion, peak_speed=0.3)
        assert motion["speed"] == pytest.approx(0.3)
        ring = _ring(scene, color)
        assert ring["in_gripper"]
        assert _tilt(ring["orientation"]) < math.radians(5)  # level, not swinging
        # the ring stayed where it was held: its centre is over the peg within a few mm
        assert np.linalg.norm(np.subtract(ring["position"][:2], peg[:2])) < 4e-3
        above[2] = S.PEG_HEIGHT + S.RING_TUBE_RADIUS + 0.01 - offset[2]
        _move(scene, above, quaternion, peak_speed=0.1)
        scene.open_gripper()
        scene.step(480)
        rings = {r["color"]: r for r in scene.ground_truth()["rings"]}
        assert rings[color]["on_peg"] and not rings[color]["in_gripper"]
        assert rings[color]["position"][2] < 2 * S.RING_TUBE_RADIUS  # down on the board
        assert not any(r["on_peg"] for c, r in rings.items() if c != color)


def test_inject_drop_makes_the_carried_ring_fall_to_the_board():
    with PegRingScene(1) as scene:
        assert scene.inject_drop() is None  # nothing in the hand
        color = "blue"
        _grasp_and_lift(scene, color, lift_to=0.15)
        assert scene.held_ring() == color
        assert scene.inject_drop() == color
        scene.step(1)
        assert scene.gripper_state() == "closed"  # the robot did not let go: the ring slipped
        scene.step(359)
        ring = _ring(scene, color)
        assert not ring["in_gripper"] and scene.held_ring() is None
        assert ring["position"][2] < 0.03  # on the board (possibly on its side)
        assert scene.gripper_width() < 2 * S.RING_TUBE_RADIUS  # the fingers closed on nothing
        # the ring's friction came back once it left the hand: it rests
        scene.step(240)
        speed = np.linalg.norm(scene.client.getBaseVelocity(scene.rings[color])[0])
        assert speed < 1e-3


def test_move_ring_places_a_lying_ring_somewhere_free():
    with PegRingScene(2) as scene:
        home = np.array(_ring(scene, "red")["position"][:2])
        xy = scene.move_ring("red")  # a free place drawn from the scene's RNG
        assert np.linalg.norm(xy - home) > 0.01 and scene.is_free_place("red", xy)
        scene.step(120)
        ring = _ring(scene, "red")
        np.testing.assert_allclose(ring["position"][:2], xy, atol=1e-3)
        assert ring["position"][2] == pytest.approx(S.RING_TUBE_RADIUS, abs=5e-4)
        assert _tilt(ring["orientation"]) < 1e-3
        np.testing.assert_array_equal(scene.move_ring("red", home), home)  # its old place is free
        peg_xy = np.array(_peg(scene, "green")["position"][:2])
        blue_xy = np.array(_ring(scene, "blue")["position"][:2])
        for taken in (peg_xy, blue_xy, [0.9, 0.0]):
            with pytest.raises(ValueError, match="not a free place"):
                scene.move_ring("red", taken)
        assert scene.is_free_place("red", xy)  # vacated again
        _move(scene, [*xy, 0.05], _down(0.0))  # a hand low over a place is in the way
        assert not scene.is_free_place("red", xy)
        with pytest.raises(ValueError, match="color"):
            scene.move_ring("purple", (0.5, 0.0))
        with pytest.raises(ValueError, match="shape"):
            scene.move_ring("red", (0.5, 0.0, 0.0))
    with PegRingScene(2) as a, PegRingScene(2) as b:
        np.testing.assert_array_equal(a.move_ring("blue"), b.move_ring("blue"))


def test_bad_arguments_are_rejected_by_name():
    with PegRingScene(0) as scene:
        with pytest.raises(ValueError, match="q must have shape"):
            scene.set_arm_targets(np.zeros(6))
        with pytest.raises(ValueError, match="qd must be finite"):
            scene.set_arm_targets(S.START_Q, np.full(7, np.nan))
        with pytest.raises(ValueError, match="seed"):
            scene.reset("0")
        with pytest.raises(ValueError, match="n must be"):
            scene.step(-1)


def _project(frame: S.CameraFrame, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (n, 2) as (column, row) and camera depths (n,) of base-frame points (n, 3)."""
    camera = np.linalg.inv(frame.T_base_camera) @ np.c_[points, np.ones(len(points))].T
    uv = (frame.K @ camera[:3])[:2] / camera[2]
    return uv.T, camera[2]


def test_a_frame_is_the_whole_scene_s_frame_pixel_for_pixel_for_every_camera():
    # ``render`` draws the board and pegs once per camera and the arm and rings every frame;
    # the twin scene is drawn whole by TinyRenderer at the same states: the arm swinging over
    # the board, the hand closing, a ring tossed into the air; a second, smaller camera (the
    # motion environment's pixels) drawn after the first still sees the board
    small = dataclasses.replace(S.SCENE_CAMERA, width=160, height=120)
    with PegRingScene(6) as composed, PegRingScene(6) as whole:
        frames = []
        for k in range(120):
            for scene in (composed, whole):
                if k == 0:
                    ring = scene.rings["red"]
                    xy = scene.client.getBasePositionAndOrientation(ring)[0][:2]
                    scene.client.resetBasePositionAndOrientation(
                        ring, (*xy, 0.12), pybullet.getQuaternionFromEuler((0.6, 0.3, 0.0))
                    )
                    scene.client.resetBaseVelocity(ring, (0.1, -0.2, 0.5), (3.0, 1.0, 2.0))
                wave = math.sin(2 * math.pi * k / 300)
                scene.set_arm_targets(S.START_Q + np.array([0.4, 0.3, 0, 0.3, 0, -0.2, 0.3]) * wave)
                if k == 60:
                    scene.close_gripper()
                scene.step(2)
            if k % 20 == 0:
                for camera in (S.SCENE_CAMERA, small):
                    frame, reference = composed.render(camera), camera.render(whole.client)
                    np.testing.assert_array_equal(frame.rgb, reference.rgb, err_msg=f"step {k}")
                    np.testing.assert_array_equal(frame.depth, reference.depth, err_msg=f"{k}")
                frames.append(composed.render())
        assert np.isfinite(frames[0].depth).mean() > 0.5  # the board fills the view
        assert np.any(frames[0].rgb != frames[-1].rgb)  # and the arm moved in it


def test_camera_sees_the_board_at_its_depth_and_the_objects_in_their_colors():
    with PegRingScene(4) as scene:
        frame = scene.render()
        assert frame.rgb.shape == (S.SCENE_CAMERA.height, S.SCENE_CAMERA.width, 3) == (240, 320, 3)
        assert frame.rgb.dtype == np.uint8 and frame.depth.shape == (240, 320)
        assert frame.K[0, 0] == pytest.approx(120 / math.tan(math.radians(20)))
        truth = scene.ground_truth()
        objects = np.array(
            [r["position"][:2] for r in truth["rings"]] + [p["position"][:2] for p in truth["pegs"]]
        )
        # free board points: their depth is the plane's
        grid = np.stack(np.meshgrid(np.linspace(0.3, 0.7, 10), np.linspace(-0.3, 0.3, 10)), -1)
        grid = grid.reshape(-1, 2)
        free = np.linalg.norm(grid[:, None] - objects[None], axis=-1).min(1) > 0.08
        board = np.c_[grid[free], np.zeros(free.sum())]
        uv, expected = _project(frame, board)
        pixels = np.round(uv).astype(int)
        assert np.all((pixels >= 0) & (pixels < [320, 240]))
        measured = frame.depth[pixels[:, 1], pixels[:, 0]]
        np.testing.assert_allclose(measured, expected, atol=3e-3)
        # each ring's tube top and each peg's middle show that object's color
        channel = {"red": 0, "green": 1, "blue": 2}
        for ring in truth["rings"]:
            centre = np.array(ring["position"])
            angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
            rim = S.RING_RADIUS * np.c_[np.cos(angles), np.sin(angles), np.zeros(8)]
            tops = centre + rim + [0.0, 0.0, S.RING_TUBE_RADIUS]
            uv, depth = _project(frame, tops)
            for (u, v), z in zip(np.round(uv).astype(int), depth, strict=True):
                rgb = frame.rgb[v, u].astype(int)
                assert (
                    rgb[channel[ring["color"]]] > 2 * np.delete(rgb, channel[ring["color"]]).max()
                )
                assert frame.depth[v, u] == pytest.approx(z, abs=4e-3)
        for peg in truth["pegs"]:
            uv, _ = _project(frame, np.array([[*peg["position"][:2], S.PEG_HEIGHT / 2]]))
            u, v = uv[0]
            rgb = frame.rgb[round(v), round(u)].astype(int)
            assert rgb[channel[peg["color"]]] > 2 * np.delete(rgb, channel[peg["color"]]).max()
        # the gripper above the board is in view, and the sky is NaN
        uv, _ = _project(frame, scene.ee_pose()[0][None])
        u, v = uv[0]
        assert 0 <= u < 320 and 0 <= v < 240 and np.isfinite(frame.depth[round(v), round(u)])
        assert np.isnan(frame.depth[0, 0])


def test_scene_command_prints_the_ground_truth_as_json():
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["scene", "--seed", "6"]) == 0
    printed = json.loads(out.getvalue())
    with PegRingScene(6) as scene:
        truth = scene.ground_truth()
    assert printed["seed"] == 6
    assert (
        {r["color"] for r in printed["rings"]}
        == {p["color"] for p in printed["pegs"]}
        == set(S.COLORS)
    )
    assert printed["rings"] == truth["rings"] and printed["pegs"] == truth["pegs"]
    assert all(p["height"] == S.PEG_HEIGHT for p in printed["pegs"])
