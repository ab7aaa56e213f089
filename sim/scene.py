"""The simulated peg-and-ring scene: a Franka Panda, a board, three pegs, three rings, a camera.

Every pybullet call goes through the scene's own ``BulletClient`` (DIRECT mode) and every
random draw through its own ``numpy.random.Generator``, so several scenes live side by side
in one process and one seed gives one scene and one physics trajectory, step by step.

Frames: pybullet's world frame is the robot base frame; the Panda's base is at the origin and
the board's top surface is the plane z = 0. Positions are metres, quaternions ``(x, y, z, w)``.

Geometry (why these numbers):

- Pegs: cylinders of radius ``PEG_RADIUS`` = 1 cm and height ``PEG_HEIGHT`` = 10 cm, fixed to
  the board (the training board's pegs).
- Rings: tori with centreline radius ``RING_RADIUS`` = 3 cm and tube radius
  ``RING_TUBE_RADIUS`` = 8 mm, so the outer radius is 3.8 cm and the hole radius 2.2 cm. Over
  a 1 cm peg that leaves 12 mm of clearance in every direction, several times the few
  millimetres of error a released ring has in position, and room for a ring that tilts while
  it falls. A rim grasp straddles the tube (16 mm thick) with one finger in the hole and one
  outside; see ``FINGER_OPEN`` for why the hand opens to 6 cm, not its full 8 cm.
- Ring collision is a compound of ``RING_PIECES`` capsules along the centreline (convex
  pieces; no run-time convex decomposition); the visual is a smooth torus mesh made in code.

Grasping a ring (how the worker should do it): the fingers close along the hand's y axis, so
for a rim grasp the gripper points down with its y axis along the ring's radius at the grasp
point (a pinch turned by pi is the same grasp: pick the wrist yaw nearer ``START_Q``'s), with
``panda_grasptarget`` at ``RIM_GRASP_HEIGHT`` above the board, then ``close_gripper()``.
The hold is a pure friction grasp, no constraint (:mod:`sim.arm`). Measured with tests/sim/test_scene.py's helpers: carried at up to 0.8 m/s (min-jerk, about
2 m/s^2) the ring keeps its pose in the hand to 0.1 mm and stays level to 3 degrees.

Faults: ``inject_drop()`` lets the grip force fail until the ring has left the fingers (it
falls physically; the gripper command stays ``"closed"``); ``move_ring()`` places a ring that
lies on the board elsewhere with ``resetBasePositionAndOrientation`` (an external agent's move
is the injected fault, so it is not simulated).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import sys
from collections.abc import Iterable, Iterator, Sequence
from typing import Self

import numpy as np
import pybullet
import pybullet_data
from pybullet_utils.bullet_client import BulletClient

from sim.arm import PandaArm

logger = logging.getLogger(__name__)

DT = 1.0 / 240.0
"""Physics time step, seconds."""

COLORS = ("red", "green", "blue")
_RGBA = {
    "red": (0.85, 0.08, 0.08, 1.0),
    "green": (0.08, 0.65, 0.12, 1.0),
    "blue": (0.08, 0.22, 0.90, 1.0),
}
_BOARD_RGBA = (0.78, 0.78, 0.76, 1.0)

PEG_RADIUS = 0.010
PEG_HEIGHT = 0.100
RING_RADIUS = 0.030
"""Radius of the ring's centreline (the circle through the tube's centre), metres."""
RING_TUBE_RADIUS = 0.008
RING_OUTER_RADIUS = RING_RADIUS + RING_TUBE_RADIUS
RING_HOLE_RADIUS = RING_RADIUS - RING_TUBE_RADIUS
RING_MASS = 0.02
"""Kilograms: a light silicone ring."""
RING_PIECES = 12
ON_PEG_TOLERANCE = 0.003
"""Slack on the hole clearance when judging ``on_peg`` (a ring leaning on its peg), metres."""

RIM_GRASP_HEIGHT = 0.009
"""Height of ``panda_grasptarget`` above the board for a grasp of a ring lying flat.

The finger tips reach 7 mm below ``panda_grasptarget`` and their flat pads are the lowest
18 mm of each finger: at this height the tips clear the board by about 2 mm and the pads cover
the tube's whole height (0 to 16 mm), so they squeeze it across its centre and do not wedge
under or over it (a wedge tilts the ring in the hand).
"""

WORKSPACE_X = (0.35, 0.65)
WORKSPACE_Y = (-0.25, 0.25)
"""Where ring centres and pegs are placed, metres in the base frame."""

# The board is larger than the workspace so that, seen from the camera, it is the one
# dominant plane; it starts 20 cm in front of the base so it never touches the Panda.
_BOARD_CENTER = (0.55, 0.0)
_BOARD_HALF_EXTENTS = (0.35, 0.45, 0.015)

# Minimum clear distances between footprints when placing objects.
_FINGER_CLEARANCE = 0.04  # room for the outer finger (and the hand) beside a ring's rim
_PEG_SPACING = 0.12  # centre to centre; carrying uses an 8 cm obstacle radius around pegs
_MAX_PLACEMENT_DRAWS = 10000
HAND_HALF_EXTENTS = (0.032, 0.104)
"""Half the Panda hand's footprint (metres) across and along the fingers' closing direction:
the largest |x| and |y| of ``panda_hand``'s collision mesh (6.3 cm by 20.4 cm). Its underside
is 3.9 cm above ``panda_grasptarget``, so at a rim grasp it reaches far below a peg's top: no
peg may stand under it. The layouts and the executor's grasp planning both use this."""
_HAND_CLEARANCE = 0.01  # a layout keeps this between the hand's footprint and a peg

FINGER_OPEN = 0.03
"""Finger joint position when open (each finger), metres: a 6 cm opening.

The Panda opens to 8 cm, but then the inner finger of a rim grasp (each fingertip is 14 mm
thick and 21 mm wide) lands on the far side of the ring's hole, which is 5 to 6.8 cm from the
grasp point. At 6 cm the inner finger keeps 5 mm from the far side and both fingers keep 22 mm
from the tube being grasped, room for the approach's error.
"""
_RING_FRICTION = {"lateralFriction": 1.0, "spinningFriction": 0.002, "rollingFriction": 0.002}
RING_SLEEP_THRESHOLD = 1e-4
"""A ring whose squared speeds (m^2/s^2 + rad^2/s^2) stay below this for 2 s goes to sleep.

A ring at rest on the board jitters at about 3 mm/s; each lying ring holds about 24 contact
points with the board, which the solver would otherwise iterate over at every step (with three
rings at rest a step cost 2.7 ms, asleep 0.25 ms). pybullet's default of 0.05 (|v| < 22 cm/s)
could freeze a ring that is still sliding; 1e-4 means slower than 1 cm/s. A sleeping ring
wakes when something awake touches it (the fingers, a falling ring) or when it is moved.
"""

# START_Q puts panda_grasptarget at (0.40, 0.00, 0.30) with the gripper pointing straight down
# (its z axis along -z of the base, orientation quaternion (1, 0, 0, 0)) and the fingers closing
# along the base's y axis. Computed once by least squares on pybullet's forward kinematics over
# joints 2, 4 and 6 with joints 1, 3, 5 at zero and joint 7 at pi/4 (residual below 0.02 mm);
# tests/sim/test_scene.py checks it.
START_Q = np.array([0.0, -0.4207, 0.0, -2.5762, 0.0, 2.1555, 0.7854])
START_EE_POSITION = np.array([0.40, 0.0, 0.30])
EE_DOWN_QUATERNION = np.array([1.0, 0.0, 0.0, 0.0])
"""Orientation (x, y, z, w) of ``panda_grasptarget`` pointing down, fingers closing along y."""


@dataclasses.dataclass(frozen=True)
class CameraFrame:
    """One RGB-D frame of the scene camera.

    Attributes
    ----------
    rgb : ndarray, shape (height, width, 3), uint8
    depth : ndarray, shape (height, width), float
        Metric depth along the optical axis (the OpenCV camera's z), NaN where nothing is seen.
    K : ndarray, shape (3, 3)
        Pinhole intrinsics; pixel (u, v) = (column, row) with integer pixel centres.
    T_base_camera : ndarray, shape (4, 4)
        Camera pose in the base frame, OpenCV convention (z forward, x right, y down).
    """

    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    T_base_camera: np.ndarray
    width: int
    height: int


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    """A fixed pinhole RGB-D camera rendered with pybullet's TinyRenderer.

    The default is the scene's camera: an Intel RealSense D415 (the paper's camera) in its
    640x480 depth mode, a 4:3 mode of the D400 series' image-format table. Field of view:
    Intel gives the D415's depth FOV (HD 16:9) as 65 deg x 40 deg (H x V, +-2 deg; D400 series
    product family datasheet, document 337029, and the D415 product page); a D400 comparison
    table lists 63.4 deg x 40.4 deg, and its range as 0.16 m to 10 m. The vertical 40 deg is
    common to both and the 4:3 mode keeps it (cropping the sides). pybullet takes the vertical
    FOV and square pixels.

    It is rendered at half that resolution, 320x240 (fx = fy = 120 / tan(20 deg) = 329.7 px,
    2.8 mm per pixel at 0.9 m): perception used every second row and column of the 640x480
    frame, so it gets the same point cloud, and TinyRenderer's time goes with the pixels it
    fills (a 640x480 frame cost 4 times a 320x240 one here).

    Placement: in front of the board, facing the robot, about 0.9 m from the workspace centre,
    so the whole workspace, the pegs' tops and the gripper above the board are in view.
    """

    width: int = 320
    height: int = 240
    vfov_deg: float = 40.0
    near: float = 0.10
    far: float = 3.0
    eye: tuple[float, float, float] = (1.12, 0.0, 0.72)
    target: tuple[float, float, float] = (0.45, 0.0, 0.14)

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if not 0.0 < self.vfov_deg < 180.0:
            raise ValueError(f"vfov_deg must be in (0, 180), got {self.vfov_deg}")
        if not 0.0 < self.near < self.far:
            raise ValueError(f"need 0 < near < far, got {self.near}, {self.far}")

    @property
    def K(self) -> np.ndarray:
        """Intrinsics (3, 3) of the rendered image."""
        return camera_intrinsics(self.width, self.height, self.vfov_deg)

    @property
    def T_base_camera(self) -> np.ndarray:
        """Pose (4, 4) in the base frame, OpenCV convention."""
        return look_at_pose(self.eye, self.target)

    def render(self, client: BulletClient) -> CameraFrame:
        """Render what ``client``'s world shows this camera: RGB, metric depth, K, pose."""
        view = client.computeViewMatrix(self.eye, self.target, (0.0, 0.0, 1.0))
        projection = client.computeProjectionMatrixFOV(
            self.vfov_deg, self.width / self.height, self.near, self.far
        )
        _, _, rgba, zbuffer, _ = client.getCameraImage(
            self.width,
            self.height,
            view,
            projection,
            lightDirection=(0.3, 0.2, 1.0),
            shadow=0,
            renderer=pybullet.ER_TINY_RENDERER,
            flags=pybullet.ER_NO_SEGMENTATION_MASK,
        )
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)
        zbuffer = np.asarray(zbuffer, dtype=float).reshape(self.height, self.width)
        return CameraFrame(
            rgb=np.ascontiguousarray(rgba[:, :, :3]),
            depth=depth_from_zbuffer(zbuffer, self.near, self.far),
            K=self.K,
            T_base_camera=self.T_base_camera,
            width=self.width,
            height=self.height,
        )


SCENE_CAMERA = CameraConfig()


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where a seed puts things: xy (2,) of each peg and ring centre, and each ring's yaw."""

    peg_xy: dict[str, np.ndarray]
    ring_xy: dict[str, np.ndarray]
    ring_yaw: dict[str, float]


@contextlib.contextmanager
def _stdout_silenced() -> Iterator[None]:
    """Keep the native ``argv[0]=`` line pybullet prints on connect out of our stdout."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def torus_mesh(
    radius: float, tube_radius: float, segments: int = 48, tube_segments: int = 16
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A closed torus around the z axis.

    Returns
    -------
    vertices : ndarray, shape (segments * tube_segments, 3)
    normals : ndarray, shape (segments * tube_segments, 3)
    triangles : ndarray, shape (2 * segments * tube_segments, 3), int
        Vertex indices, counter-clockwise seen from outside.
    """
    u = np.arange(segments) * (2.0 * np.pi / segments)
    v = np.arange(tube_segments) * (2.0 * np.pi / tube_segments)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    normals = np.stack([np.cos(vv) * np.cos(uu), np.cos(vv) * np.sin(uu), np.sin(vv)], axis=-1)
    centre = np.stack([radius * np.cos(uu), radius * np.sin(uu), np.zeros_like(uu)], axis=-1)
    vertices = centre + tube_radius * normals
    i, j = np.meshgrid(np.arange(segments), np.arange(tube_segments), indexing="ij")
    a = i * tube_segments + j
    b = ((i + 1) % segments) * tube_segments + j
    c = ((i + 1) % segments) * tube_segments + (j + 1) % tube_segments
    d = i * tube_segments + (j + 1) % tube_segments
    triangles = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]).reshape(-1, 3)
    return vertices.reshape(-1, 3), normals.reshape(-1, 3), triangles


def _ring_pieces(radius: float, pieces: int) -> tuple[list, list, list]:
    """Capsules whose axes are the chords of the centreline: positions and orientations."""
    lengths, positions, orientations = [], [], []
    chord = 2.0 * radius * math.sin(math.pi / pieces)
    for k in range(pieces):
        angle = 2.0 * math.pi * (k + 0.5) / pieces
        # the chord's midpoint lies slightly inside the circle; its capsule's axis (pybullet's
        # capsules lie along their z axis) is the tangent there: rotate z onto x, then about z
        mid = radius * math.cos(math.pi / pieces)
        positions.append((mid * math.cos(angle), mid * math.sin(angle), 0.0))
        orientations.append(
            pybullet.getQuaternionFromEuler((0.0, math.pi / 2.0, angle + math.pi / 2.0))
        )
        lengths.append(chord)
    return lengths, positions, orientations


def _distance_order(xy: dict[str, np.ndarray]) -> list[str]:
    """Colors sorted by distance from the base in the xy-plane, ties by name (DESIGN's Rule-1)."""
    return sorted(xy, key=lambda color: (round(float(np.hypot(*xy[color])), 9), color))


def paper_grasp_point(ring_xy: np.ndarray) -> np.ndarray:
    """The paper's grasp point of a flat ring at ``ring_xy`` (2,): the point of its centreline
    nearest the base's x axis, (2,). Unique when ``|y| > RING_RADIUS``."""
    return np.array([ring_xy[0], ring_xy[1] - math.copysign(RING_RADIUS, ring_xy[1])])


def hand_clears_pegs(
    grasp_xy: np.ndarray, pegs_xy: np.ndarray, half_extents: Sequence[float]
) -> bool:
    """Whether the hand's footprint, a rectangle of ``half_extents`` (x, y) centred at
    ``grasp_xy`` (2,), keeps ``_HAND_CLEARANCE`` from every peg (n, 2; none: True)."""
    if len(pegs_xy) == 0:
        return True
    outside = np.maximum(np.abs(pegs_xy - grasp_xy) - np.array(half_extents), 0.0)
    return bool(np.linalg.norm(outside, axis=1).min() >= PEG_RADIUS + _HAND_CLEARANCE)


def sample_layout(rng: np.random.Generator) -> Layout:
    """Draw peg and ring positions and ring yaws until a valid layout comes up.

    Valid: every footprint inside the workspace, pegs at least ``_PEG_SPACING`` apart, rings
    and pegs apart by their radii plus room for a finger, and the rings' order (nearest to the
    base first) differing from the pegs' order, so the task is not a row of straight moves.
    Each ring also has a well-posed, collision-free grasp by the paper's rule (the rim point
    nearest the base's x axis): its centre is more than ``RING_RADIUS`` + 1 cm off the x axis,
    and the hand grasping there does not stand on a peg.
    """
    low = np.array([WORKSPACE_X[0], WORKSPACE_Y[0]])
    high = np.array([WORKSPACE_X[1], WORKSPACE_Y[1]])
    ring_gap = 2.0 * RING_OUTER_RADIUS + _FINGER_CLEARANCE
    ring_peg_gap = RING_OUTER_RADIUS + PEG_RADIUS + _FINGER_CLEARANCE
    for _ in range(_MAX_PLACEMENT_DRAWS):
        points = rng.uniform(low, high, size=(2 * len(COLORS), 2))
        yaws = rng.uniform(0.0, 2.0 * np.pi, size=len(COLORS))
        pegs, rings = points[: len(COLORS)], points[len(COLORS) :]
        if min(_pairwise(pegs)) < _PEG_SPACING or min(_pairwise(rings)) < ring_gap:
            continue
        if np.linalg.norm(rings[:, None] - pegs[None], axis=-1).min() < ring_peg_gap:
            continue
        if np.abs(rings[:, 1]).min() < RING_RADIUS + 0.01:
            continue
        # at the paper's grasp point the fingers close along the radius, i.e. along y
        if not all(
            hand_clears_pegs(paper_grasp_point(ring), pegs, HAND_HALF_EXTENTS) for ring in rings
        ):
            continue
        peg_xy = dict(zip(COLORS, pegs, strict=True))
        ring_xy = dict(zip(COLORS, rings, strict=True))
        if _distance_order(peg_xy) == _distance_order(ring_xy):
            continue
        return Layout(peg_xy, ring_xy, dict(zip(COLORS, map(float, yaws), strict=True)))
    raise RuntimeError(f"no valid layout in {_MAX_PLACEMENT_DRAWS} draws")


def _pairwise(points: np.ndarray) -> list[float]:
    n = len(points)
    return [float(np.linalg.norm(points[i] - points[j])) for i in range(n) for j in range(i + 1, n)]


class BulletWorld:
    """A scene's own pybullet world (``DIRECT``, one per scene so scenes never share state)
    and what every scene does with it: the physics settings, stepping, the camera, closing,
    and laying a ring elsewhere. A subclass builds its bodies in ``reset`` (after
    :meth:`_reset_world`), among them its ``rings`` (pybullet body ids by color), lists its
    arms in :meth:`_arms` and the bodies that never move in :meth:`_still_bodies`, says where
    a ring may lie (``is_free_place``) and sets its ``camera``."""

    rings: dict[str, int]
    camera: CameraConfig

    def __init__(self, seed: int) -> None:
        _check_seed(seed)
        with _stdout_silenced():
            self._client = BulletClient(connection_mode=pybullet.DIRECT)
        self._client.setAdditionalSearchPath(pybullet_data.getDataPath())
        self.reset(seed)

    @property
    def client(self) -> BulletClient:
        """The scene's pybullet client (for tests and tools, e.g. pybullet's own IK)."""
        return self._client

    def reset(self, seed: int) -> None:
        raise NotImplementedError

    def _reset_world(self, seed: int) -> None:
        """An empty world for ``seed``: its RNG, 240 Hz with 50 solver iterations and
        deterministic pair order (the same seed, the same physics at every step)."""
        _check_seed(seed)
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)
        c = self._client
        c.resetSimulation()
        c.setPhysicsEngineParameter(
            fixedTimeStep=DT, numSolverIterations=50, deterministicOverlappingPairs=1
        )
        c.setGravity(0.0, 0.0, -9.81)
        self._steps = 0
        self._still_frames: dict[CameraConfig, CameraFrame] = {}
        self._still_colors: dict[int, list[tuple[int, Sequence[float]]]] | None = None

    def _arms(self) -> Iterable[PandaArm]:
        raise NotImplementedError

    def _still_bodies(self) -> Iterable[int]:
        """The bodies that never move once built (the board, the pegs)."""
        raise NotImplementedError

    def is_free_place(self, color: str, xy: Sequence[float]) -> bool:
        raise NotImplementedError

    def _check_ring(self, color: str) -> None:
        if color not in self.rings:
            raise ValueError(f"color must be one of {list(self.rings)}, got {color!r}")

    def _lay_ring(self, color: str, xy: np.ndarray) -> np.ndarray:
        """Lay ring ``color`` flat at rest at ``xy`` (2,), which must be a free place
        (ValueError otherwise); returns ``xy``."""
        if not self.is_free_place(color, xy):
            raise ValueError(f"xy {xy.tolist()} is not a free place on the board for a ring")
        lay_flat(self._client, self.rings[color], xy, RING_TUBE_RADIUS)
        logger.info("move_ring: %s ring moved to %s", color, xy.tolist())
        return xy

    def _clear_of_rings(self, color: str, xy: np.ndarray, gap: float) -> bool:
        """Whether ``xy`` (2,) is at least ``gap`` from the centre of every ring but ``color``."""
        for other, ring in self.rings.items():
            other_xy = np.array(self._client.getBasePositionAndOrientation(ring)[0][:2])
            if other != color and np.linalg.norm(xy - other_xy) < gap:
                return False
        return True

    # -- camera --------------------------------------------------------------------------

    def render(self, camera: CameraConfig | None = None) -> CameraFrame:
        """What ``camera`` (default: the scene's ``camera``) sees now.

        The still bodies are drawn once per camera after each reset (every other body
        hidden, :meth:`_draw_still`) and left out of every later frame, which draws the arms
        and the rings alone; each pixel then shows the nearer of the two surfaces. Without
        shadows TinyRenderer's pixel is its nearest surface's, so the result is the frame of
        the whole scene, pixel for pixel (tests check it), at about half its cost: the board
        fills most of the image (12 ms of ring_transfer's 31 ms frame, its eight pegs 7 ms,
        measured on the 2-core machine).
        """
        camera = self.camera if camera is None else camera
        still = self._still_frames.get(camera)
        if still is None:
            still = self._still_frames[camera] = self._draw_still(camera)
        return nearer_surface(still, camera.render(self._client))

    def _draw_still(self, camera: CameraConfig) -> CameraFrame:
        """The still bodies alone as ``camera`` sees them, drawn with every other body
        hidden; afterwards they are hidden from every camera instead (a visual change only:
        physics never reads it)."""
        c = self._client
        if self._still_colors is None:  # the first still frame since the reset: as built
            self._still_colors = {body: _visual_colors(c, body) for body in self._still_bodies()}
        for body, colors in self._still_colors.items():
            _set_alpha(c, body, colors, None)
        bodies = (c.getBodyUniqueId(i) for i in range(c.getNumBodies()))
        moving = {b: _visual_colors(c, b) for b in bodies if b not in self._still_colors}
        for body, colors in moving.items():
            _set_alpha(c, body, colors, 0.0)
        frame = camera.render(c)
        for body, colors in moving.items():
            _set_alpha(c, body, colors, None)
        for body, colors in self._still_colors.items():
            _set_alpha(c, body, colors, 0.0)
        return frame

    def close(self) -> None:
        """Disconnect the scene's physics server."""
        if self._client is not None:
            self._client.disconnect()
            self._client = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def time(self) -> float:
        """Simulated seconds since the last reset."""
        return self._steps * DT

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps of ``DT``."""
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        for _ in range(n):
            self._client.stepSimulation()
            self._steps += 1
            for arm in self._arms():
                arm.after_step()


class PegRingScene(BulletWorld):
    """The peg-and-ring scene in its own pybullet world.

    Parameters
    ----------
    seed : int
        Seeds the layout and every later random draw (e.g. ``move_ring`` without a target).
    camera : CameraConfig
        The camera :meth:`render` renders (default: ``SCENE_CAMERA``).

    Attributes
    ----------
    robot : int
        pybullet body id of the Panda (``panda_grasptarget`` is link 11).
    rings, pegs : dict[str, int]
        pybullet body ids by color.
    seed : int
        The seed of the current layout.

    The scene is physics only: it executes joint targets and gripper commands, renders the
    camera, reports ground truth and injects faults; it takes no decisions.
    """

    def __init__(self, seed: int = 0, camera: CameraConfig = SCENE_CAMERA) -> None:
        self.camera = camera
        super().__init__(seed)

    # -- lifecycle -------------------------------------------------------------------------

    def reset(self, seed: int) -> None:
        """Rebuild the world with a fresh layout drawn from ``seed``; the arm at ``START_Q``."""
        self._reset_world(seed)
        c = self._client
        self._layout = sample_layout(self._rng)
        self._board = self._make_board()
        self.arm = PandaArm(c, FINGER_OPEN)
        self.robot = self.arm.body
        self.pegs = {color: self._make_peg(color) for color in COLORS}
        self.rings = {color: self._make_ring(color) for color in COLORS}
        self.reset_arm(START_Q)
        self.open_gripper()
        self.arm.reset_fingers(FINGER_OPEN)
        logger.debug(
            "scene seed %d: pegs %s rings %s", seed, self._layout.peg_xy, self._layout.ring_xy
        )

    def _arms(self) -> Iterable[PandaArm]:
        return (self.arm,)

    def _still_bodies(self) -> Iterable[int]:
        return (self._board, *self.pegs.values())

    # -- building ------------------------------------------------------------------------

    def _make_board(self) -> int:
        return make_board(self._client, _BOARD_CENTER, _BOARD_HALF_EXTENTS)

    def _make_peg(self, color: str) -> int:
        return make_peg(self._client, self._layout.peg_xy[color], PEG_HEIGHT, _RGBA[color])

    def _make_ring(self, color: str) -> int:
        return make_ring(
            self._client,
            self._layout.ring_xy[color],
            self._layout.ring_yaw[color],
            _RGBA[color],
            radius=RING_RADIUS,
            pieces=RING_PIECES,
            mass=RING_MASS,
            friction=_RING_FRICTION,
        )

    # -- arm (the Panda's own behaviour lives in sim.arm.PandaArm) ---------------------------

    def reset_arm(self, q: Sequence[float]) -> None:
        """Put the arm at ``q`` (7,) at rest, without simulating, and hold it there."""
        self.arm.reset(q)

    def set_arm_targets(self, q: Sequence[float], qd: Sequence[float] | None = None) -> None:
        """Command joint positions ``q`` (7,) and, optionally, the path's velocities ``qd`` (7,)."""
        self.arm.set_arm_targets(q, qd)

    def arm_positions(self) -> np.ndarray:
        """Measured joint positions, shape (7,)."""
        return self.arm.arm_positions()

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Pose of ``panda_grasptarget``: position (3,) and quaternion xyzw (4,)."""
        return self.arm.ee_pose()

    # -- gripper -------------------------------------------------------------------------

    def open_gripper(self) -> None:
        """Command the fingers open (``2 * FINGER_OPEN`` = 6 cm)."""
        self.arm.open_gripper()

    def close_gripper(self) -> None:
        """Command the fingers shut; they stop on what is between them, squeezing it."""
        self.arm.close_gripper()

    def gripper_state(self) -> str:
        """The last gripper command: ``"open"`` or ``"closed"``."""
        return self.arm.gripper_state()

    def gripper_width(self) -> float:
        """Measured distance between the fingers, metres."""
        return self.arm.gripper_width()

    def held_ring(self) -> str | None:
        """Color of the ring touching both fingers, or None."""
        return pinched_ring(self.arm, self.rings)

    # -- faults --------------------------------------------------------------------------

    def inject_drop(self) -> str | None:
        """Make the carried ring slip out of the hand now; returns its color (None if empty).

        The fingers' grip force fails (their motors go slack) until the ring no longer touches
        them, so gravity pulls the ring out of the pinch: a physical slip, no teleport. The
        gripper command is left as it was (``"closed"``), as when a real grasp fails; once the
        ring is out, the fingers close on nothing.
        """
        return slip_ring(self.arm, self.rings, "hand")

    def move_ring(self, color: str, xy: Sequence[float] | None = None) -> np.ndarray:
        """An external agent moves a ring lying on the board to ``xy`` (2,) or a free place.

        The ring is placed there flat at rest (``resetBasePositionAndOrientation``: the move is
        the injected fault, not something the robot does), keeping its yaw. Without ``xy`` a
        free place in the workspace is drawn from the scene's RNG. Returns the new xy (2,).
        """
        self._check_ring(color)
        truth = self._ring_truth(color)
        if truth["in_gripper"] or truth["on_peg"] or truth["position"][2] > 2 * RING_TUBE_RADIUS:
            raise ValueError(f"the {color} ring is not lying free on the board")
        if xy is None:
            xy = self._free_place(color)
        else:
            xy = np.asarray(xy, dtype=float)
            if xy.shape != (2,):
                raise ValueError(f"xy must have shape (2,), got {xy.shape}")
        return self._lay_ring(color, xy)

    def is_free_place(self, color: str, xy: Sequence[float]) -> bool:
        """Whether ring ``color`` could lie at ``xy`` (2,): in the workspace, clear of pegs,
        the other rings and (when it is low) the hand, with room for a finger around it."""
        xy = np.asarray(xy, dtype=float)
        inside = (
            WORKSPACE_X[0] <= xy[0] <= WORKSPACE_X[1] and WORKSPACE_Y[0] <= xy[1] <= WORKSPACE_Y[1]
        )
        if not inside:
            return False
        for peg in self.pegs.values():
            peg_xy = np.array(self._client.getBasePositionAndOrientation(peg)[0][:2])
            if np.linalg.norm(xy - peg_xy) < RING_OUTER_RADIUS + PEG_RADIUS + _FINGER_CLEARANCE:
                return False
        if not self._clear_of_rings(color, xy, 2 * RING_OUTER_RADIUS + _FINGER_CLEARANCE):
            return False
        ee = self.ee_pose()[0]
        if ee[2] > PEG_HEIGHT:
            return True  # the hand is high above the board: not in the way
        return bool(np.linalg.norm(xy - ee[:2]) >= RING_OUTER_RADIUS + _FINGER_CLEARANCE)

    def _free_place(self, color: str) -> np.ndarray:
        low = np.array([WORKSPACE_X[0], WORKSPACE_Y[0]])
        high = np.array([WORKSPACE_X[1], WORKSPACE_Y[1]])
        for _ in range(_MAX_PLACEMENT_DRAWS):
            xy = self._rng.uniform(low, high)
            if self.is_free_place(color, xy):
                return xy
        raise RuntimeError(f"no free place for the {color} ring in {_MAX_PLACEMENT_DRAWS} draws")

    # -- ground truth --------------------------------------------------------------------

    def ground_truth(self) -> dict:
        """Poses of rings and pegs, for tests and evaluation only (never for perception).

        Returns
        -------
        dict
            ``{"rings": [{"color", "position" (3,), "orientation" xyzw (4,), "on_peg",
            "around_peg", "in_gripper"}], "pegs": [{"color", "position" (3,), "height",
            "radius"}]}`` as plain lists and floats. A ring's position is its centre; a peg's
            is the centre of its foot on the board. ``on_peg``: the ring is around the peg of
            its color (``around_peg`` names whichever peg it is around, or None);
            ``in_gripper``: it touches both fingers.
        """
        pegs = []
        for color, peg in self.pegs.items():
            x, y, _ = self._client.getBasePositionAndOrientation(peg)[0]
            pegs.append(
                {
                    "color": color,
                    "position": [x, y, 0.0],
                    "height": PEG_HEIGHT,
                    "radius": PEG_RADIUS,
                }
            )
        return {"rings": [self._ring_truth(color) for color in self.rings], "pegs": pegs}

    def _ring_truth(self, color: str) -> dict:
        position, orientation = self._client.getBasePositionAndOrientation(self.rings[color])
        around = None
        for peg_color, peg in self.pegs.items():
            peg_xy = np.array(self._client.getBasePositionAndOrientation(peg)[0][:2])
            if ring_around_peg(np.array(position), peg_xy):
                around = peg_color
        held = self.held_ring() == color
        return {
            "color": color,
            "position": list(position),
            "orientation": list(orientation),
            "on_peg": around == color,
            "around_peg": around,
            "in_gripper": held,
        }


def make_board(client: BulletClient, center: Sequence[float], half_extents: Sequence[float]) -> int:
    """The static board: a box whose top face is z = 0, centred at ``center`` (2,)."""
    collision = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half_extents)
    visual = client.createVisualShape(
        pybullet.GEOM_BOX, halfExtents=half_extents, rgbaColor=_BOARD_RGBA
    )
    board = client.createMultiBody(0.0, collision, visual, (*center, -half_extents[2]))
    client.changeDynamics(board, -1, lateralFriction=0.8, spinningFriction=0.001)
    return board


def make_peg(
    client: BulletClient, xy: Sequence[float], height: float, rgba: Sequence[float]
) -> int:
    """A static cylinder of ``PEG_RADIUS`` standing on the board at ``xy`` (2,)."""
    collision = client.createCollisionShape(
        pybullet.GEOM_CYLINDER, radius=PEG_RADIUS, height=height
    )
    visual = client.createVisualShape(
        pybullet.GEOM_CYLINDER, radius=PEG_RADIUS, length=height, rgbaColor=rgba
    )
    peg = client.createMultiBody(0.0, collision, visual, (xy[0], xy[1], height / 2.0))
    client.changeDynamics(peg, -1, lateralFriction=0.1)
    return peg


def make_ring(
    client: BulletClient,
    xy: Sequence[float],
    yaw: float,
    rgba: Sequence[float],
    *,
    radius: float,
    pieces: int,
    mass: float,
    friction: dict,
    mesh_segments: int = 48,
) -> int:
    """A ring lying flat at ``xy`` (2,): ``pieces`` capsules of ``RING_TUBE_RADIUS`` around
    a centreline of ``radius`` for contact (a concave torus cannot be one convex shape), a
    torus mesh of ``mesh_segments`` for the camera. It sleeps at rest
    (``RING_SLEEP_THRESHOLD``) and wakes at a touch: four awake rings around their pegs
    cost ring_transfer 9 ms a step, its two arms alone about 1 ms."""
    lengths, positions, orientations = _ring_pieces(radius, pieces)
    collision = client.createCollisionShapeArray(
        shapeTypes=[pybullet.GEOM_CAPSULE] * pieces,
        radii=[RING_TUBE_RADIUS] * pieces,
        lengths=lengths,
        collisionFramePositions=positions,
        collisionFrameOrientations=orientations,
    )
    vertices, normals, triangles = torus_mesh(radius, RING_TUBE_RADIUS, segments=mesh_segments)
    visual = client.createVisualShape(
        pybullet.GEOM_MESH,
        vertices=vertices.tolist(),
        normals=normals.tolist(),
        indices=triangles.ravel().tolist(),
        rgbaColor=rgba,
        specularColor=(0.1, 0.1, 0.1),
    )
    orientation = pybullet.getQuaternionFromEuler((0.0, 0.0, yaw))
    ring = client.createMultiBody(
        mass, collision, visual, (xy[0], xy[1], RING_TUBE_RADIUS), orientation
    )
    client.changeDynamics(
        ring,
        -1,
        activationState=pybullet.ACTIVATION_STATE_ENABLE_SLEEPING,
        sleepThreshold=RING_SLEEP_THRESHOLD,
        **friction,
    )
    return ring


def pinched_ring(arm: PandaArm, rings: dict[str, int]) -> str | None:
    """Color of the ring (of ``rings``, body ids by color) touching both of ``arm``'s
    fingers, or None."""
    for color, ring in rings.items():
        if arm.pinches(ring):
            return color
    return None


def slip_ring(arm: PandaArm, rings: dict[str, int], hand: str) -> str | None:
    """Let the ring ``arm`` pinches slip out of its fingers now (``PandaArm.inject_slip``);
    returns its color, or None when the ``hand`` (its name in the log) holds none."""
    color = pinched_ring(arm, rings)
    if color is None:
        logger.info("inject_drop: nothing in the %s", hand)
        return None
    arm.inject_slip(rings[color])
    logger.info("inject_drop: the %s ring slips out of the %s", color, hand)
    return color


def lay_flat(client: BulletClient, ring: int, xy: Sequence[float], tube_radius: float) -> None:
    """Put ``ring`` flat at rest on the board at ``xy`` (2,), keeping its yaw, and awake."""
    _, orientation = client.getBasePositionAndOrientation(ring)
    yaw = pybullet.getEulerFromQuaternion(orientation)[2]
    client.resetBasePositionAndOrientation(
        ring,
        (float(xy[0]), float(xy[1]), tube_radius),
        pybullet.getQuaternionFromEuler((0.0, 0.0, yaw)),
    )
    client.resetBaseVelocity(ring, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    # asleep, it would not feel a hand or a ring that touches it at its new place
    client.changeDynamics(ring, -1, activationState=pybullet.ACTIVATION_STATE_WAKE_UP)


def ring_around_peg(
    ring_position: np.ndarray,
    peg_xy: np.ndarray,
    hole_radius: float = RING_HOLE_RADIUS,
    tube_radius: float = RING_TUBE_RADIUS,
    peg_height: float = PEG_HEIGHT,
) -> bool:
    """Whether a ring centred at ``ring_position`` (3,) is threaded on the peg at ``peg_xy`` (2,).

    The peg passes through the hole when the ring's centre is within the hole's clearance
    (hole radius minus peg radius, plus ``ON_PEG_TOLERANCE``) of the peg's axis and below the
    peg's top by at least the tube radius. The defaults are this scene's ring and peg.
    """
    offset = float(np.linalg.norm(ring_position[:2] - peg_xy))
    clearance = hole_radius - PEG_RADIUS + ON_PEG_TOLERANCE
    return offset <= clearance and ring_position[2] <= peg_height - tube_radius


def depth_from_zbuffer(zbuffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """OpenGL depth buffer values in [0, 1] to metric depth; NaN at the far plane (nothing)."""
    depth = far * near / (far - (far - near) * zbuffer)
    depth[zbuffer >= 1.0 - 1e-6] = np.nan  # the cleared buffer holds 1 - 2**-23
    return depth


def camera_intrinsics(width: int, height: int, vfov_deg: float) -> np.ndarray:
    """K (3, 3) of a pinhole camera with square pixels and the given vertical field of view."""
    focal = (height / 2.0) / math.tan(math.radians(vfov_deg) / 2.0)
    return np.array(
        [[focal, 0.0, (width - 1) / 2.0], [0.0, focal, (height - 1) / 2.0], [0.0, 0.0, 1.0]]
    )


def look_at_pose(eye: Sequence[float], target: Sequence[float]) -> np.ndarray:
    """Pose (4, 4) of an OpenCV camera at ``eye`` looking at ``target`` with the base z up."""
    eye = np.asarray(eye, dtype=float)
    forward = np.asarray(target, dtype=float) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([right, down, forward])
    pose[:3, 3] = eye
    return pose


def _check_seed(seed: object) -> None:
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
        raise ValueError(f"seed must be an int, got {seed!r}")


def _visual_colors(client: BulletClient, body: int) -> list[tuple[int, Sequence[float]]]:
    """``(link, rgba)`` of each visual shape of ``body``."""
    return [(d[1], d[7]) for d in client.getVisualShapeData(body)]


def _set_alpha(
    client: BulletClient, body: int, colors: list[tuple[int, Sequence[float]]], alpha: float | None
) -> None:
    """Give each ``(link, rgba)`` of ``body`` its color with ``alpha`` (None: as it was). A
    shape of alpha 0 is not drawn at all: it leaves no color and no depth."""
    for link, rgba in colors:
        client.changeVisualShape(
            body, link, rgbaColor=tuple(rgba) if alpha is None else (*rgba[:3], alpha)
        )


def nearer_surface(behind: CameraFrame, front: CameraFrame) -> CameraFrame:
    """One frame (of one camera) of two sets of bodies drawn apart: per pixel, the nearer
    surface's color and depth (``behind``'s where they are equally far, as far as the
    depth images tell; where neither shows anything, the cleared background)."""
    # the moving bodies cover a few percent of the pixels: copy those (np.where over the
    # whole image took three times as long)
    take = np.flatnonzero(~np.isnan(front.depth) & ~(behind.depth <= front.depth))
    rgb, depth = behind.rgb.copy(), behind.depth.copy()
    rgb.reshape(-1, 3)[take] = np.take(front.rgb.reshape(-1, 3), take, axis=0)
    depth.reshape(-1)[take] = front.depth.reshape(-1)[take]
    return dataclasses.replace(front, rgb=rgb, depth=depth)
