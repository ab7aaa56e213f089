"""Panda kinematics: fk/ik consistency, sampled collision-free IK, continuous joint paths."""

from __future__ import annotations

import numpy as np
import pytest

from motion.demonstrations import fitted_dmp
from motion.kinematics import DOWN, READY_Q, JointPathError, PandaKinematics, PegShape
from motion.obstacles import peg_obstacle

PEGS = [PegShape((0.5, 0.0, 0.0)), PegShape((0.56, 0.15, 0.0)), PegShape((0.44, -0.16, 0.0))]


@pytest.fixture(scope="module")
def kinematics():
    kin = PandaKinematics()
    kin.set_pegs(PEGS)
    return kin


def test_fk_matches_the_urdf_chain(kinematics):
    T = kinematics.fk(READY_Q)
    # Panda "ready": grasp frame ~0.31 m in front of the base, ~0.49 m up, pointing down.
    np.testing.assert_allclose(T[:3, 3], [0.307, 0.0, 0.485], atol=2e-3)
    np.testing.assert_allclose(T[:3, :3], DOWN, atol=1e-3)
    np.testing.assert_allclose(T[3], [0, 0, 0, 1])


def test_ik_recovers_fk_of_random_configurations(kinematics):
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = np.clip(READY_Q + rng.normal(0, 0.3, 7), kinematics.lower, kinematics.upper)
        T = kinematics.fk(q)
        result = kinematics.ik(T[:3, 3], T[:3, :3], q0=READY_Q)
        assert result.success
        np.testing.assert_allclose(kinematics.fk(result.q), T, atol=2e-3)


def test_sampled_ik_on_random_reachable_targets(kinematics):
    rng = np.random.default_rng(0)
    q_prev = READY_Q
    for _ in range(25):
        target = rng.uniform([0.35, -0.25, 0.02], [0.65, 0.25, 0.3])
        if any(np.linalg.norm(target[:2] - p.position[:2]) < 0.06 for p in PEGS):
            continue  # inside or right next to a peg: not reachable with the gripper down
        result = kinematics.sample_ik(target, q_prev=q_prev, rng=rng)
        assert result.success, target
        assert result.collision_free
        T = kinematics.fk(result.q)
        assert np.linalg.norm(T[:3, 3] - target) < 1e-3
        assert np.linalg.norm(T[:3, 2] - [0, 0, -1]) < 1e-2  # gripper down
        assert kinematics.within_limits(result.q)
        assert not kinematics.in_collision(result.q)
        q_prev = result.q


def test_collision_check_sees_pegs_and_board(kinematics):
    assert not kinematics.in_collision(READY_Q)
    # Gripper down with the hand's grasp frame in the middle of a peg.
    inside = kinematics.ik([0.5, 0.0, 0.05], q0=READY_Q)
    assert inside.success and kinematics.in_collision(inside.q)
    below = kinematics.ik([0.45, 0.1, -0.05], q0=READY_Q)
    assert below.success and kinematics.in_collision(below.q)
    rejected = kinematics.sample_ik([0.5, 0.0, 0.05], q_prev=READY_Q, n_samples=2)
    assert not rejected.success


def test_dmp_path_becomes_a_continuous_joint_path(kinematics):
    dmp = fitted_dmp("carry_and_leave")
    start, goal = np.array([0.38, -0.05, 0.012]), np.array([0.56, 0.15, 0.12])
    obstacles = [peg_obstacle(p.position, p.radius, p.height, 0.08) for p in PEGS[:1]]
    path = dmp.rollout(start, goal, 2.0, obstacles=obstacles).x
    q0 = kinematics.sample_ik(start, q_prev=READY_Q).q
    joints = kinematics.cartesian_to_joint_path(path, q0)
    assert joints.shape == (len(path), 7)
    assert np.abs(np.diff(joints, axis=0)).max() < 0.1
    reached = np.array([kinematics.fk(q)[:3, 3] for q in joints])
    assert np.abs(reached - path).max() < 1e-3
    assert not any(kinematics.in_collision(q) for q in joints)


def test_joint_path_refuses_jumps(kinematics):
    path = np.array([[0.45, 0.1, 0.2], [0.45, -0.2, 0.2]])
    with pytest.raises(JointPathError) as error:
        kinematics.cartesian_to_joint_path(path, READY_Q, max_joint_step=0.05)
    assert error.value.index == 0 and error.value.jump > 0.05


@pytest.mark.parametrize(
    ("call", "argument"),
    [
        (lambda k: k.fk(np.zeros(6)), "q"),
        (lambda k: k.ik([0.5, 0.0]), "position"),
        (lambda k: k.ik([0.5, 0.0, 0.1], q0=np.full(7, np.nan)), "q0"),
        (lambda k: k.ik([0.5, 0.0, 0.1], orientation=np.ones((3, 3))), "orientation"),
        (lambda k: k.cartesian_to_joint_path(np.zeros((4, 2)), READY_Q), "x_path"),
        (
            lambda k: k.cartesian_to_joint_path(np.zeros((4, 3)), READY_Q, max_joint_step=0),
            "max_joint_step",
        ),
    ],
)
def test_bad_input_raises_value_error_naming_the_argument(kinematics, call, argument):
    with pytest.raises(ValueError, match=f"^{argument}"):
        call(kinematics)


def test_moving_the_pegs_moves_the_collisions():
    kinematics = PandaKinematics()
    inside = kinematics.ik([0.5, 0.0, 0.05], q0=READY_Q).q
    assert not kinematics.in_collision(inside)  # only the board so far
    kinematics.set_pegs([{"position": [0.5, 0.0, 0.0]}])
    assert kinematics.in_collision(inside)
    kinematics.set_pegs([PegShape((0.6, 0.2, 0.0))])
    assert not kinematics.in_collision(inside)
    assert kinematics.geometry.ngeoms == 11 + 2  # 11 link meshes, the board, one peg


def test_fk_agrees_with_pybullet_on_the_same_urdf(kinematics):
    pybullet = pytest.importorskip("pybullet")
    from pybullet_utils.bullet_client import BulletClient

    from motion.kinematics import panda_urdf

    client = BulletClient(connection_mode=pybullet.DIRECT)
    try:
        robot = client.loadURDF(str(panda_urdf()), useFixedBase=True)
        names = [
            client.getJointInfo(robot, j)[1].decode() for j in range(client.getNumJoints(robot))
        ]
        arm = [names.index(f"panda_joint{i}") for i in range(1, 8)]
        fingers = [names.index("panda_finger_joint1"), names.index("panda_finger_joint2")]
        tip = [client.getJointInfo(robot, j)[12].decode() for j in range(len(names))].index(
            "panda_grasptarget"
        )
        rng = np.random.default_rng(0)
        for _ in range(10):
            q = rng.uniform(kinematics.lower, kinematics.upper)
            for joint, value in zip(arm, q, strict=True):
                client.resetJointState(robot, joint, value)
            for joint in fingers:
                client.resetJointState(robot, joint, 0.04)
            position, quaternion = client.getLinkState(robot, tip, computeForwardKinematics=True)[
                4:6
            ]
            rotation = np.array(client.getMatrixFromQuaternion(quaternion)).reshape(3, 3)
            T = kinematics.fk(q)
            np.testing.assert_allclose(T[:3, 3], position, atol=1e-6)
            np.testing.assert_allclose(T[:3, :3], rotation, atol=1e-6)
    finally:
        client.disconnect()
