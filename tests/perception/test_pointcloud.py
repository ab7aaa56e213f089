"""Depth to points, projection, cropping and voxel downsampling."""

from __future__ import annotations

import numpy as np
import pytest

from perception.pointcloud import (
    check_pose,
    crop_box,
    depth_to_points,
    occluded,
    project_points,
    voxel_downsample,
)

K = np.array([[500.0, 0.0, 31.5], [0.0, 500.0, 23.5], [0.0, 0.0, 1.0]])


def _pose(rng):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(0, np.pi)
    skew = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + np.sin(angle) * skew + (1 - np.cos(angle)) * skew @ skew
    T[:3, 3] = rng.uniform(-1, 1, 3)
    return T


def test_back_projection_and_projection_are_inverse():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 2.0, size=(48, 64))
    T = _pose(rng)
    points, pixels = depth_to_points(depth, K, T)
    assert points.shape == (48 * 64, 3)
    uv, z = project_points(points, K, T)
    np.testing.assert_allclose(uv, pixels[:, ::-1], atol=1e-9)
    np.testing.assert_allclose(z, depth[pixels[:, 0], pixels[:, 1]], atol=1e-12)


def test_a_fronto_parallel_wall_at_one_metre():
    points, pixels = depth_to_points(np.ones((48, 64)), K)
    np.testing.assert_allclose(points[:, 2], 1.0)
    center = np.flatnonzero((pixels[:, 0] == 23) & (pixels[:, 1] == 31))[0]
    np.testing.assert_allclose(points[center], [-0.5 / 500, -0.5 / 500, 1.0])


def test_invalid_depths_are_dropped_and_stride_samples_the_grid():
    depth = np.ones((48, 64))
    depth[0, 0] = np.nan
    depth[0, 2] = np.inf
    depth[2, 0] = 0.0
    depth[2, 2] = 5.0  # beyond the range
    points, pixels = depth_to_points(depth, K, stride=2, depth_range=(0.1, 3.0))
    assert len(points) == 24 * 32 - 4
    assert np.all(pixels % 2 == 0)
    assert not np.any(np.all(pixels == [2, 2], axis=1))
    empty, empty_pixels = depth_to_points(np.full((4, 4), np.nan), K)
    assert empty.shape == (0, 3) and empty_pixels.shape == (0, 2)


def test_points_behind_the_camera_do_not_project():
    uv, z = project_points(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]), K, np.eye(4))
    assert np.all(np.isnan(uv[0])) and z[0] == -1.0
    np.testing.assert_allclose(uv[1], [31.5, 23.5])


def test_voxel_downsample_averages_each_cell():
    points = np.array([[0.001, 0.001, 0.001], [0.003, 0.003, 0.003], [0.011, 0.0, 0.0]])
    centroids, representative = voxel_downsample(points, 0.01)
    np.testing.assert_allclose(centroids, [[0.002, 0.002, 0.002], [0.011, 0.0, 0.0]])
    np.testing.assert_array_equal(representative, [0, 2])


def test_voxel_downsample_bounds_the_density():
    rng = np.random.default_rng(0)
    points = rng.uniform(0, 0.1, size=(20000, 3))
    centroids, representative = voxel_downsample(points, 0.01)
    assert len(centroids) == 1000  # every cell of the 10 x 10 x 10 grid is occupied
    cells = np.floor(points[representative] / 0.01)
    np.testing.assert_array_equal(np.floor(centroids / 0.01), cells)


def test_crop_box_and_bad_input():
    points = np.array([[0, 0, 0], [1, 1, 1], [0.5, -0.5, 0.2]], dtype=float)
    np.testing.assert_array_equal(crop_box(points, (-1, -1, -1), (0.6, 0.6, 0.6)), [1, 0, 1])
    with pytest.raises(ValueError, match="lower <= upper"):
        crop_box(points, (1, 0, 0), (0, 1, 1))
    with pytest.raises(ValueError, match="voxel_size"):
        voxel_downsample(points, 0.0)
    with pytest.raises(ValueError, match="depth"):
        depth_to_points(np.ones(5), K)
    with pytest.raises(ValueError, match="stride"):
        depth_to_points(np.ones((4, 4)), K, stride=0)
    with pytest.raises(ValueError, match="K"):
        depth_to_points(np.ones((4, 4)), np.eye(2))
    skewed = np.eye(4)
    skewed[0, 1] = 0.5
    with pytest.raises(ValueError, match="orthonormal"):
        check_pose(skewed)


def test_occluded_points_have_something_nearer_at_their_pixel():
    depth = np.full((48, 64), 1.0)
    depth[:, :32] = 0.5  # something in front on the left half
    depth[0:5, 40:45] = np.nan  # nothing seen there
    points = np.array(
        [
            [-0.02, 0.0, 1.0],  # left: behind the near surface
            [0.02, 0.0, 1.0],  # right: it is the surface itself
            [0.0, 0.0, 0.45],  # left but in front of the near surface
            [10.0, 0.0, 1.0],  # outside the image
            [0.02, -0.04, 1.0],  # projects where nothing was seen
        ]
    )
    np.testing.assert_array_equal(
        occluded(points, depth, K, np.eye(4), margin=0.01), [True, False, False, False, False]
    )
