"""RGB tracking of the carried ring: its color blob against the projected end-effector.

The paper's check that the ring is still in the gripper: project the end-effector into the
image; the ring is tracked while the centroid of its color blob lies within a radius
(70 px) of that projection. The blob here is the ring's color pixels whose depth puts them
within a gate around the end-effector (and outside the pegs), so the peg of the same color
and a ring lying on the board far below the hand are not mistaken for the carried ring.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from perception.pointcloud import project_points

__all__ = ["TrackingResult", "track_blob"]


@dataclasses.dataclass(frozen=True)
class TrackingResult:
    """Outcome of one tracking check.

    Attributes
    ----------
    color : str
        The ring tracked.
    tracked : bool
    ee_pixel : ndarray, shape (2,)
        ``(u, v)`` of the end-effector in the image; NaN when behind the camera.
    centroid : ndarray, shape (2,) or None
        ``(u, v)`` of the blob's centroid; None when no blob was seen.
    distance_px : float
        Centroid to ``ee_pixel``; inf without a blob.
    blob_pixels : int
        Pixels in the blob (at the pipeline's pixel stride).
    radius_px : float
        The threshold used.
    hidden : bool
        Tracked without a blob: the ring is hidden in the hand, behind something nearer
        (the pipeline's ``carried_hidden_reach``).
    """

    color: str
    tracked: bool
    ee_pixel: np.ndarray
    centroid: np.ndarray | None
    distance_px: float
    blob_pixels: int
    radius_px: float
    hidden: bool = False


def track_blob(
    color: str,
    blob_pixels: np.ndarray,
    ee_position: np.ndarray,
    K: np.ndarray,
    T_base_camera: np.ndarray,
    radius_px: float = 70.0,
    min_pixels: int = 10,
) -> TrackingResult:
    """Is the blob ``blob_pixels`` the ring in the hand at ``ee_position``?

    Parameters
    ----------
    color : str
    blob_pixels : ndarray, shape (n, 2), int
        ``(row, column)`` of the blob's pixels.
    ee_position : ndarray, shape (3,)
        End-effector (grasp target) in the base frame.
    K : ndarray, shape (3, 3)
    T_base_camera : ndarray, shape (4, 4)
    radius_px : float
        Tracked when the blob's centroid is at most this far from the projected end-effector.
    min_pixels : int
        Fewer pixels than this are no blob (not seen).
    """
    if not radius_px > 0:
        raise ValueError(f"radius_px must be > 0, got {radius_px}")
    ee_position = np.asarray(ee_position, dtype=float)
    if ee_position.shape != (3,) or not np.all(np.isfinite(ee_position)):
        raise ValueError(f"ee_position must be a finite (3,) vector, got {ee_position!r}")
    ee_pixel = project_points(ee_position[None], K, T_base_camera)[0][0]
    blob_pixels = np.asarray(blob_pixels).reshape(-1, 2)
    if len(blob_pixels) < min_pixels:
        return TrackingResult(
            color, False, ee_pixel, None, float("inf"), len(blob_pixels), radius_px
        )
    centroid = blob_pixels[:, ::-1].mean(axis=0)  # (row, col) -> (u, v)
    distance = float(np.linalg.norm(centroid - ee_pixel))
    tracked = bool(np.isfinite(distance) and distance <= radius_px)
    return TrackingResult(color, tracked, ee_pixel, centroid, distance, len(blob_pixels), radius_px)
