"""RANSAC plane segmentation and Euclidean clustering on synthetic clouds with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components
from scipy.spatial.distance import cdist

from perception.segmentation import cluster_euclidean, fit_plane, plane_distances, segment_plane


def _tilted_plane_cloud(rng, n_inliers=3000, n_outliers=1500, noise=0.001):
    """Points on z = 0.1 x - 0.2 y + 0.5 with noise, and outliers in a box around it."""
    normal = np.array([-0.1, 0.2, 1.0])
    normal /= np.linalg.norm(normal)
    plane = np.array([*normal, -0.5 / np.linalg.norm([-0.1, 0.2, 1.0])])
    xy = rng.uniform(-1.0, 1.0, size=(n_inliers, 2))
    on_plane = np.column_stack([xy, 0.1 * xy[:, 0] - 0.2 * xy[:, 1] + 0.5])
    on_plane += rng.normal(0.0, noise, size=on_plane.shape)
    outliers = rng.uniform([-1, -1, 0.0], [1, 1, 1.0], size=(n_outliers, 3))
    return np.concatenate([on_plane, outliers]), plane


def _angle_deg(a, b):
    return np.degrees(np.arccos(min(1.0, abs(float(np.dot(a, b))))))


def test_segment_plane_finds_a_noisy_tilted_plane_among_outliers():
    rng = np.random.default_rng(0)
    points, truth = _tilted_plane_cloud(rng)
    threshold = 0.005
    plane, inliers = segment_plane(points, threshold, rng=np.random.default_rng(1))
    assert _angle_deg(plane[:3], truth[:3]) < 0.2
    assert abs(plane_distances(np.zeros((1, 3)), plane)[0]) == pytest.approx(
        abs(truth[3]), abs=1e-3
    )
    expected = set(np.flatnonzero(np.abs(plane_distances(points, truth)) <= threshold))
    found = set(inliers.tolist())
    assert len(found & expected) / len(found | expected) > 0.98
    assert np.all(np.diff(inliers) > 0)  # ascending indices


def test_segment_plane_with_more_points_per_hypothesis():
    rng = np.random.default_rng(0)
    points, truth = _tilted_plane_cloud(rng, noise=0.0005)
    plane, inliers = segment_plane(points, 0.003, ransac_n=6, rng=0)
    assert _angle_deg(plane[:3], truth[:3]) < 0.2
    assert len(inliers) >= 2900


def test_segment_plane_prefers_the_larger_of_two_planes():
    rng = np.random.default_rng(0)
    big = np.column_stack([rng.uniform(0, 1, (2000, 2)), np.zeros(2000)])
    small = np.column_stack([np.full(1200, 2.0), rng.uniform(0, 1, (1200, 2))])  # x = 2
    points = np.concatenate([small, big])
    plane, inliers = segment_plane(points, 0.001, rng=0)
    np.testing.assert_allclose(plane, [0, 0, 1, 0], atol=1e-4)
    # all of the board z = 0, and of the wall x = 2 only the strip it shares with the board
    assert set(range(1200, 3200)) <= set(inliers.tolist())
    assert np.all(points[inliers][:, 2] <= 0.001)


def test_segment_plane_is_deterministic_for_a_seed():
    points, _ = _tilted_plane_cloud(np.random.default_rng(3), noise=0.003)
    first = segment_plane(points, 0.004, rng=7)
    second = segment_plane(points, 0.004, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])


def test_segment_plane_reports_no_plane_for_collinear_or_too_few_points():
    line = np.outer(np.linspace(0, 1, 50), [1.0, 2.0, 3.0])
    plane, inliers = segment_plane(line, 0.01, rng=0)
    assert np.all(np.isnan(plane)) and len(inliers) == 0
    plane, inliers = segment_plane(np.zeros((2, 3)), 0.01, rng=0)
    assert np.all(np.isnan(plane)) and len(inliers) == 0


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"points": np.zeros((5, 2)), "distance_threshold": 0.1}, "points"),
        ({"points": np.full((5, 3), np.nan), "distance_threshold": 0.1}, "points"),
        ({"points": np.zeros((5, 3)), "distance_threshold": 0.0}, "distance_threshold"),
        ({"points": np.zeros((5, 3)), "distance_threshold": 0.1, "ransac_n": 2}, "ransac_n"),
        (
            {"points": np.zeros((5, 3)), "distance_threshold": 0.1, "num_iterations": 0},
            "num_iterations",
        ),
        ({"points": np.zeros((5, 3)), "distance_threshold": 0.1, "probability": 0}, "probability"),
    ],
)
def test_segment_plane_names_the_bad_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        segment_plane(**kwargs)


def test_fit_plane_and_signed_distances():
    points = np.array([[0, 0, 1.0], [1, 0, 1.0], [0, 1, 1.0], [1, 1, 1.0]])
    plane = fit_plane(points)
    np.testing.assert_allclose(plane, [0, 0, 1, -1], atol=1e-12)
    np.testing.assert_allclose(
        plane_distances(np.array([[3, 4, 1.5], [0, 0, 0]]), plane), [0.5, -1]
    )


def _blob(rng, center, n, spread=0.005):
    return np.asarray(center) + rng.normal(0, spread, size=(n, 3))


def test_clusters_are_separated_labelled_by_size_with_noise_minus_one():
    rng = np.random.default_rng(0)
    blobs = [_blob(rng, (0, 0, 0), 150), _blob(rng, (0.3, 0, 0), 400), _blob(rng, (0, 0.3, 0), 250)]
    noise = rng.uniform(1.0, 2.0, size=(30, 3))  # sparse: no two within the tolerance
    points = np.concatenate([*blobs, noise])
    labels = cluster_euclidean(points, tolerance=0.02, min_points=10)
    sizes = [150, 400, 250]
    starts = np.cumsum([0, *sizes])
    by_size = {400: 0, 250: 1, 150: 2}
    for size, start in zip(sizes, starts, strict=False):
        assert set(labels[start : start + size]) == {by_size[size]}
    assert np.all(labels[-30:] == -1)


def test_clustering_matches_brute_force_connected_components():
    rng = np.random.default_rng(0)
    points = rng.uniform(0, 0.2, size=(400, 3))
    tolerance = 0.02
    adjacency = cdist(points, points) <= tolerance
    _, truth = connected_components(adjacency, directed=False)
    labels = cluster_euclidean(points, tolerance)
    # the same partition: a bijection between label sets
    pairs = set(zip(truth.tolist(), labels.tolist(), strict=True))
    assert len(pairs) == len(set(truth)) == len(set(labels))


def test_clustering_follows_chains_and_splits_at_gaps():
    line = np.column_stack([np.arange(0, 0.2, 0.005), np.zeros(40), np.zeros(40)])
    assert set(cluster_euclidean(line, 0.006)) == {0}
    gapped = line.copy()
    gapped[20:, 0] += 0.02
    labels = cluster_euclidean(gapped, 0.006)
    assert set(labels[:20]) != set(labels[20:])
    assert sorted(set(labels)) == [0, 1]


def test_clustering_is_invariant_to_point_order():
    rng = np.random.default_rng(1)
    points = np.concatenate([_blob(rng, (0, 0, 0), 100), _blob(rng, (0.2, 0, 0), 60)])
    order = rng.permutation(len(points))
    labels = cluster_euclidean(points, 0.02, min_points=5)
    shuffled = cluster_euclidean(points[order], 0.02, min_points=5)
    np.testing.assert_array_equal(labels[order], shuffled)


def test_clustering_size_limits_and_bad_input():
    rng = np.random.default_rng(2)
    points = np.concatenate([_blob(rng, (0, 0, 0), 100), _blob(rng, (1, 0, 0), 20)])
    labels = cluster_euclidean(points, 0.05, min_points=5, max_points=50)
    assert np.all(labels[:100] == -1) and np.all(labels[100:] == 0)
    assert len(cluster_euclidean(np.zeros((0, 3)), 0.01)) == 0
    with pytest.raises(ValueError, match="tolerance"):
        cluster_euclidean(points, 0.0)
    with pytest.raises(ValueError, match="min_points"):
        cluster_euclidean(points, 0.01, min_points=0)
    with pytest.raises(ValueError, match="max_points"):
        cluster_euclidean(points, 0.01, min_points=10, max_points=5)
