"""Franka Emika Panda kinematics with pinocchio, from the URDF pybullet ships.

The model is ``pybullet_data/franka_panda/panda.urdf`` (the one the simulation
loads, so both agree), reduced to the seven arm joints with the fingers locked
open; the tool frame is ``panda_grasptarget``. The collision model is the URDF's
own collision meshes, checked with coal against the scene: the pegs (cylinders)
and the board (a box whose top is z = 0).

* :meth:`PandaKinematics.fk` - 4x4 pose of the grasp frame.
* :meth:`PandaKinematics.ik` - damped least squares from one seed, joint limits
  respected, the gripper pointing down unless told otherwise.
* :meth:`PandaKinematics.sample_ik` - the paper's fast random sampling: solve from
  the previous configuration and from random seeds, drop solutions whose links
  collide with the pegs or the board, keep the one nearest the previous
  configuration.
* :meth:`PandaKinematics.cartesian_to_joint_path` - a DMP path to a continuous
  joint path, refusing joint jumps above a threshold.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from motion._validation import finite_array

logger = logging.getLogger(__name__)

GRASP_FRAME = "panda_grasptarget"
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
#: The grasp frame pointing down (z to the floor), x along the base x axis: the
#: orientation of the Panda's "ready" configuration.
DOWN = np.diag([1.0, -1.0, -1.0])
#: A configuration above the board with the gripper down.
READY_Q = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
#: Links that may touch the board: the base stands on it, the fingers grasp what lies on it.
_BOARD_EXEMPT = ("panda_link0", "panda_link1", "panda_leftfinger", "panda_rightfinger")


def panda_urdf() -> Path:
    """Path of ``franka_panda/panda.urdf`` inside ``pybullet_data``."""
    import pybullet_data  # data only: no simulation is started

    return Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"


@dataclass(frozen=True)
class IKResult:
    """Outcome of an inverse-kinematics solve.

    ``q`` (7,) the configuration reached (the best one if not successful);
    ``error`` the remaining position error, metres; ``iterations`` used.
    """

    q: np.ndarray
    success: bool
    error: float
    iterations: int
    orientation_error: float = 0.0
    collision_free: bool | None = None


@dataclass(frozen=True)
class PegShape:
    """A peg for collision checking: foot ``position`` (3,) on the board, metres."""

    position: tuple[float, float, float]
    radius: float = 0.01
    height: float = 0.10


def _peg_shape(peg: PegShape | Mapping, name: str) -> PegShape:
    """A :class:`PegShape` from itself or from an Observation/ground-truth peg mapping."""
    if isinstance(peg, PegShape):
        return peg
    if not isinstance(peg, Mapping) or "position" not in peg:
        raise ValueError(f"{name} must be a PegShape or a mapping with a position, got {peg!r}")
    position = tuple(finite_array(peg["position"], f"{name}.position", (3,)))
    return PegShape(
        position,
        radius=peg.get("radius") or PegShape.radius,
        height=peg.get("height") or PegShape.height,
    )


class JointPathError(RuntimeError):
    """A Cartesian path could not be turned into a continuous joint path.

    ``index`` is the first waypoint that failed; ``jump`` the joint jump there
    (radians, infinity-norm), ``nan`` if no valid configuration was found.
    """

    def __init__(self, message: str, index: int, jump: float) -> None:
        super().__init__(message)
        self.index = index
        self.jump = jump


def _rotation(value: object, name: str) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape == (4,):  # quaternion, xyzw as pybullet returns it
        if not np.all(np.isfinite(array)) or np.linalg.norm(array) < 1e-9:
            raise ValueError(f"{name} must be a unit quaternion (x, y, z, w), got {array}")
        return pin.Quaternion(array[3], *array[:3]).normalized().toRotationMatrix()
    if array.shape != (3, 3):
        raise ValueError(f"{name} must be a 3x3 rotation or an xyzw quaternion, got {array.shape}")
    # the cheapest exact tests numpy offers: ik() checks its orientation at every call
    orthonormal = np.abs(array @ array.T - _IDENTITY3).max() <= 1e-6
    if not orthonormal or np.dot(array[0], _cross(array[1], array[2])) < 0:
        raise ValueError(f"{name} must be a rotation matrix")
    return array


_IDENTITY3 = np.eye(3)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two (3,) vectors without its broadcasting machinery (10 times faster)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


class PandaKinematics:
    """Forward and inverse kinematics of the Panda's grasp frame, with collision checks.

    Parameters
    ----------
    urdf : path, optional
        Defaults to :func:`panda_urdf`.
    finger_opening : float
        Opening of each finger (metres, 0 to 0.04) in the collision model.
    board_extent : (x_min, x_max, y_min, y_max)
        Area of the board, metres; its top is z = 0 and it is 2 cm thick.
    """

    def __init__(
        self,
        urdf: str | Path | None = None,
        finger_opening: float = 0.04,
        board_extent: Sequence[float] = (0.2, 0.9, -0.45, 0.45),
    ) -> None:
        urdf = Path(urdf) if urdf is not None else panda_urdf()
        if not urdf.is_file():
            raise ValueError(f"urdf {urdf} does not exist")
        full = pin.buildModelFromUrdf(str(urdf))
        # The URDF's meshes are "package://meshes/...": the package root is the URDF's folder.
        geometry = pin.buildGeomFromUrdf(
            full, str(urdf), pin.COLLISION, package_dirs=[str(urdf.parent)]
        )
        reference = pin.neutral(full)
        locked = []
        for name in FINGER_JOINTS:
            joint = full.getJointId(name)
            reference[full.joints[joint].idx_q] = finger_opening
            locked.append(joint)
        self.model, self.geometry = pin.buildReducedModel(full, geometry, locked, reference)
        self.data = self.model.createData()
        self.frame_id = self.model.getFrameId(GRASP_FRAME)
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self.n_joints = self.model.nq
        self._robot_geometries = self.geometry.ngeoms
        self._board_extent = finite_array(board_extent, "board_extent", (4,))
        self._obstacle_ids: list[int] = []
        self.set_pegs(())

    # -- kinematics -------------------------------------------------------------------------

    def fk(self, q: Sequence[float]) -> np.ndarray:
        """Pose of the grasp frame in the base frame.

        Parameters
        ----------
        q : array_like, shape (7,)

        Returns
        -------
        T : ndarray, shape (4, 4)
        """
        q = finite_array(q, "q", (self.n_joints,))
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.frame_id].homogeneous.copy()

    def within_limits(self, q: np.ndarray) -> bool:
        return bool(np.all(q >= self.lower - 1e-9) and np.all(q <= self.upper + 1e-9))

    def ik(
        self,
        position: Sequence[float],
        orientation: np.ndarray | Sequence[float] | None = None,
        q0: Sequence[float] | None = None,
        max_iterations: int = 200,
        tolerance: float = 1e-4,
        damping: float = 1e-3,
    ) -> IKResult:
        """Damped-least-squares inverse kinematics from one seed.

        Parameters
        ----------
        position : array_like, shape (3,)
            Target of the grasp frame, base frame, metres.
        orientation : ndarray, shape (3, 3) or (4,) xyzw, optional
            Defaults to :data:`DOWN`, the gripper pointing down.
        q0 : array_like, shape (7,), optional
            Seed; defaults to :data:`READY_Q`.
        tolerance : float
            Success when the position error is below it (metres) and the
            orientation error below ``10 * tolerance`` (radians).
        damping : float
            ``lambda`` of ``dq = J^T (J J^T + lambda^2 I)^-1 e``.

        Returns
        -------
        IKResult
            ``q`` always within the joint limits.
        """
        target = finite_array(position, "position", (3,))
        rotation = DOWN if orientation is None else _rotation(orientation, "orientation")
        q = READY_Q.copy() if q0 is None else finite_array(q0, "q0", (self.n_joints,)).copy()
        if max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
        q = np.clip(q, self.lower, self.upper)
        model, data, frame = self.model, self.data, self.frame_id
        regulariser = damping**2 * np.eye(6)
        error = np.zeros(6)
        iterations = 0
        # Called at every physics step along a path, mostly converging in one step from the
        # previous solution, so the fixed costs count: scalar norms, not np.linalg.norm.
        while True:
            jacobian = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
            placement = data.oMf[frame]
            error[:3] = target - placement.translation
            error[3:] = pin.log3(rotation @ placement.rotation.T)
            position_error = math.sqrt(error[:3] @ error[:3])
            orientation_error = math.sqrt(error[3:] @ error[3:])
            converged = position_error < tolerance and orientation_error < 10 * tolerance
            if converged or iterations == max_iterations:
                break
            step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + regulariser, error)
            largest = np.abs(step).max()
            if largest > 0.5:  # far from the target the linearisation is poor: take smaller steps
                step *= 0.5 / largest
            q = np.clip(q + step, self.lower, self.upper)
            iterations += 1
        return IKResult(q, bool(converged), position_error, iterations, orientation_error)

    # -- collisions -------------------------------------------------------------------------

    def set_pegs(self, pegs: Sequence[PegShape | dict], margin: float = 0.005) -> None:
        """Replace the obstacles of the collision checks: these pegs and the board.

        Parameters
        ----------
        pegs : sequence of PegShape or mappings
            With ``position`` and optionally ``radius`` and ``height`` (other keys such
            as ``color`` are ignored): the Observation's and the ground truth's pegs.
        margin : float
            Added to each peg's radius and height, metres.
        """
        import coal  # pinocchio's collision library, installed with pin

        for geometry_id in reversed(self._obstacle_ids):
            self.geometry.removeGeometryObject(self.geometry.geometryObjects[geometry_id].name)
        self.geometry.removeAllCollisionPairs()
        shapes = [_peg_shape(peg, f"pegs[{i}]") for i, peg in enumerate(pegs)]
        x_min, x_max, y_min, y_max = self._board_extent
        thickness = 0.02
        board = pin.GeometryObject(
            "board",
            0,
            0,
            pin.SE3(
                np.eye(3), np.array([(x_min + x_max) / 2, (y_min + y_max) / 2, -thickness / 2])
            ),
            coal.Box(x_max - x_min, y_max - y_min, thickness),
        )
        ids = [self.geometry.addGeometryObject(board)]
        for i, peg in enumerate(shapes):
            foot = finite_array(peg.position, f"pegs[{i}].position", (3,))
            height = peg.height + margin
            cylinder = coal.Cylinder(peg.radius + margin, height)
            centre = foot + np.array([0.0, 0.0, height / 2])
            ids.append(
                self.geometry.addGeometryObject(
                    pin.GeometryObject(f"peg_{i}", 0, 0, pin.SE3(np.eye(3), centre), cylinder)
                )
            )
        self._obstacle_ids = ids
        for link in range(self._robot_geometries):
            name = self.geometry.geometryObjects[link].name.rsplit("_", 1)[0]
            for obstacle in ids:
                if obstacle == ids[0] and name in _BOARD_EXEMPT:
                    continue
                self.geometry.addCollisionPair(pin.CollisionPair(link, obstacle))
        self.geometry_data = pin.GeometryData(self.geometry)
        self.pegs = shapes

    def in_collision(self, q: Sequence[float]) -> bool:
        """Whether a link at ``q`` (7,) touches a peg or the board."""
        q = finite_array(q, "q", (self.n_joints,))
        return bool(
            pin.computeCollisions(self.model, self.data, self.geometry, self.geometry_data, q, True)
        )

    def _collides(self, q: np.ndarray, reject: Callable[[np.ndarray], bool] | None) -> bool:
        return self.in_collision(q) or (reject is not None and bool(reject(q)))

    def sample_ik(
        self,
        position: Sequence[float],
        orientation: np.ndarray | Sequence[float] | None = None,
        q_prev: Sequence[float] | None = None,
        n_samples: int = 6,
        spread: float = 0.6,
        rng: np.random.Generator | None = None,
        max_iterations: int = 100,
        reject: Callable[[np.ndarray], bool] | None = None,
    ) -> IKResult:
        """Collision-free IK by random sampling of seeds, nearest to ``q_prev`` wins.

        Seeds: ``q_prev`` itself, then ``n_samples`` random configurations, half
        drawn around ``q_prev`` (normal, ``spread`` radians) and half uniformly
        within the joint limits (these get a third of ``max_iterations``: from far
        away DLS either converges quickly or stalls against a limit). Each is solved with :meth:`ik`; a solution is kept
        if it converged and no link collides with the pegs or the board. Sampling
        stops early once the ``q_prev`` seed itself gives a valid solution that moved
        less than ``spread / 2`` (nothing random can be nearer in practice).
        ``reject(q)``, when given, is one more collision test a solution must pass (another
        arm's links, which this model does not hold).

        Returns
        -------
        IKResult
            The valid solution nearest ``q_prev`` (``collision_free=True``), or the
            best failure (``success=False``).
        """
        target = finite_array(position, "position", (3,))
        previous = (
            READY_Q.copy() if q_prev is None else finite_array(q_prev, "q_prev", (self.n_joints,))
        )
        if n_samples < 0:
            raise ValueError(f"n_samples must be >= 0, got {n_samples}")
        rng = np.random.default_rng(0) if rng is None else rng
        valid: list[IKResult] = []
        best_failure: IKResult | None = None
        total_iterations = 0
        for k in range(n_samples + 1):
            if k == 0:
                seed = previous
            elif k % 2:
                seed = np.clip(
                    previous + rng.normal(0.0, spread, self.n_joints), self.lower, self.upper
                )
            else:
                seed = rng.uniform(self.lower, self.upper)
            # A uniform seed either converges quickly or is stuck against the limits.
            budget = max_iterations if k % 2 or k == 0 else max(max_iterations // 3, 1)
            result = self.ik(target, orientation, seed, max_iterations=budget)
            total_iterations += result.iterations
            if result.success and not self._collides(result.q, reject):
                valid.append(result)
                if k == 0 and np.abs(result.q - previous).max() < spread / 2:
                    break
            elif best_failure is None or result.error < best_failure.error:
                best_failure = result
        if not valid:
            return IKResult(
                best_failure.q,
                False,
                best_failure.error,
                total_iterations,
                best_failure.orientation_error,
                collision_free=not self._collides(best_failure.q, reject),
            )
        nearest = min(valid, key=lambda r: float(np.linalg.norm(r.q - previous)))
        return IKResult(
            nearest.q, True, nearest.error, total_iterations, nearest.orientation_error, True
        )

    def cartesian_to_joint_path(
        self,
        x_path: np.ndarray,
        q0: Sequence[float],
        orientation: np.ndarray | Sequence[float] | None = None,
        max_joint_step: float = 0.25,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """Joint configurations following a Cartesian path of the grasp frame.

        Each waypoint is solved with :meth:`sample_ik` seeded by the previous
        configuration, so the joint path stays on one IK branch.

        Parameters
        ----------
        x_path : ndarray, shape (n, 3)
            Grasp-frame positions (e.g. ``DMP.rollout(...).x``).
        q0 : array_like, shape (7,)
            The current joints; the first waypoint is reached from there.
        orientation : optional
            Fixed orientation along the path, as in :meth:`ik`.
        max_joint_step : float
            Largest joint change allowed between consecutive waypoints, radians.

        Returns
        -------
        q_path : ndarray, shape (n, 7)

        Raises
        ------
        JointPathError
            If a waypoint has no collision-free solution or needs a jump larger than
            ``max_joint_step`` (the message says which waypoint and how large).
        """
        path = np.asarray(x_path, dtype=float)
        if path.ndim != 2 or path.shape[1] != 3 or len(path) == 0:
            raise ValueError(f"x_path must have shape (n, 3), got {path.shape}")
        if not np.all(np.isfinite(path)):
            raise ValueError("x_path contains non-finite values")
        previous = finite_array(q0, "q0", (self.n_joints,))
        if max_joint_step <= 0:
            raise ValueError(f"max_joint_step must be positive, got {max_joint_step}")
        rng = np.random.default_rng(0) if rng is None else rng
        joints = np.empty((len(path), self.n_joints))
        for i, waypoint in enumerate(path):
            result = self.sample_ik(waypoint, orientation, previous, rng=rng)
            if not result.success:
                raise JointPathError(
                    f"waypoint {i} {waypoint.round(4).tolist()} has no collision-free IK solution "
                    f"(best error {result.error:.2e} m)",
                    i,
                    float("nan"),
                )
            jump = float(np.abs(result.q - previous).max())
            if jump > max_joint_step:
                raise JointPathError(
                    f"waypoint {i} needs a joint jump of {jump:.3f} rad > max_joint_step "
                    f"{max_joint_step} rad",
                    i,
                    jump,
                )
            joints[i] = previous = result.q
        return joints
