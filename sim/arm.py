"""One Franka Panda in a scene's pybullet world: joint position control, a friction gripper, a slip.

Every scene with Pandas (:class:`~sim.scene.PegRingScene`, the two-arm
:class:`~sim.transfer_scene.RingTransferScene`) builds its arms from :class:`PandaArm`, so
the gripper and the injected grasp failure behave the same in every task.

The hold is a pure friction grasp, no constraint: the fingers are coupled by a gear constraint
(pybullet ignores the URDF's ``<mimic>``, and two independent finger motors let the pinch
drift sideways), squeeze with ``FINGER_FORCE`` each, and their pads carry lateral, spinning
and rolling friction. Rolling friction matters most: a ring pinched at its rim hangs from a
round tube, and only rolling friction stops it from swinging about the tube's own axis.
"""

from __future__ import annotations

import atexit
import functools
import logging
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pybullet
import pybullet_data
from pybullet_utils.bullet_client import BulletClient

logger = logging.getLogger(__name__)

ARM_JOINTS = (0, 1, 2, 3, 4, 5, 6)
FINGER_JOINTS = (9, 10)
FINGER_LINKS = (9, 10)
GRASPTARGET_LINK = 11
_ARM_FORCES = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)  # the Panda's joint torque limits, N m
# Gains of pybullet's position motor (a velocity constraint: kp on the position error, kd on
# the velocity error). Given the path's velocity with each target position, they track a
# 0.3 m/s minimum-jerk path of the grasp frame within 4 mrad per joint (measured), without
# overshoot.
_ARM_POSITION_GAIN = 0.3
_ARM_VELOCITY_GAIN = 1.0
_FINGER_SPEED = 0.1  # m/s per finger: the hand closes in about a third of a second
FINGER_FORCE = 40.0
"""Newtons per finger: the Panda hand's continuous grasp force is 70 N in total."""
FINGER_FRICTION = {"lateralFriction": 1.5, "spinningFriction": 1.0, "rollingFriction": 1.0}
FINGER_LIMIT = 0.04
"""Finger joint upper limit (each finger), metres: the Panda hand opens to 8 cm."""
RELEASE_MARGIN = 0.005
"""A hand letting go of something that holds its fingers wider apart than its opening opens
each finger this much (metres) beyond where it is."""


@functools.cache
def panda_urdf_seen_as_collision() -> str:
    """Path of ``pybullet_data``'s Panda with its collision meshes as its visuals, too.

    Physics is the same URDF's (the same links, inertias and collision meshes). What changes
    is what the camera draws: the collision meshes have about 3,500 triangles, the visual ones
    about 100,000, and TinyRenderer's time per frame went mostly into those (a 320x240 frame
    with the arm in view: 68-89 ms with the visual meshes, 25-32 ms with these, on a busy
    2-core machine). Perception only needs the arm as an uncolored shape in front of what it
    hides; the collision meshes are its convex outline, a few millimetres larger. The file is
    written once per process into a temporary directory removed at exit.
    """
    root = Path(pybullet_data.getDataPath()) / "franka_panda"
    text = (root / "panda.urdf").read_text()
    text = text.replace("package://meshes/visual/", f"{root}/meshes/collision/")
    text = text.replace("package://meshes/collision/", f"{root}/meshes/collision/")
    folder = tempfile.mkdtemp(prefix="surgkb-panda-")
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    path = Path(folder) / "panda.urdf"
    path.write_text(text)
    return str(path)


class PandaArm:
    """A Panda loaded into ``client`` with its base at ``base_position``, turned by ``base_yaw``.

    Parameters
    ----------
    client : BulletClient
        The scene's client; the arm never touches another.
    finger_open : float
        Finger joint position when open (each finger), metres: the scene's choice for its
        rings (see each scene's ``FINGER_OPEN``).
    base_position : (3,)
    base_yaw : float
        Radians about the world z axis.

    Attributes
    ----------
    body : int
        pybullet body id (``panda_grasptarget`` is link ``GRASPTARGET_LINK``).
    """

    def __init__(
        self,
        client: BulletClient,
        finger_open: float,
        base_position: Sequence[float] = (0.0, 0.0, 0.0),
        base_yaw: float = 0.0,
    ) -> None:
        self._client = client
        self.finger_open = float(finger_open)
        self.body = client.loadURDF(
            panda_urdf_seen_as_collision(),
            basePosition=tuple(float(v) for v in base_position),
            baseOrientation=pybullet.getQuaternionFromEuler((0.0, 0.0, float(base_yaw))),
            useFixedBase=True,
        )
        for link in FINGER_LINKS:
            client.changeDynamics(self.body, link, frictionAnchor=True, **FINGER_FRICTION)
        # The URDF's <mimic> is ignored by pybullet: a gear constraint keeps the fingers
        # symmetric, so the pinch cannot drift sideways in the hand under inertial loads.
        gear = client.createConstraint(
            self.body,
            FINGER_JOINTS[0],
            self.body,
            FINGER_JOINTS[1],
            jointType=pybullet.JOINT_GEAR,
            jointAxis=(1.0, 0.0, 0.0),
            parentFramePosition=(0.0, 0.0, 0.0),
            childFramePosition=(0.0, 0.0, 0.0),
        )
        client.changeConstraint(gear, gearRatio=-1.0, erp=0.1, maxForce=2.0 * FINGER_FORCE)
        self._gripper_command = "open"
        self._finger_target = self.finger_open
        self._slipping: int | None = None  # the body whose grasp inject_slip made fail

    # -- arm -----------------------------------------------------------------------------

    def reset(self, q: Sequence[float]) -> None:
        """Put the arm at ``q`` (7,) at rest, without simulating, and hold it there."""
        q = joint_vector(q, "q")
        for joint, value in zip(ARM_JOINTS, q, strict=True):
            self._client.resetJointState(self.body, joint, float(value), 0.0)
        self.set_arm_targets(q)

    def set_arm_targets(self, q: Sequence[float], qd: Sequence[float] | None = None) -> None:
        """Command joint positions ``q`` (7,) and, optionally, the path's velocities ``qd`` (7,)."""
        q = joint_vector(q, "q")
        qd = np.zeros(7) if qd is None else joint_vector(qd, "qd")
        self._client.setJointMotorControlArray(
            self.body,
            ARM_JOINTS,
            pybullet.POSITION_CONTROL,
            targetPositions=q.tolist(),
            targetVelocities=qd.tolist(),
            forces=_ARM_FORCES,
            positionGains=[_ARM_POSITION_GAIN] * 7,
            velocityGains=[_ARM_VELOCITY_GAIN] * 7,
        )

    def arm_positions(self) -> np.ndarray:
        """Measured joint positions, shape (7,)."""
        states = self._client.getJointStates(self.body, ARM_JOINTS)
        return np.array([s[0] for s in states])

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Pose of ``panda_grasptarget``: position (3,) and quaternion xyzw (4,), world frame."""
        state = self._client.getLinkState(
            self.body, GRASPTARGET_LINK, computeForwardKinematics=True
        )
        return np.array(state[4]), np.array(state[5])

    # -- gripper -------------------------------------------------------------------------

    def open_gripper(self, wide: bool = False) -> None:
        """Command the fingers open (``2 * finger_open``; ``wide``: as far as they go,
        ``FINGER_LIMIT`` each), or, letting go of something that holds them wider apart
        than that, ``RELEASE_MARGIN`` beyond where they are: opening never squeezes.
        (ring_transfer seed 1723, move: a ring wedged 3.8 cm across a closed hand that opens
        to 3.2 cm was pinched again by "open" and lifted off its peg.) The fingers return to
        ``finger_open`` once they touch nothing (:meth:`after_step`)."""
        target = FINGER_LIMIT if wide else self.finger_open
        if self._gripper_command == "closed":
            target = max(target, min(FINGER_LIMIT, self.gripper_width() / 2 + RELEASE_MARGIN))
        self._gripper_command = "open"
        self._command_fingers(target)

    def close_gripper(self) -> None:
        """Command the fingers shut; they stop on what is between them, squeezing it."""
        self._gripper_command = "closed"
        self._command_fingers(0.0)

    def gripper_state(self) -> str:
        """The last gripper command: ``"open"`` or ``"closed"``."""
        return self._gripper_command

    def gripper_width(self) -> float:
        """Measured distance between the fingers, metres."""
        states = self._client.getJointStates(self.body, FINGER_JOINTS)
        return float(sum(s[0] for s in states))

    def reset_fingers(self, position: float) -> None:
        """Put both fingers at ``position`` at rest, without simulating."""
        for joint in FINGER_JOINTS:
            self._client.resetJointState(self.body, joint, position, 0.0)

    def _command_fingers(self, position: float) -> None:
        self._finger_target = position
        force = 0.0 if self._slipping is not None else FINGER_FORCE
        for joint in FINGER_JOINTS:
            self._client.setJointMotorControl2(
                self.body,
                joint,
                pybullet.POSITION_CONTROL,
                targetPosition=position,
                force=force,
                positionGain=0.2,
                maxVelocity=_FINGER_SPEED,
            )

    def _fingers_touch_anything(self) -> bool:
        return any(
            self._client.getContactPoints(bodyA=self.body, linkIndexA=link) for link in FINGER_LINKS
        )

    def pinches(self, body: int) -> bool:
        """Whether ``body`` touches both fingers."""
        return all(self._client.getContactPoints(self.body, body, link) for link in FINGER_LINKS)

    # -- fault ---------------------------------------------------------------------------

    def inject_slip(self, body: int) -> None:
        """The grip force on ``body`` fails (the finger motors go slack) until it no longer
        touches the fingers; the gripper command is left as it was, as when a real grasp
        fails. :meth:`after_step` ends the slip."""
        self._slipping = body
        self._command_fingers(self._finger_target)

    @property
    def slipping(self) -> bool:
        return self._slipping is not None

    def after_step(self) -> None:
        """Called by the scene after every physics step: restore the grip once the slipping
        body is out of the fingers (they then close on nothing), and bring fingers opened
        wide for a release back to ``finger_open`` once they touch nothing."""
        if self._finger_target > self.finger_open and not self._fingers_touch_anything():
            self._command_fingers(self.finger_open)
        if self._slipping is None:
            return
        touching = any(
            self._client.getContactPoints(self.body, self._slipping, link) for link in FINGER_LINKS
        )
        if not touching:
            self._slipping = None
            self._command_fingers(self._finger_target)


def joint_vector(values: Sequence[float], name: str) -> np.ndarray:
    """``values`` as a finite float array of shape (7,), or ValueError naming ``name``."""
    array = np.asarray(values, dtype=float)
    if array.shape != (7,):
        raise ValueError(f"{name} must have shape (7,), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array.tolist()}")
    return array
