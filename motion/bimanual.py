"""Two Pandas on one board: each arm's kinematics in the world frame, arm-arm collisions, reach.

:class:`ArmKinematics` is a :class:`~motion.kinematics.PandaKinematics` whose base stands at a
placement in the world frame (the board's frame: its top is z = 0): targets, pegs and the
board are given in world coordinates and converted to the arm's base frame, where pinocchio
works. :func:`arms_collide` checks one arm's collision meshes against the other's (coal), so
a sampled IK can refuse configurations that touch the other arm (``sample_ik(...,
reject=...)``). :meth:`ArmKinematics.reaches` is the arm's kinematic workspace: a list of
poses is reached when every one has a collision-free IK solution.

Placements read as frames, pinocchio's way: ``wMb`` is the base in the world, ``bMg`` a
geometry in the base frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from motion._validation import finite_array
from motion.kinematics import DOWN, READY_Q, IKResult, PandaKinematics, PegShape

__all__ = ["ArmKinematics", "LinkShape", "arms_collide", "touching_links"]


def _yaw_rotation(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class LinkShape:
    """One collision geometry of an arm placed in the world: for :func:`arms_collide`.

    ``center`` (3,) and ``radius`` bound it (a sphere around its local bounding box), so
    far-apart pairs are skipped before coal's exact test.
    """

    name: str
    geometry: object  # coal.CollisionGeometry
    placement: pin.SE3
    center: np.ndarray
    radius: float


class ArmKinematics:
    """A Panda whose base stands at ``base_position`` (3,), turned by ``base_yaw`` about z.

    Parameters
    ----------
    name : str
        The arm's name (``"left"``, ``"right"``).
    base_position : array_like, shape (3,)
        World position of the base (``panda_link0``'s origin), metres.
    base_yaw : float
        Rotation of the base about the world z axis, radians (its x axis, the Panda's front,
        points at ``(cos yaw, sin yaw, 0)``).
    board_extent : (x_min, x_max, y_min, y_max)
        The board in the world frame, top at z = 0. The arm's collision model holds its
        bounding box in the base frame, which is the board itself when ``base_yaw`` is a
        multiple of pi/2.
    finger_opening : float
        Opening of each finger in the collision model, metres.
    """

    def __init__(
        self,
        name: str,
        base_position: Sequence[float],
        base_yaw: float,
        board_extent: Sequence[float],
        finger_opening: float = 0.04,
    ) -> None:
        position = finite_array(base_position, "base_position", (3,))
        extent = finite_array(board_extent, "board_extent", (4,))
        self.name = name
        self.wMb = pin.SE3(_yaw_rotation(float(base_yaw)), position)
        corners = np.array([[x, y, 0.0] for x in extent[:2] for y in extent[2:]])
        local = np.array([self.to_base(c) for c in corners])
        self.panda = PandaKinematics(
            finger_opening=finger_opening,
            board_extent=(
                local[:, 0].min(),
                local[:, 0].max(),
                local[:, 1].min(),
                local[:, 1].max(),
            ),
        )
        self.lower, self.upper = self.panda.lower, self.panda.upper
        robot = self.panda.geometry.geometryObjects[: self.panda._robot_geometries]
        for geometry in robot:
            geometry.geometry.computeLocalAABB()
        self._robot = list(robot)
        self._shapes_at: tuple[bytes, list[LinkShape]] | None = None  # the last link_shapes
        self._shoulder, self._hand_length, self._wrist_reach = _reach_bound(self.panda)

    # -- frames -----------------------------------------------------------------------------

    def to_base(self, point: Sequence[float]) -> np.ndarray:
        """World point (3,) in the base frame."""
        return self.wMb.actInv(finite_array(point, "point", (3,)))

    def _rotation_to_base(self, rotation: np.ndarray | None) -> np.ndarray:
        rotation = DOWN if rotation is None else np.asarray(rotation, dtype=float)
        return self.wMb.rotation.T @ rotation

    # -- kinematics -------------------------------------------------------------------------

    def fk(self, q: Sequence[float]) -> np.ndarray:
        """Pose (4, 4) of the grasp frame in the world frame."""
        return self.wMb.homogeneous @ self.panda.fk(q)

    def ik(
        self,
        position: Sequence[float],
        orientation: np.ndarray | None = None,
        q0: Sequence[float] | None = None,
        **options: float,
    ) -> IKResult:
        """:meth:`PandaKinematics.ik` for a world-frame target (orientation (3, 3), default
        pointing down)."""
        return self.panda.ik(
            self.to_base(position), self._rotation_to_base(orientation), q0, **options
        )

    def sample_ik(
        self,
        position: Sequence[float],
        orientation: np.ndarray | None = None,
        q_prev: Sequence[float] | None = None,
        rng: np.random.Generator | None = None,
        reject: Callable[[np.ndarray], bool] | None = None,
        n_samples: int = 6,
    ) -> IKResult:
        """:meth:`PandaKinematics.sample_ik` for a world-frame target, collision-free against
        the board, the pegs and whatever ``reject(q)`` refuses (e.g. the other arm)."""
        return self.panda.sample_ik(
            self.to_base(position),
            self._rotation_to_base(orientation),
            q_prev=q_prev,
            n_samples=n_samples,
            rng=rng,
            reject=reject,
        )

    def set_pegs(self, pegs: Sequence[PegShape | Mapping]) -> None:
        """The pegs (world frame: ``PegShape`` or mappings with ``position``, optionally
        ``radius`` and ``height``) as obstacles of this arm's collision checks."""
        shapes = []
        for i, peg in enumerate(pegs):
            if isinstance(peg, PegShape):
                position, radius, height = peg.position, peg.radius, peg.height
            else:
                position = peg["position"]
                radius = peg.get("radius") or PegShape.radius
                height = peg.get("height") or PegShape.height
            local = self.to_base(finite_array(position, f"pegs[{i}].position", (3,)))
            shapes.append(PegShape(tuple(local), radius=radius, height=height))
        self.panda.set_pegs(shapes)

    def in_collision(self, q: Sequence[float]) -> bool:
        """Whether a link at ``q`` (7,) touches a peg or the board."""
        return self.panda.in_collision(q)

    def within_limits(self, q: np.ndarray) -> bool:
        return self.panda.within_limits(q)

    def beyond_reach(self, position: Sequence[float], rotation: np.ndarray | None = None) -> bool:
        """Whether no configuration puts the grasp frame at this world pose: a necessary
        condition of reach, exact, for skipping IK that cannot succeed (see
        :func:`_reach_bound`)."""
        target = self.to_base(position)
        axis = self._rotation_to_base(rotation)[:, 2]
        wrist = target - self._hand_length * axis  # panda_joint7's origin
        return float(np.linalg.norm(wrist - self._shoulder)) > self._wrist_reach

    def reaches(
        self,
        poses: Sequence[tuple[Sequence[float], np.ndarray]],
        q_seed: Sequence[float] | None = None,
        reject: Callable[[np.ndarray], bool] | None = None,
    ) -> bool:
        """Whether every pose ``(position (3,), rotation (3, 3))`` (world frame) has a
        collision-free IK solution: the arm's kinematic workspace holds them.

        Each pose is solved from ``q_seed`` (default: the Panda's ready pose) and from the
        previous pose's solution, with a fixed sampling seed, so the answer depends only on
        the poses.
        """
        if any(self.beyond_reach(position, rotation) for position, rotation in poses):
            return False
        rng = np.random.default_rng(0)
        q = READY_Q.copy() if q_seed is None else finite_array(q_seed, "q_seed", (7,))
        for position, rotation in poses:
            result = self.sample_ik(position, rotation, q_prev=q, rng=rng, reject=reject)
            if not result.success:
                return False
            q = result.q
        return True

    # -- arm against arm --------------------------------------------------------------------

    def link_shapes(self, q: Sequence[float]) -> list[LinkShape]:
        """The arm's collision geometries placed in the world at ``q`` (7,).

        The last configuration's are kept: a sampled IK tests its candidates against one
        configuration of the other arm, and an arm at rest is checked at the same one."""
        q = finite_array(q, "q", (self.panda.n_joints,))
        key = q.tobytes()
        if self._shapes_at is not None and self._shapes_at[0] == key:
            return list(self._shapes_at[1])
        panda = self.panda
        pin.updateGeometryPlacements(
            panda.model, panda.data, panda.geometry, panda.geometry_data, q
        )
        shapes = []
        for index, geometry in enumerate(self._robot):
            wMg = self.wMb * panda.geometry_data.oMg[index]
            shape = geometry.geometry
            shapes.append(
                LinkShape(
                    geometry.name,
                    shape,
                    wMg,
                    wMg.act(np.asarray(shape.aabb_center, dtype=float)),
                    float(shape.aabb_radius),
                )
            )
        self._shapes_at = (key, shapes)
        return list(shapes)


def _reach_bound(panda: PandaKinematics) -> tuple[np.ndarray, float, float]:
    """The Panda's reach as three numbers from its model: the shoulder (panda_joint2's
    origin, (3,), base frame), the distance from panda_joint7's origin to the grasp frame
    along joint 7's axis, and the largest distance from the shoulder to joint 7's origin.

    Joint 2's origin lies on joint 1's axis, so it does not move. Joints 3 to 6 chain two
    rigid segments, shoulder to joint 4's origin and joint 4's to joint 6's, whatever the
    joints do, so joint 6's origin is at most their sum from the shoulder; joint 7's origin
    is a fixed offset (8.8 cm) from joint 6's. The grasp frame lies on joint 7's axis, which
    is the grasp frame's z axis. Each length is measured at the ready pose.
    """
    model, data = panda.model, panda.model.createData()
    pin.framesForwardKinematics(model, data, READY_Q)
    origin = {
        k: data.oMi[model.getJointId(f"panda_joint{k}")].translation.copy() for k in (2, 4, 6, 7)
    }
    grasp = data.oMf[panda.frame_id]
    hand_length = float((grasp.translation - origin[7]) @ grasp.rotation[:, 2])
    segments = np.linalg.norm(origin[4] - origin[2]) + np.linalg.norm(origin[6] - origin[4])
    offset = np.linalg.norm(origin[7] - origin[6])
    return origin[2], hand_length, float(segments + offset) + 1e-6


def arms_collide(
    first: ArmKinematics, q_first: Sequence[float], second: ArmKinematics, q_second: Sequence[float]
) -> bool:
    """Whether any link of ``first`` at ``q_first`` touches a link of ``second`` at ``q_second``.

    Pairs whose bounding spheres are apart are skipped; the rest go to coal's exact
    mesh-mesh test (about 0.1 ms a pair).
    """
    return bool(touching_links(first, q_first, second, q_second, first_only=True))


def touching_links(
    first: ArmKinematics,
    q_first: Sequence[float],
    second: ArmKinematics,
    q_second: Sequence[float],
    first_only: bool = False,
) -> list[tuple[str, str]]:
    """The pairs of link geometries (``first``'s, ``second``'s) that touch, by name."""
    import coal  # pinocchio's collision library, installed with pin

    request, result = coal.CollisionRequest(), coal.CollisionResult()
    ours, theirs = first.link_shapes(q_first), second.link_shapes(q_second)
    # every pair's bounding spheres in one array operation; coal's exact test runs only for
    # the pairs whose spheres meet, row by row as the nested loops would take them
    centres = np.array([a.center for a in ours]), np.array([b.center for b in theirs])
    radii = np.array([a.radius for a in ours]), np.array([b.radius for b in theirs])
    gaps = np.linalg.norm(centres[0][:, None] - centres[1][None], axis=2)
    close = np.argwhere(gaps <= radii[0][:, None] + radii[1][None])  # in the loops' order
    touching = []
    for i, j in close:
        a, b = ours[i], theirs[j]
        result.clear()
        coal.collide(
            a.geometry,
            coal.Transform3s(a.placement.rotation, a.placement.translation),
            b.geometry,
            coal.Transform3s(b.placement.rotation, b.placement.translation),
            request,
            result,
        )
        if result.isCollision():
            touching.append((a.name, b.name))
            if first_only:
                return touching
    return touching
