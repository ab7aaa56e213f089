"""Circle, torus and cylinder fits; the rim grasp point; ring around peg."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.objects import (
    PegPose,
    RingPose,
    fit_circle,
    fit_peg,
    fit_ring,
    plane_basis,
    rim_grasp_point,
    ring_around_peg,
)

R, TUBE = 0.03, 0.008
BOARD = np.array([0.0, 0.0, 1.0, 0.0])  # z = 0, normal up


def _visible_torus(center, axis, camera, rng, noise=0.0003, n=60):
    """Surface points of a torus facing ``camera`` (back faces culled) and above the board."""
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 4 * n), np.linspace(0, 2 * np.pi, n))
    u, v = u.ravel(), v.ravel()
    e1, e2 = plane_basis(axis)
    radial = np.cos(u)[:, None] * e1 + np.sin(u)[:, None] * e2
    normal = np.cos(v)[:, None] * radial + np.sin(v)[:, None] * axis
    points = center + R * radial + TUBE * normal
    facing = np.einsum("ij,ij->i", normal, camera - points) > 0
    points = points[facing & (points[:, 2] > 0.004)]
    return points + rng.normal(0, noise, points.shape)


def test_fit_circle_on_a_noisy_half_arc():
    rng = np.random.default_rng(0)
    angles = rng.uniform(0, np.pi, 200)
    xy = np.array([0.4, -0.1]) + 0.01 * np.column_stack([np.cos(angles), np.sin(angles)])
    center, radius = fit_circle(xy + rng.normal(0, 1e-4, xy.shape))
    np.testing.assert_allclose(center, [0.4, -0.1], atol=1e-4)
    assert radius == pytest.approx(0.01, abs=1e-4)
    center, radius = fit_circle(np.column_stack([np.arange(5.0), np.arange(5.0)]))
    assert np.all(np.isnan(center)) and np.isnan(radius)


def test_fit_ring_is_unbiased_where_the_camera_sees_one_side():
    rng = np.random.default_rng(0)
    center = np.array([0.5, 0.1, TUBE])
    camera = np.array([1.12, 0.0, 0.72])  # the scene camera's position: 41 deg elevation
    points = _visible_torus(center, np.array([0.0, 0.0, 1.0]), camera, rng)
    pose = fit_ring(points)
    np.testing.assert_allclose(pose.center, center, atol=5e-4)
    assert pose.radius == pytest.approx(R, abs=5e-4)
    assert pose.tube_radius == pytest.approx(TUBE, abs=5e-4)
    assert np.degrees(np.arccos(pose.axis[2])) < 1.0
    # the visible points' own centre is pulled towards the camera: the fit must beat it
    centroid_error = np.linalg.norm(points.mean(axis=0)[:2] - center[:2])
    assert np.linalg.norm(pose.center[:2] - center[:2]) < centroid_error / 3


def test_fit_ring_of_a_tilted_ring_in_the_hand():
    rng = np.random.default_rng(1)
    axis = np.array([np.sin(1.0), 0.0, np.cos(1.0)])  # 57 deg from vertical
    center = np.array([0.45, 0.0, 0.15])
    points = _visible_torus(center, axis, np.array([1.12, 0.0, 0.72]), rng)
    pose = fit_ring(points)
    np.testing.assert_allclose(pose.center, center, atol=1e-3)
    assert np.degrees(np.arccos(abs(pose.axis @ axis))) < 2.0
    assert pose.axis[2] > 0
    with pytest.raises(ValueError, match="points"):
        fit_ring(points[:5])


@pytest.mark.parametrize(
    ("center", "expected"),
    [
        ((0.5, 0.2, 0.008), (0.5, 0.17, 0.008)),  # left of the x-axis: the rim's right side
        ((0.5, -0.2, 0.008), (0.5, -0.17, 0.008)),
        # straddling the axis: two rim points on it, the one nearer the base wins
        ((0.5, 0.01, 0.008), (0.5 - np.sqrt(R**2 - 0.01**2), 0.0, 0.008)),
    ],
)
def test_grasp_point_is_the_rim_point_nearest_the_base_x_axis(center, expected):
    point = rim_grasp_point(np.array(center), np.array([0.0, 0.0, 1.0]), R)
    np.testing.assert_allclose(point, expected, atol=3e-4)
    assert np.linalg.norm(point - np.array(center)) == pytest.approx(R, abs=1e-12)
    with pytest.raises(ValueError, match="radius"):
        rim_grasp_point(np.array(center), np.array([0.0, 0.0, 1.0]), 0.0)


def test_grasp_point_brute_force_on_tilted_rings():
    rng = np.random.default_rng(2)
    for _ in range(20):
        center = rng.uniform([0.3, -0.3, 0.0], [0.7, 0.3, 0.2])
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        point = rim_grasp_point(center, axis, R)
        e1, e2 = plane_basis(axis)
        angles = np.linspace(0, 2 * np.pi, 100000)
        rim = center + R * (np.cos(angles)[:, None] * e1 + np.sin(angles)[:, None] * e2)
        best = np.hypot(rim[:, 1], rim[:, 2]).min()
        assert np.hypot(point[1], point[2]) <= best + 1e-4
        assert abs((point - center) @ axis) < 1e-12


def test_fit_peg_from_its_visible_half_wall_and_top():
    rng = np.random.default_rng(3)
    foot, radius, height = np.array([0.45, -0.2, 0.0]), 0.01, 0.1
    angles = rng.uniform(-np.pi / 2, np.pi / 2, 400)  # the half facing +x (the camera)
    heights = rng.uniform(0.04, height, 400)
    wall = np.column_stack(
        [foot[0] + radius * np.cos(angles), foot[1] + radius * np.sin(angles), heights]
    )
    disk = foot + np.column_stack([rng.uniform(-0.007, 0.007, (100, 2)), np.full(100, height)])
    pose = fit_peg(np.concatenate([wall, disk]), BOARD, top_margin=0.006)
    np.testing.assert_allclose(pose.position, foot, atol=2e-4)
    assert pose.radius == pytest.approx(radius, abs=2e-4)
    assert pose.height == pytest.approx(height)


def test_ring_around_peg():
    peg = PegPose(np.array([0.5, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), 0.01, 0.1)
    axis = np.array([0.0, 0.0, 1.0])
    threaded = RingPose(np.array([0.512, 0.0, TUBE]), axis, R, TUBE)  # leaning on the peg
    beside = RingPose(np.array([0.55, 0.0, TUBE]), axis, R, TUBE)
    above = RingPose(np.array([0.5, 0.0, 0.15]), axis, R, TUBE)  # held over the peg
    assert ring_around_peg(threaded, peg)
    assert not ring_around_peg(beside, peg)
    assert not ring_around_peg(above, peg)
    # tilted 40 degrees about y, the peg's axis meeting its plane 5 mm from the centre: threaded
    tilted = np.array([math.sin(0.7), 0.0, math.cos(0.7)])
    assert ring_around_peg(RingPose(np.array([0.505, 0.0, 0.03]), tilted, R, TUBE), peg)
    # the same tilt with the centre a hole's radius less 1 mm beside the axis: it leans on the
    # peg from outside (the peg would pass through its tube), though its centre is over the hole
    hole = R - TUBE
    outside = RingPose(np.array([0.5 + hole - 0.001, 0.0, 0.03]), tilted, R, TUBE)
    assert not ring_around_peg(outside, peg)
    # standing on edge over the peg's foot: no peg passes through it
    on_edge = RingPose(np.array([0.5, 0.0, R + TUBE]), np.array([0.0, 1.0, 0.0]), R, TUBE)
    assert not ring_around_peg(on_edge, peg)
