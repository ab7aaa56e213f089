"""Depth images to point clouds in the robot base frame; cropping and voxel downsampling.

Camera convention (OpenCV): pixel ``(u, v)`` = (column, row), camera z forward, x right,
y down; ``T_base_camera`` (4, 4) maps camera coordinates to the base frame.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "camera_center",
    "check_intrinsics",
    "check_pose",
    "crop_box",
    "depth_to_points",
    "occluded",
    "pixel_rays",
    "points_along_rays",
    "project_points",
    "ray_box_depths",
    "transform_points",
    "voxel_downsample",
]


def check_intrinsics(K: np.ndarray, name: str = "K") -> np.ndarray:
    """Validate a pinhole matrix: shape (3, 3), finite, positive focal lengths; returns float64."""
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ValueError(f"{name} must be a finite (3, 3) matrix, got shape {K.shape}")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"{name} must have positive focal lengths, got {K[0, 0]}, {K[1, 1]}")
    return K


def check_pose(T: np.ndarray, name: str = "T_base_camera") -> np.ndarray:
    """Validate a rigid transform: shape (4, 4), finite, rotation block orthonormal."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{name} must be a finite (4, 4) matrix, got shape {T.shape}")
    if not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
        raise ValueError(f"{name} must have an orthonormal rotation block")
    return T


def depth_to_points(
    depth: np.ndarray,
    K: np.ndarray,
    T_base_camera: np.ndarray | None = None,
    stride: int = 1,
    depth_range: tuple[float, float] = (0.0, np.inf),
) -> tuple[np.ndarray, np.ndarray]:
    """Back-project a metric depth image through the pinhole ``K``.

    Parameters
    ----------
    depth : ndarray, shape (height, width)
        Depth along the optical axis, metres; NaN, inf or <= 0 where nothing is seen.
    K : ndarray, shape (3, 3)
    T_base_camera : ndarray, shape (4, 4), optional
        When given, points are returned in the base frame, else in the camera frame.
    stride : int
        Use every ``stride``-th row and column (an image-space downsampling, done first
        because it is free).
    depth_range : (float, float)
        Keep depths in ``[near, far]``.

    Returns
    -------
    points : ndarray, shape (n, 3)
    pixels : ndarray, shape (n, 2), int
        ``(row, column)`` of each point in the full-resolution image.
    """
    depth = np.asarray(depth, dtype=float)
    if depth.ndim != 2:
        raise ValueError(f"depth must be a 2-D image, got shape {depth.shape}")
    K = check_intrinsics(K)
    if int(stride) != stride or stride < 1:
        raise ValueError(f"stride must be a positive int, got {stride!r}")
    near, far = depth_range
    if not near < far:
        raise ValueError(f"depth_range must be (near, far) with near < far, got {depth_range}")
    sampled = depth[::stride, ::stride]
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(sampled) & (sampled > 0) & (sampled >= near) & (sampled <= far)
    rows, cols = np.nonzero(valid)
    rows *= stride
    cols *= stride
    z = sampled[valid]
    x = (cols - K[0, 2]) * z / K[0, 0]
    y = (rows - K[1, 2]) * z / K[1, 1]
    points = np.column_stack([x, y, z])
    if T_base_camera is not None:
        points = transform_points(points, check_pose(T_base_camera))
    return points, np.column_stack([rows, cols])


def pixel_rays(
    K: np.ndarray, T_base_camera: np.ndarray, shape: tuple[int, int], stride: int = 1
) -> np.ndarray:
    """Base-frame direction of every ``stride``-th pixel's ray, scaled to unit camera depth.

    A fixed camera has the same rays in every frame: with them, a depth image becomes a
    point cloud by one multiply-add per pixel (:func:`points_along_rays`) instead of the
    back-projection and rigid transform of :func:`depth_to_points`.

    Returns
    -------
    rays : ndarray, shape (ceil(height / stride), ceil(width / stride), 3)
        ``R @ ((u - cx) / fx, (v - cy) / fy, 1)`` for pixel (u, v) = (column, row).
    """
    K = check_intrinsics(K)
    T = check_pose(T_base_camera)
    if int(stride) != stride or stride < 1:
        raise ValueError(f"stride must be a positive int, got {stride!r}")
    rows = np.arange(0, shape[0], stride)
    cols = np.arange(0, shape[1], stride)
    x = (cols - K[0, 2]) / K[0, 0]
    y = (rows - K[1, 2]) / K[1, 1]
    camera = np.stack(np.broadcast_arrays(x[None, :], y[:, None], 1.0), axis=-1)
    return np.einsum("hwj,ij->hwi", camera, T[:3, :3])


def ray_box_depths(
    rays: np.ndarray, origin: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The depths between which each ray of :func:`pixel_rays` is inside a box (slab method).

    A point at depth ``z`` along ``rays[i, j]`` from ``origin`` lies in the axis-aligned box
    ``[lower, upper]`` exactly when ``near[i, j] <= z <= far[i, j]`` (up to rounding on the
    box's faces); a ray that misses the box has ``near > far``. With a fixed camera and crop
    box this replaces cropping every frame's cloud by one comparison per pixel.

    Returns
    -------
    near, far : ndarray, shape rays.shape[:2]
    """
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    if lower.shape != (3,) or upper.shape != (3,) or np.any(lower > upper):
        raise ValueError(f"box needs lower <= upper, each (3,), got {lower} and {upper}")
    with np.errstate(divide="ignore", invalid="ignore"):
        to_lower = (lower - origin) / rays
        to_upper = (upper - origin) / rays
    near = np.nanmax(np.minimum(to_lower, to_upper), axis=-1)
    far = np.nanmin(np.maximum(to_lower, to_upper), axis=-1)
    return near, far


def points_along_rays(
    depth: np.ndarray,
    rays: np.ndarray,
    origin: np.ndarray,
    near: np.ndarray | float,
    far: np.ndarray | float,
    stride: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`depth_to_points` in the base frame, from the rays of :func:`pixel_rays`.

    Parameters
    ----------
    depth : ndarray, shape (height, width)
        NaN where nothing is seen.
    rays : ndarray, shape (ceil(height / stride), ceil(width / stride), 3)
    origin : ndarray, shape (3,)
        The camera's centre in the base frame.
    near, far : float or ndarray of rays.shape[:2]
        Keep the depths in ``[near, far]`` (per pixel, e.g. from :func:`ray_box_depths`).

    Returns
    -------
    points : ndarray, shape (n, 3)
    pixels : ndarray, shape (n, 2), int
        ``(row, column)`` in the full-resolution image.
    """
    depth = np.asarray(depth, dtype=float)
    sampled = depth[::stride, ::stride]
    if sampled.shape != rays.shape[:2]:
        raise ValueError(f"rays of shape {rays.shape} do not fit a depth image {depth.shape}")
    with np.errstate(invalid="ignore"):
        valid = (sampled >= near) & (sampled <= far)  # False where NaN
    rows, cols = np.nonzero(valid)
    points = sampled[rows, cols, None] * rays[rows, cols] + origin
    return points, np.column_stack([rows * stride, cols * stride])


def transform_points(points: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Apply the rigid transform ``T`` (4, 4) to ``points`` (n, 3)."""
    # einsum, not matmul: BLAS would spread this small product over threads that then spin
    return np.einsum("ij,kj->ik", points, T[:3, :3]) + T[:3, 3]


def camera_center(T_base_camera: np.ndarray) -> np.ndarray:
    """The camera's optical centre in the base frame, shape (3,)."""
    return np.asarray(T_base_camera, dtype=float)[:3, 3].copy()


def project_points(
    points: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Project base-frame ``points`` (n, 3) into the image.

    Returns
    -------
    uv : ndarray, shape (n, 2)
        ``(u, v)`` = (column, row) in pixels; NaN for points not in front of the camera.
    depth : ndarray, shape (n,)
        Depth along the optical axis.
    """
    points = np.atleast_2d(np.asarray(points, dtype=float))
    T = check_pose(T_base_camera)
    K = check_intrinsics(K)
    camera = np.einsum("ij,jk->ik", points - T[:3, 3], T[:3, :3])  # the inverse transform
    z = camera[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.column_stack(
            [K[0, 0] * camera[:, 0] / z + K[0, 2], K[1, 1] * camera[:, 1] / z + K[1, 2]]
        )
    uv[z <= 0] = np.nan
    return uv, z


def occluded(
    points: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    T_base_camera: np.ndarray,
    margin: float,
) -> np.ndarray:
    """Which base-frame ``points`` (n, 3) something nearer to the camera hides in ``depth``.

    A point is occluded when the depth image, at the pixel it projects to, holds a surface
    more than ``margin`` in front of it. Points outside the image or behind the camera, and
    pixels where nothing was seen (NaN), do not count as occluded.

    Returns
    -------
    ndarray, shape (n,), bool
    """
    depth = np.asarray(depth, dtype=float)
    uv, z = project_points(points, K, T_base_camera)
    columns = np.rint(np.nan_to_num(uv[:, 0], nan=-1.0)).astype(int)
    rows = np.rint(np.nan_to_num(uv[:, 1], nan=-1.0)).astype(int)
    inside = (rows >= 0) & (rows < depth.shape[0]) & (columns >= 0) & (columns < depth.shape[1])
    hidden = np.zeros(len(z), dtype=bool)
    seen = depth[rows[inside], columns[inside]]
    with np.errstate(invalid="ignore"):
        hidden[inside] = seen < z[inside] - margin
    return hidden


def crop_box(points: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Mask (n,) of the ``points`` (n, 3) inside the axis-aligned box ``[lower, upper]``."""
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    if lower.shape != (3,) or upper.shape != (3,) or np.any(lower > upper):
        raise ValueError(f"crop box needs lower <= upper, each (3,), got {lower} and {upper}")
    return np.all((points >= lower) & (points <= upper), axis=1)


def voxel_downsample(points: np.ndarray, voxel_size: float) -> tuple[np.ndarray, np.ndarray]:
    """One point per occupied voxel of a grid with cell ``voxel_size``: the cell's centroid.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
    voxel_size : float
        Edge of the cubic cells, metres (> 0).

    Returns
    -------
    centroids : ndarray, shape (m, 3)
        Mean of the points of each occupied cell, cells in lexicographic order of their index.
    representative : ndarray, shape (m,), int
        Index into ``points`` of one member of each cell (the first), to carry per-point
        attributes such as pixel coordinates and colors over to the downsampled cloud.
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {points.shape}")
    if not voxel_size > 0:
        raise ValueError(f"voxel_size must be > 0, got {voxel_size}")
    if len(points) == 0:
        return points.copy(), np.zeros(0, dtype=int)
    cells = np.floor(points / voxel_size).astype(np.int64)
    cells -= cells.min(axis=0)
    extent = cells.max(axis=0) + 1
    # one int64 key per cell (row-major over the occupied bounding box) sorts faster than rows
    keys = (cells[:, 0] * extent[1] + cells[:, 1]) * extent[2] + cells[:, 2]
    _, representative, inverse, counts = np.unique(
        keys, return_index=True, return_inverse=True, return_counts=True
    )
    centroids = np.empty((len(counts), 3))
    for axis in range(3):
        centroids[:, axis] = np.bincount(inverse, weights=points[:, axis]) / counts
    return centroids, representative
