"""The annotated camera view: segmented clusters, colorIDs, ring poses and grasp points.

The upper row of Fig. 5 in Ginesi et al.: the camera image with each segmented cluster
outlined and tinted, labelled with its colorID and kind, each ring's centre and the grasp
point on its rim (the rim point nearest to the base's x-axis, drawn as a dashed line), and,
while a ring is carried, the projected end-effector with the tracking radius.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from perception.pipeline import Cluster, Perception
from perception.pointcloud import project_points

__all__ = ["annotate", "write_png"]

_BGR = {"red": (40, 40, 230), "green": (60, 190, 40), "blue": (230, 90, 30)}
_UNKNOWN_BGR = (200, 0, 200)
_ROBOT_BGR = (110, 110, 110)
_WHITE = (255, 255, 255)
_BLACK = (0, 0, 0)
_YELLOW = (0, 220, 255)
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _color_bgr(name: str | None) -> tuple[int, int, int]:
    return _BGR.get(name, _UNKNOWN_BGR) if name else _UNKNOWN_BGR


def _mask(cluster: Cluster, shape: tuple[int, int], spacing: int) -> np.ndarray:
    """The cluster's image region: its (sparse) pixels closed into a filled area."""
    mask = np.zeros(shape, dtype=np.uint8)
    mask[cluster.pixels[:, 0], cluster.pixels[:, 1]] = 255
    size = 2 * spacing + 1
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    return cv2.morphologyEx(cv2.dilate(mask, kernel), cv2.MORPH_CLOSE, kernel)


def _label(image: np.ndarray, text: str, origin: tuple[int, int], color: tuple) -> None:
    x, y = origin
    (width, height), _ = cv2.getTextSize(text, _FONT, 0.45, 1)
    x = int(np.clip(x, 2, image.shape[1] - width - 2))
    y = int(np.clip(y, height + 4, image.shape[0] - 4))
    cv2.rectangle(image, (x - 2, y - height - 3), (x + width + 2, y + 3), _WHITE, -1)
    cv2.rectangle(image, (x - 2, y - height - 3), (x + width + 2, y + 3), color, 1)
    cv2.putText(image, text, (x, y), _FONT, 0.45, _BLACK, 1, cv2.LINE_AA)


def _int_pixel(uv: np.ndarray) -> tuple[int, int]:
    u, v = np.rint(uv).astype(int)
    return int(u), int(v)


def _pixel(point: np.ndarray, K: np.ndarray, T: np.ndarray) -> tuple[int, int] | None:
    uv = project_points(np.asarray(point)[None], K, T)[0][0]
    if not np.all(np.isfinite(uv)):
        return None
    return _int_pixel(uv)


def _dashed_x_axis(image: np.ndarray, K: np.ndarray, T: np.ndarray) -> None:
    """The base frame's x-axis (y = z = 0), to which the grasp points are nearest."""
    xs = np.linspace(0.0, 1.0, 41)
    uv = project_points(np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)]), K, T)[0]
    for a, b in zip(uv[:-1:2], uv[1::2], strict=True):  # every other segment: dashes
        if np.all(np.isfinite([a, b])):
            cv2.line(image, _int_pixel(a), _int_pixel(b), _YELLOW, 1, cv2.LINE_AA)
    end = uv[-4]
    if np.all(np.isfinite(end)):
        _label(image, "base x-axis", (int(end[0]) + 6, int(end[1]) - 6), _YELLOW)


def annotate(frame: object, perception: Perception, spacing: int = 2) -> np.ndarray:
    """Draw ``perception`` over ``frame.rgb``.

    Parameters
    ----------
    frame : object with ``rgb`` (H, W, 3) uint8, ``K`` (3, 3), ``T_base_camera`` (4, 4)
    perception : Perception
        The result of ``Perceiver.perceive`` on this frame.
    spacing : int
        Pixel spacing of the clusters' points (the pipeline's stride), to fill their areas.

    Returns
    -------
    ndarray, shape (H, W, 3), uint8
        RGB.
    """
    rgb = np.asarray(frame.rgb)
    K, T = frame.K, frame.T_base_camera
    image = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    faded = cv2.addWeighted(image, 0.55, np.full_like(image, 255), 0.45, 0.0)
    tint = faded.copy()
    outlines = []
    clusters = list(perception.clusters)
    # pegs are segmented once; later frames draw the cached ones
    if not any(c.kind == "peg" for c in clusters):
        clusters += [p.cluster for p in perception.pegs]
    for cluster in clusters:
        mask = _mask(cluster, rgb.shape[:2], spacing)
        if cluster.kind == "robot":
            color = _ROBOT_BGR
        else:
            color = _color_bgr(cluster.color if cluster.kind != "unknown" else None)
            tint[mask > 0] = color
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        outlines.append((contours, color, cluster))
    image = cv2.addWeighted(faded, 0.45, tint, 0.55, 0.0)
    _dashed_x_axis(image, K, T)
    robot = [c for c in clusters if c.kind == "robot"]
    if robot:
        largest = max(robot, key=lambda c: len(c.points))
        row, col = largest.pixels.min(axis=0)
        _label(image, "robot (no colorID)", (int(col), int(row) + 14), _ROBOT_BGR)
    for contours, color, cluster in outlines:
        cv2.drawContours(
            image, contours, -1, color, 1 if cluster.kind == "robot" else 2, cv2.LINE_AA
        )
        if cluster.kind in ("unknown", "rejected"):
            row, col = cluster.pixels.min(axis=0)
            text = "no colorID" if cluster.kind == "unknown" else f"{cluster.color}: rejected"
            _label(image, text, (int(col), int(row) - 4), color)

    for peg in perception.pegs:
        top = _pixel(peg.pose.position + peg.pose.axis * peg.pose.height, K, T)
        if top is not None:
            text = f"{peg.color} peg  h {peg.pose.height * 100:.1f} cm"
            _label(image, text, (top[0] - 30, top[1] - 10), _color_bgr(peg.color))

    for ring in perception.rings:
        color = _color_bgr(ring.color)
        center = _pixel(ring.pose.center, K, T)
        grasp = _pixel(ring.grasp_point, K, T)
        if center is None or grasp is None:
            continue
        cv2.drawMarker(image, center, _BLACK, cv2.MARKER_CROSS, 10, 1, cv2.LINE_AA)
        cv2.line(image, center, grasp, _BLACK, 1, cv2.LINE_AA)
        cv2.circle(image, grasp, 6, _WHITE, -1, cv2.LINE_AA)
        cv2.circle(image, grasp, 6, _BLACK, 1, cv2.LINE_AA)
        cv2.circle(image, grasp, 3, color, -1, cv2.LINE_AA)
        text = f"{ring.color} ring" + ("  on peg" if ring.on_peg else "")
        _label(image, text, (center[0] - 30, center[1] + 36), color)

    tracking = perception.tracking
    if tracking is not None and np.all(np.isfinite(tracking.ee_pixel)):
        ee = _int_pixel(tracking.ee_pixel)
        status = (0, 170, 0) if tracking.tracked else (0, 0, 220)
        cv2.circle(image, ee, int(np.rint(tracking.radius_px)), status, 1, cv2.LINE_AA)
        cv2.drawMarker(image, ee, status, cv2.MARKER_TILTED_CROSS, 12, 2, cv2.LINE_AA)
        if tracking.centroid is not None:
            centroid = _int_pixel(tracking.centroid)
            cv2.drawMarker(image, centroid, status, cv2.MARKER_DIAMOND, 10, 2, cv2.LINE_AA)
            cv2.line(image, ee, centroid, status, 1, cv2.LINE_AA)
        state = "tracked" if tracking.tracked else "LOST"
        text = f"{tracking.color} ring {state} ({tracking.distance_px:.0f} px)"
        _label(image, text, (ee[0] + 10, ee[1] - int(tracking.radius_px) - 6), status)

    legend = "o grasp point   + ring centre   --- base x-axis"
    _label(image, legend, (8, image.shape[0] - 8), _BLACK)
    for i, message in enumerate(perception.diagnostics[:4]):
        _label(image, message[:90], (8, 18 + 20 * i), _UNKNOWN_BGR)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def write_png(path: str | Path, image: np.ndarray) -> Path:
    """Write an RGB image (H, W, 3) uint8 as PNG; returns the path."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"path must end in .png, got {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(np.asarray(image), cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path}")
    return path
