"""Plane segmentation (RANSAC) and Euclidean clustering of point clouds.

The signatures follow Open3D's vocabulary: ``segment_plane`` returns the plane
``(a, b, c, d)`` with ``a x + b y + c z + d = 0`` and the inlier indices; clustering returns
one label per point with ``-1`` for points in no cluster.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

__all__ = ["cluster_euclidean", "fit_plane", "plane_distances", "segment_plane"]

_BATCH = 64  # hypotheses scored together: one (n, 64) product instead of 64 passes
_SCORING_POINTS = 4096
"""Hypotheses are ranked on a random subset this large; the winner's inliers are then counted
on every point. A subset of 4096 estimates a plane's inlier ratio within about 1.5 % (one
standard deviation at 50 %), and ranking 64 hypotheses on it costs a tenth of the full
40 000-point cloud."""


def _check_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError(f"{name} must be finite")
    return points


def _canonical_sign(planes: np.ndarray) -> np.ndarray:
    """Flip each plane (k, 4) so that its normal's largest component is positive."""
    largest = np.take_along_axis(
        planes[:, :3], np.abs(planes[:, :3]).argmax(axis=1)[:, None], axis=1
    )
    return planes * np.where(largest < 0, -1.0, 1.0)


def _fit_planes(samples: np.ndarray) -> np.ndarray:
    """Least-squares planes through each sample set (b, k, 3); NaN rows for degenerate sets.

    Three points give their plane by a cross product; more, the eigenvector of the smallest
    eigenvalue of their scatter matrix (total least squares).
    """
    centroids = samples.mean(axis=1)
    if samples.shape[1] == 3:
        normals = np.cross(samples[:, 1] - samples[:, 0], samples[:, 2] - samples[:, 0])
        lengths = np.linalg.norm(normals, axis=1)
        # collinear or repeated points span no plane
        degenerate = lengths <= 1e-12 * np.maximum(np.abs(samples).max(axis=(1, 2)), 1.0)
        normals = normals / np.where(degenerate, 1.0, lengths)[:, None]
    else:
        centred = samples - centroids[:, None, :]
        eigenvalues, eigenvectors = np.linalg.eigh(np.einsum("bki,bkj->bij", centred, centred))
        normals = eigenvectors[:, :, 0]
        degenerate = eigenvalues[:, 1] <= 1e-12 * np.maximum(eigenvalues[:, 2], 1e-300)
    planes = np.column_stack([normals, -np.einsum("ij,ij->i", normals, centroids)])
    planes[degenerate] = np.nan
    return _canonical_sign(planes)


def fit_plane(points: np.ndarray) -> np.ndarray:
    """Total-least-squares plane (4,) through ``points`` (n >= 3, 3); NaN if degenerate."""
    points = _check_points(points)
    if len(points) < 3:
        raise ValueError(f"points must hold at least 3 points, got {len(points)}")
    return _fit_planes(points[None])[0]


def plane_distances(points: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """Signed distances (n,) of ``points`` (n, 3) (or one point (3,)) to a unit-normal ``plane`` (4,)."""
    # einsum, not matmul: BLAS would spread this small product over threads that then spin
    return np.einsum("...j,j->...", points, plane[:3]) + plane[3]


def segment_plane(
    points: np.ndarray,
    distance_threshold: float,
    ransac_n: int = 3,
    num_iterations: int = 1000,
    rng: np.random.Generator | int | None = None,
    probability: float = 0.999999,
) -> tuple[np.ndarray, np.ndarray]:
    """Find the plane with the most inliers by RANSAC, then refit it to its inliers.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
    distance_threshold : float
        A point is an inlier when its distance to the plane is at most this (metres).
    ransac_n : int
        Points per hypothesis (>= 3); the hypothesis is their least-squares plane.
    num_iterations : int
        Maximum number of hypotheses.
    rng : numpy Generator, int seed or None
    probability : float in (0, 1]
        Stop early once a better plane would have been sampled with this probability, given
        the best inlier ratio so far (the adaptive count Open3D and scikit-learn use);
        1 always runs ``num_iterations``.

    Hypotheses are drawn from all points but ranked on a random subset of at most 4096 of
    them; the best one's inliers are then taken from all points and the plane refitted to
    them by total least squares (kept if it has at least as many inliers).

    Returns
    -------
    plane : ndarray, shape (4,)
        ``(a, b, c, d)``, unit normal ``(a, b, c)`` with its largest component positive.
        All NaN when no sample spanned a plane.
    inliers : ndarray, shape (k,), int
        Indices of the points within ``distance_threshold`` of the refitted plane, ascending;
        empty when no plane was found.
    """
    points = _check_points(points)
    if not distance_threshold > 0:
        raise ValueError(f"distance_threshold must be > 0, got {distance_threshold}")
    if int(ransac_n) != ransac_n or ransac_n < 3:
        raise ValueError(f"ransac_n must be an int >= 3, got {ransac_n!r}")
    if int(num_iterations) != num_iterations or num_iterations < 1:
        raise ValueError(f"num_iterations must be an int >= 1, got {num_iterations!r}")
    if not 0 < probability <= 1:
        raise ValueError(f"probability must be in (0, 1], got {probability}")
    no_plane = np.full(4, np.nan), np.zeros(0, dtype=int)
    n = len(points)
    if n < ransac_n:
        return no_plane
    rng = np.random.default_rng(rng)

    scoring = points if n <= _SCORING_POINTS else points[rng.choice(n, _SCORING_POINTS, False)]
    best_plane, best_count = None, 0
    tried, needed = 0, num_iterations
    while tried < min(needed, num_iterations):
        batch = min(_BATCH, num_iterations - tried)
        samples = rng.integers(0, n, size=(batch, ransac_n))
        planes = _fit_planes(points[samples])
        distances = np.einsum("ij,kj->ik", scoring, planes[:, :3]) + planes[:, 3]
        counts = (np.abs(distances) <= distance_threshold).sum(axis=0)
        best = int(np.argmax(counts))  # NaN planes count zero inliers
        if counts[best] > best_count:
            best_plane, best_count = planes[best], int(counts[best])
            ratio = best_count / len(scoring)
            needed = _iterations_needed(ratio, ransac_n, probability, num_iterations)
        tried += batch
    if best_plane is None or best_count < ransac_n:
        return no_plane

    inliers = np.flatnonzero(np.abs(plane_distances(points, best_plane)) <= distance_threshold)
    refit = _fit_planes(points[inliers][None])[0]
    refit_inliers = np.flatnonzero(np.abs(plane_distances(points, refit)) <= distance_threshold)
    if len(refit_inliers) >= len(inliers):
        return refit, refit_inliers
    return best_plane, inliers


def _iterations_needed(inlier_ratio: float, ransac_n: int, probability: float, cap: int) -> int:
    """Hypotheses needed to draw one all-inlier sample with ``probability``."""
    if probability >= 1.0:
        return cap
    all_inliers = inlier_ratio**ransac_n
    if all_inliers >= 1.0:
        return 1
    if all_inliers <= 0.0:
        return cap
    return min(cap, math.ceil(math.log(1.0 - probability) / math.log(1.0 - all_inliers)))


def cluster_euclidean(
    points: np.ndarray,
    tolerance: float,
    min_points: int = 1,
    max_points: int | None = None,
) -> np.ndarray:
    """Euclidean clustering: connected components of the "within ``tolerance``" graph.

    Two points share a cluster when a chain of points, each within ``tolerance`` of the next,
    joins them (PCL's EuclideanClusterExtraction; Open3D's ``cluster_dbscan`` with
    ``min_points=1`` gives the same partition).

    Parameters
    ----------
    points : ndarray, shape (n, 3)
    tolerance : float
        Largest gap inside a cluster, metres (> 0).
    min_points, max_points : int
        Clusters with fewer or more points are labelled noise (-1).

    Returns
    -------
    labels : ndarray, shape (n,), int
        ``0 .. k-1`` by decreasing cluster size (ties by the lowest point index), -1 for noise.
    """
    points = _check_points(points)
    if not tolerance > 0:
        raise ValueError(f"tolerance must be > 0, got {tolerance}")
    if int(min_points) != min_points or min_points < 1:
        raise ValueError(f"min_points must be an int >= 1, got {min_points!r}")
    if max_points is not None and max_points < min_points:
        raise ValueError(f"max_points must be >= min_points, got {max_points} < {min_points}")
    n = len(points)
    labels = np.full(n, -1, dtype=int)
    if n == 0:
        return labels
    pairs = cKDTree(points).query_pairs(tolerance, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), (n, n))
    _, component = connected_components(graph, directed=False)
    sizes = np.bincount(component)
    first = np.full(len(sizes), n)
    np.minimum.at(first, component, np.arange(n))
    kept = np.flatnonzero((sizes >= min_points) & (sizes <= (max_points or n)))
    kept = kept[np.lexsort((first[kept], -sizes[kept]))]
    relabel = np.full(len(sizes), -1, dtype=int)
    relabel[kept] = np.arange(len(kept))
    return relabel[component]
