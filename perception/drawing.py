"""The annotated camera view: segmented clusters, colorIDs, ring poses and grasp points.

The upper row of Fig. 5 in Ginesi et al.: the camera image with each segmented cluster
tinted and outlined in its colorID and labelled with its kind, each ring's centre and the
grasp point on its rim (the rim point nearest to the base's x-axis, drawn dashed), and, while
a ring is carried, the projected end-effector with the tracking radius. A panel beside it
shows the same clusters from above in the base frame, where the grasp rule is plain to see.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np

from perception.pipeline import Cluster, Perception
from perception.pointcloud import project_points

__all__ = ["TopView", "annotate", "write_png"]

_BGR = {
    "red": (40, 40, 220),
    "green": (50, 170, 30),
    "blue": (220, 90, 30),
    "yellow": (20, 200, 230),
    "grey": (80, 80, 80),
}
_UNKNOWN_BGR = (200, 0, 200)
_ROBOT_BGR = (110, 110, 110)
_WHITE = (255, 255, 255)
_BLACK = (0, 0, 0)
_AXIS_BGR = (0, 170, 230)
_TRACKED_BGR = (0, 160, 0)
_LOST_BGR = (0, 0, 220)
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_VIEW_WIDTH = 640  # pixels: the width the labels and markers are sized for
_PANEL_ASPECT = 0.9  # top-view panel width / image height


@dataclasses.dataclass(frozen=True)
class TopView:
    """What the top-view panel shows: base-frame ranges (metres) and whether the base's
    x-axis (the paper's grasp rule) is drawn."""

    x: tuple[float, float] = (0.25, 0.75)
    y: tuple[float, float] = (-0.32, 0.32)
    base_axis: bool = True


def _color_bgr(cluster_or_name: Cluster | str | None) -> tuple[int, int, int]:
    if isinstance(cluster_or_name, Cluster):
        if cluster_or_name.kind == "robot":
            return _ROBOT_BGR
        if cluster_or_name.kind == "unknown":
            return _UNKNOWN_BGR
        cluster_or_name = cluster_or_name.color
    return _BGR.get(cluster_or_name or "", _UNKNOWN_BGR)


def _int_pixel(uv: np.ndarray) -> tuple[int, int]:
    u, v = np.rint(uv).astype(int)
    return int(u), int(v)


def _pixel(point: np.ndarray, K: np.ndarray, T: np.ndarray) -> tuple[int, int] | None:
    uv = project_points(np.asarray(point)[None], K, T)[0][0]
    return _int_pixel(uv) if np.all(np.isfinite(uv)) else None


class _Labels:
    """Boxed text labels placed so that they do not cover one another."""

    def __init__(self, image: np.ndarray) -> None:
        self.image = image
        self.placed: list[tuple[int, int, int, int]] = []

    def add(self, text: str, anchor: tuple[int, int], color: tuple, scale: float = 0.42) -> None:
        (width, height), _ = cv2.getTextSize(text, _FONT, scale, 1)
        rows, cols = self.image.shape[:2]
        x = int(np.clip(anchor[0] - width // 2, 2, cols - width - 4))
        y = int(np.clip(anchor[1], height + 4, rows - 4))
        for shift in (0, 1, -1, 2, -2, 3, -3):
            top = int(np.clip(y + shift * (height + 8), height + 4, rows - 4))
            box = (x - 3, top - height - 4, x + width + 3, top + 4)
            if not any(_overlap(box, other) for other in self.placed):
                y = top
                break
        box = (x - 3, y - height - 4, x + width + 3, y + 4)
        self.placed.append(box)
        cv2.rectangle(self.image, box[:2], box[2:], _WHITE, -1)
        cv2.rectangle(self.image, box[:2], box[2:], color, 1)
        cv2.putText(self.image, text, (x, y), _FONT, scale, _BLACK, 1, cv2.LINE_AA)


def _overlap(a: tuple, b: tuple) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _mask(cluster: Cluster, shape: tuple[int, int], spacing: int) -> np.ndarray:
    """The cluster's image region: its sparse pixels (one per voxel) closed into an area."""
    mask = np.zeros(shape, dtype=np.uint8)
    mask[cluster.pixels[:, 0], cluster.pixels[:, 1]] = 255
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * spacing + 1, 2 * spacing + 1))
    return cv2.morphologyEx(mask, cv2.MORPH_CLOSE, kernel, iterations=2)


def _dashed(image: np.ndarray, uv: np.ndarray, color: tuple) -> None:
    for a, b in zip(uv[:-1:2], uv[1::2], strict=True):  # every other segment: dashes
        if np.all(np.isfinite([a, b])):
            cv2.line(image, _int_pixel(a), _int_pixel(b), color, 1, cv2.LINE_AA)


def _grasp_marker(image: np.ndarray, center, grasp, color: tuple, size: int = 6) -> None:
    cv2.drawMarker(image, center, _BLACK, cv2.MARKER_CROSS, 2 * size - 2, 1, cv2.LINE_AA)
    cv2.line(image, center, grasp, _BLACK, 1, cv2.LINE_AA)
    cv2.circle(image, grasp, size, _WHITE, -1, cv2.LINE_AA)
    cv2.circle(image, grasp, size, _BLACK, 1, cv2.LINE_AA)
    cv2.circle(image, grasp, size // 2, color, -1, cv2.LINE_AA)


def _top_view(
    perception: Perception, clusters: list[Cluster], height: int, view: TopView
) -> np.ndarray:
    """The clusters seen from above in the base frame, as the camera faces the robot.

    The base's x-axis runs up the panel towards the robot; +y is to the right.
    """
    width = int(height * _PANEL_ASPECT)
    panel = np.full((height, width, 3), 250, dtype=np.uint8)
    scale = min((height - 80) / np.ptp(view.x), (width - 20) / np.ptp(view.y))  # px / m
    top = (height - np.ptp(view.x) * scale) / 2 + 10

    def to_pixel(xy: np.ndarray) -> np.ndarray:
        xy = np.atleast_2d(xy)
        u = width / 2 + (xy[:, 1] - np.mean(view.y)) * scale
        v = top + (xy[:, 0] - view.x[0]) * scale
        return np.rint(np.column_stack([u, v])).astype(int)

    axis = to_pixel(np.column_stack([np.linspace(*view.x, 41), np.zeros(41)]))
    if view.base_axis:
        _dashed(panel, axis.astype(float), _AXIS_BGR)
    for cluster in clusters:
        if cluster.kind == "robot":
            continue
        uv = to_pixel(cluster.points[:, :2])
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
        panel[uv[inside, 1], uv[inside, 0]] = _color_bgr(cluster)
    for peg in perception.pegs:
        center = _int_pixel(to_pixel(peg.pose.position[:2])[0])
        radius = max(3, round(peg.pose.radius * scale)) if np.isfinite(peg.pose.radius) else 5
        cv2.circle(panel, center, radius, _color_bgr(peg.color), -1, cv2.LINE_AA)
        cv2.circle(panel, center, radius, _BLACK, 1, cv2.LINE_AA)
    for ring in perception.rings:
        center = _int_pixel(to_pixel(ring.pose.center[:2])[0])
        grasp = _int_pixel(to_pixel(ring.grasp_point[:2])[0])
        cv2.circle(panel, center, round(ring.pose.radius * scale), _BLACK, 1, cv2.LINE_AA)
        _grasp_marker(panel, center, grasp, _color_bgr(ring.color), size=5)
    text = [
        ("top view, base frame: point clusters,", 16),
        ("ring centrelines, grasp points, pegs", 30),
    ]
    for line, row in text:
        cv2.putText(panel, line, (8, row), _FONT, 0.42, _BLACK, 1, cv2.LINE_AA)
    if view.base_axis:
        tip, end = _int_pixel(axis[0]), _int_pixel(axis[-1])
        text = f"x = {view.x[0]:.2f} m (base this way)"
        cv2.putText(panel, text, (tip[0] + 6, tip[1] + 4), _FONT, 0.4, _AXIS_BGR, 1)
        cv2.putText(panel, "base x-axis", (end[0] + 6, end[1]), _FONT, 0.4, _AXIS_BGR, 1)
    cv2.putText(panel, "+y", (width - 30, int(top) - 6), _FONT, 0.4, _BLACK, 1)
    bar = (width - 20 - round(0.1 * scale), height - 14)
    cv2.line(panel, bar, (width - 20, height - 14), _BLACK, 2)
    cv2.putText(panel, "10 cm", (bar[0], height - 20), _FONT, 0.4, _BLACK, 1, cv2.LINE_AA)
    cv2.line(panel, (0, 0), (0, height - 1), _BLACK, 1)
    return panel


def annotate(
    frame: object, perception: Perception, spacing: int = 1, view: TopView | None = None
) -> np.ndarray:
    """Draw ``perception`` over ``frame.rgb``.

    Parameters
    ----------
    frame : object with ``rgb`` (H, W, 3) uint8, ``K`` (3, 3), ``T_base_camera`` (4, 4)
    perception : Perception
        The result of ``Perceiver.perceive`` on this frame.
    spacing : int
        Pixel spacing of the clusters' points (the pipeline's stride), to fill their areas.
    view : TopView, optional
        The top-view panel's extent (default: the peg-and-ring workspace).

    Returns
    -------
    ndarray, shape (H, W + 0.9 H, 3), uint8
        RGB: the annotated camera view and, to its right, the top view.
    """
    # The labels are sized for a view about 640 pixels wide: a smaller frame is drawn on
    # enlarged by a whole factor (each pixel a block), with its intrinsics and pixels scaled.
    zoom = max(1, round(_VIEW_WIDTH / np.asarray(frame.rgb).shape[1]))
    rgb = np.asarray(frame.rgb).repeat(zoom, axis=0).repeat(zoom, axis=1)
    K, T = np.asarray(frame.K, dtype=float).copy(), frame.T_base_camera
    K[:2] *= zoom
    K[:2, 2] += (zoom - 1) / 2.0  # pixel centres: the block of pixel 0 is centred at (zoom-1)/2
    spacing *= zoom
    photo = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    faded = cv2.addWeighted(photo, 0.6, np.full_like(photo, 255), 0.4, 0.0)
    tint = faded.copy()
    clusters = list(perception.clusters)
    if not any(c.kind == "peg" for c in clusters):  # segmented in an earlier frame: cached
        clusters += [p.cluster for p in perception.pegs]
    outlines = []
    clusters = [dataclasses.replace(c, pixels=c.pixels * zoom + (zoom - 1) // 2) for c in clusters]
    for cluster in clusters:
        mask = _mask(cluster, rgb.shape[:2], spacing)
        if cluster.kind != "robot":
            tint[mask > 0] = _color_bgr(cluster)
        contours, _ = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
        outlines.append((contours, cluster))
    image = cv2.addWeighted(faded, 0.4, tint, 0.6, 0.0)
    labels = _Labels(image)

    view = view or TopView()
    if view.base_axis:
        xs = np.linspace(0.0, 1.0, 41)
        axis = project_points(np.column_stack([xs, np.zeros((41, 2))]), K, T)[0]
        _dashed(image, axis, _AXIS_BGR)
    for contours, cluster in outlines:
        thickness = 1 if cluster.kind == "robot" else 2
        cv2.drawContours(image, contours, -1, _color_bgr(cluster), thickness, cv2.LINE_AA)
        if cluster.kind in ("unknown", "rejected"):
            row, col = cluster.pixels.min(axis=0)
            text = "no colorID" if cluster.kind == "unknown" else f"{cluster.color}?"
            labels.add(text, (int(col), int(row) - 6), _color_bgr(cluster))

    for peg in perception.pegs:
        top = _pixel(peg.pose.position + peg.pose.axis * peg.pose.height, K, T)
        if top is not None:
            text = f"{peg.id} peg, {peg.pose.height * 100:.1f} cm"
            labels.add(text, (top[0], top[1] - 10), _color_bgr(peg.color))

    for ring in perception.rings:
        center = _pixel(ring.pose.center, K, T)
        grasp = _pixel(ring.grasp_point, K, T)
        if center is None or grasp is None:
            continue
        _grasp_marker(image, center, grasp, _color_bgr(ring.color))
        text = f"{ring.color} ring" + (", on peg" if ring.on_peg else "")
        text += " (hidden: last seen here)" if ring.hidden else ""
        labels.add(text, (center[0], center[1] + 38), _color_bgr(ring.color))

    tracking = perception.tracking
    if tracking is not None:
        tracking = dataclasses.replace(
            tracking,
            ee_pixel=tracking.ee_pixel * zoom + (zoom - 1) / 2.0,
            centroid=None
            if tracking.centroid is None
            else tracking.centroid * zoom + (zoom - 1) / 2.0,
            distance_px=tracking.distance_px * zoom,
            radius_px=tracking.radius_px * zoom,
        )
    if tracking is not None and np.all(np.isfinite(tracking.ee_pixel)):
        ee = _int_pixel(tracking.ee_pixel)
        status = _TRACKED_BGR if tracking.tracked else _LOST_BGR
        cv2.circle(image, ee, int(np.rint(tracking.radius_px)), status, 1, cv2.LINE_AA)
        cv2.drawMarker(image, ee, status, cv2.MARKER_TILTED_CROSS, 12, 2, cv2.LINE_AA)
        if tracking.centroid is not None:
            centroid = _int_pixel(tracking.centroid)
            cv2.drawMarker(image, centroid, status, cv2.MARKER_DIAMOND, 10, 2, cv2.LINE_AA)
            cv2.line(image, ee, centroid, status, 1, cv2.LINE_AA)
        distance = "no blob" if tracking.centroid is None else f"{tracking.distance_px:.0f} px"
        state = "tracked" if tracking.tracked else "LOST"
        text = f"{tracking.color} ring {state} ({distance} / {tracking.radius_px:.0f})"
        labels.add(text, (ee[0], ee[1] - int(tracking.radius_px) - 8), status)

    rows = image.shape[0]
    legend = "o grasp point (the rim point nearest the base x-axis)   + ring centre"
    if not view.base_axis:
        legend = "o grasp point (perception's rim point)   + ring centre"
    width = cv2.getTextSize(legend, _FONT, 0.42, 1)[0][0]
    labels.add(legend, (width // 2 + 8, rows - 10), _BLACK)
    for i, message in enumerate(perception.diagnostics[:4]):
        cv2.putText(image, message[:95], (8, 16 + 16 * i), _FONT, 0.4, _UNKNOWN_BGR, 1, cv2.LINE_AA)
    panel = _top_view(perception, clusters, rows, view)
    return cv2.cvtColor(np.hstack([image, panel]), cv2.COLOR_BGR2RGB)


def write_png(path: str | Path, image: np.ndarray) -> Path:
    """Write an RGB image (H, W, 3) uint8 as PNG; returns the path."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"path must end in .png, got {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(np.asarray(image), cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path}")
    return path
