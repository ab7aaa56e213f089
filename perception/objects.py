"""Rings and pegs from their clusters: circle fits, ring pose, rim grasp point, peg location.

Points are in the robot base frame; the supporting plane (the board) is ``(a, b, c, d)``
with its unit normal pointing up (towards the camera), so ``plane_distances`` is the height
above the board.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import least_squares

from perception.segmentation import plane_distances

__all__ = [
    "PegPose",
    "RingPose",
    "fit_circle",
    "fit_peg",
    "fit_ring",
    "plane_basis",
    "rim_grasp_point",
    "ring_around_peg",
]


@dataclasses.dataclass(frozen=True)
class RingPose:
    """A torus seen as its centreline circle.

    Attributes
    ----------
    center : ndarray, shape (3,)
        Centre of the centreline circle, base frame.
    axis : ndarray, shape (3,)
        Unit normal of the ring's plane, pointing away from the board.
    radius : float
        Centreline radius (through the tube's centre).
    tube_radius : float
    """

    center: np.ndarray
    axis: np.ndarray
    radius: float
    tube_radius: float


@dataclasses.dataclass(frozen=True)
class PegPose:
    """A vertical cylinder standing on the board.

    Attributes
    ----------
    position : ndarray, shape (3,)
        Centre of its foot, on the board plane.
    axis : ndarray, shape (3,)
        The board's unit normal (the peg's axis direction).
    radius, height : float
    """

    position: np.ndarray
    axis: np.ndarray
    radius: float
    height: float


def fit_circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic (Kasa) least-squares circle through 2-D points.

    Parameters
    ----------
    xy : ndarray, shape (n >= 3, 2)

    Returns
    -------
    center : ndarray, shape (2,)
    radius : float
        NaN centre and radius when the points are collinear.
    """
    xy = np.asarray(xy, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 3:
        raise ValueError(f"xy must have shape (n >= 3, 2), got {xy.shape}")
    mean = xy.mean(axis=0)
    centred = xy - mean  # conditioning: solve near the origin
    design = np.column_stack([2.0 * centred, np.ones(len(xy))])
    target = (centred**2).sum(axis=1)
    solution, _, rank, _ = np.linalg.lstsq(design, target, rcond=None)
    if rank < 3:
        return np.full(2, np.nan), float("nan")
    center = solution[:2]
    radius = float(np.sqrt(solution[2] + center @ center))
    return center + mean, radius


def plane_basis(normal: np.ndarray) -> np.ndarray:
    """Two unit vectors (2, 3) spanning the plane orthogonal to ``normal`` (3,), right-handed."""
    normal = np.asarray(normal, dtype=float)
    normal = normal / np.linalg.norm(normal)
    helper = np.eye(3)[np.argmin(np.abs(normal))]
    first = np.cross(normal, helper)
    first /= np.linalg.norm(first)
    return np.stack([first, np.cross(normal, first)])


def fit_ring(points: np.ndarray) -> RingPose:
    """Pose of a ring from the visible points of its surface: a least-squares torus.

    A first guess takes the ring's plane from the points' two principal directions (a torus
    is flat), the centre from the circle through the points projected onto it, the centreline
    radius from their median distance to it and the tube radius from half their extent along
    the axis. That guess is biased: a camera sees the outer wall of the near side and the
    inner wall of the far side, which pulls the circle towards the camera by about half a
    tube radius. The torus is then refitted to the points by least squares (scipy's
    ``least_squares``, Levenberg-Marquardt with the analytic Jacobian) on the distance of each
    point to its surface, which no visibility pattern biases.

    Parameters
    ----------
    points : ndarray, shape (n >= 8, 3)

    Returns
    -------
    RingPose
        ``axis`` is oriented to +z of the base frame (along the board's normal for a ring
        lying on it).
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 8:
        raise ValueError(f"points must have shape (n >= 8, 3), got {points.shape}")
    mean = points.mean(axis=0)
    centred = points - mean
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    axis0 = vt[2] if vt[2, 2] >= 0 else -vt[2]
    basis = plane_basis(axis0)
    center_2d, _ = fit_circle(centred @ basis.T)
    along = centred @ axis0
    center0 = center_2d @ basis + axis0 * (along.min() + along.max()) / 2.0
    radius0 = float(np.median(np.linalg.norm(centred @ basis.T - center_2d, axis=1)))
    tube0 = max(float(np.ptp(along)) / 2.0, 1e-3)

    def unpack(params: np.ndarray) -> tuple:
        tilted = axis0 + params[3:5] @ basis
        length = np.linalg.norm(tilted)
        axis = tilted / length
        offset = centred - params[:3]
        height = offset @ axis
        across = offset - height[:, None] * axis
        radial = np.maximum(np.linalg.norm(across, axis=1), 1e-12)
        tube_distance = np.maximum(np.hypot(radial - params[5], height), 1e-12)
        return axis, length, offset, height, across, radial, tube_distance

    def residuals(params: np.ndarray) -> np.ndarray:
        *_, tube_distance = unpack(params)
        return tube_distance - params[6]

    def jacobian(params: np.ndarray) -> np.ndarray:
        axis, length, offset, height, across, radial, tube_distance = unpack(params)
        to_radial = (radial - params[5]) / tube_distance
        to_height = height / tube_distance
        d_center = -(to_radial / radial)[:, None] * across - to_height[:, None] * axis
        d_axis = (to_height * params[5] / radial)[:, None] * offset
        tilt = (np.eye(3) - np.outer(axis, axis)) @ basis.T / length  # d axis / d tilt
        return np.column_stack([d_center, d_axis @ tilt, -to_radial, -np.ones(len(centred))])

    start = np.concatenate([center0, [0.0, 0.0, radius0, tube0]])
    fit = least_squares(residuals, start, jac=jacobian, method="lm", x_scale=tube0)
    params = fit.x if fit.success and np.all(np.isfinite(fit.x)) else start
    axis = unpack(params)[0]
    axis = axis if axis[2] >= 0 else -axis
    return RingPose(mean + params[:3], axis, float(abs(params[5])), float(abs(params[6])))


def fit_peg(points: np.ndarray, plane: np.ndarray, top_margin: float) -> PegPose:
    """Location, radius and height of a peg standing on ``plane`` (4,).

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Points of the peg's upper part (above where a ring may lie around it).
    plane : ndarray, shape (4,)
        The board, normal up.
    top_margin : float
        Points less than this below the highest one belong to the top disk, whose points lie
        inside the circle: the wall is fitted below it.

    The axis is the least-squares circle through the wall's points projected onto the board
    (from one camera only half the wall is visible, which a circle fit handles); when fewer
    than 3 wall points are seen, the centroid of the top stands in for it (radius NaN).
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"points must have shape (n >= 1, 3), got {points.shape}")
    heights = plane_distances(points, plane)
    top = float(heights.max())
    wall = heights < top - top_margin
    basis = plane_basis(plane[:3])
    origin = -plane[3] * plane[:3]  # the plane's point nearest the base origin
    coords = (points - origin) @ basis.T
    center, radius = np.full(2, np.nan), float("nan")
    if wall.sum() >= 3:
        center, radius = fit_circle(coords[wall])
    if not np.all(np.isfinite(center)):
        center, radius = coords[~wall].mean(axis=0), float("nan")
    return PegPose(origin + center @ basis, plane[:3].copy(), radius, top)


def rim_grasp_point(
    center: np.ndarray, axis: np.ndarray, radius: float, samples: int = 720
) -> np.ndarray:
    """The paper's grasping point: the rim point nearest to the x-axis of the base frame.

    The rim is the centreline circle (where the fingers close on the tube). When the circle
    crosses the x-axis's vertical plane twice (both points equally near), the one nearer the
    robot base (smaller x) is taken.

    Parameters
    ----------
    center : ndarray, shape (3,)
    axis : ndarray, shape (3,)
        Normal of the ring's plane.
    radius : float
        Centreline radius (> 0).
    samples : int
        Points on the circle searched (720: half a degree, 0.26 mm on a 3 cm ring).

    Returns
    -------
    ndarray, shape (3,)
    """
    if not radius > 0:
        raise ValueError(f"radius must be > 0, got {radius}")
    angles = np.linspace(0.0, 2.0 * np.pi, samples, endpoint=False)
    basis = plane_basis(axis)
    rim = (
        np.asarray(center, dtype=float)
        + radius * np.cos(angles)[:, None] * basis[0]
        + radius * np.sin(angles)[:, None] * basis[1]
    )
    distance = np.hypot(rim[:, 1], rim[:, 2])
    local_minima = (distance <= np.roll(distance, 1)) & (distance <= np.roll(distance, -1))
    # two separate minima within a tenth of a millimetre are a tie: nearer the base wins
    candidates = np.flatnonzero(local_minima & (distance <= distance.min() + 1e-4))
    return rim[candidates[np.argmin(rim[candidates, 0])]]


def ring_around_peg(ring: RingPose, peg: PegPose, tolerance: float = 0.003) -> bool:
    """Whether the peg passes through the ring's hole below the peg's top.

    The peg's axis meets the ring's plane (tilted or not) at a point that must lie within
    the hole's clearance of the ring's centre: the hole's radius (centreline radius minus
    tube radius) minus the peg's, plus ``tolerance`` (metres) for what the fits miss; and
    that point must be on the peg, between its foot and its top. A ring standing on edge
    (its plane along the peg's axis) is around no peg, and neither is one leaning on a peg
    from outside with its centre within a hole's radius of the axis: the peg would have to
    pass through the tube.
    """
    facing = float(ring.axis @ peg.axis)
    if abs(facing) < 1e-6:
        return False
    along = float((ring.center - peg.position) @ ring.axis) / facing
    meet = peg.position + along * peg.axis
    clearance = ring.radius - ring.tube_radius - peg.radius + tolerance
    return float(np.linalg.norm(meet - ring.center)) <= clearance and 0.0 <= along <= peg.height
