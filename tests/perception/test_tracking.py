"""The carried ring's blob against the projected end-effector."""

from __future__ import annotations

import numpy as np
import pytest

from perception.pointcloud import project_points
from perception.tracking import track_blob

K = np.array([[600.0, 0.0, 319.5], [0.0, 600.0, 239.5], [0.0, 0.0, 1.0]])
T = np.eye(4)  # camera at the base origin looking along +z
EE = np.array([0.0, 0.0, 1.0])  # projects to the principal point


def _blob(center_uv, half=5):
    rows, cols = np.mgrid[-half : half + 1, -half : half + 1]
    return np.column_stack([rows.ravel() + center_uv[1], cols.ravel() + center_uv[0]])


def test_tracked_within_the_radius_and_lost_beyond_it():
    ee_uv = project_points(EE[None], K, T)[0][0]
    near = track_blob("red", _blob(ee_uv + np.array([50, 0])), EE, K, T, radius_px=70)
    assert near.tracked and near.distance_px == pytest.approx(50, abs=1)
    far = track_blob("red", _blob(ee_uv + np.array([0, 90])), EE, K, T, radius_px=70)
    assert not far.tracked and far.distance_px == pytest.approx(90, abs=1)
    assert track_blob("red", _blob(ee_uv + np.array([0, 90])), EE, K, T, radius_px=100).tracked


def test_no_blob_or_an_end_effector_behind_the_camera_is_not_tracked():
    lost = track_blob("red", np.zeros((3, 2), dtype=int), EE, K, T, min_pixels=10)
    assert not lost.tracked and lost.centroid is None and lost.distance_px == np.inf
    behind = track_blob("red", _blob((319, 239)), np.array([0.0, 0.0, -1.0]), K, T)
    assert not behind.tracked
    with pytest.raises(ValueError, match="radius_px"):
        track_blob("red", _blob((319, 239)), EE, K, T, radius_px=0)
    with pytest.raises(ValueError, match="ee_position"):
        track_blob("red", _blob((319, 239)), np.array([0.0, 1.0]), K, T)
