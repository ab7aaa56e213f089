"""The perception pipeline: one RGB-D frame and the robot's state in, an Observation out.

Stages (the paper's, Fig. 5): HSV colorIDs -> depth to a point cloud in the base frame
(image-space stride, workspace crop) -> RANSAC plane (the board) -> the points above it on a
voxel grid -> pegs located once and cached -> Euclidean clusters per colorID -> rings (torus
pose, rim grasp point, on_peg) -> RGB tracking of the carried ring. The voxel grid comes
after the plane: the board is most of the cloud, RANSAC ranks its hypotheses on a random
subset anyway, and only what stands on the board needs an even density.

``Perceiver.perceive`` returns a ``Perception``: ``.observation`` is exactly DESIGN.md's
Observation (a JSON-ready dict), with ``sequence`` absent and ``last_action`` None: the
worker, which knows what it is running, fills ``last_action`` (and ``sequence`` if it fixes
one). What could not be seen is in ``.diagnostics``, kept out of the observation; perception
never invents a ring to fill a gap. The one ring reported without being seen is a ring hidden
behind the arm: the depth image holds something nearer exactly where it was last seen.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Mapping

import numpy as np

from perception.color import UNKNOWN, ColorTable
from perception.objects import (
    PegPose,
    RingPose,
    fit_peg,
    fit_ring,
    plane_basis,
    rim_grasp_point,
    ring_around_peg,
)
from perception.pointcloud import (
    camera_center,
    check_intrinsics,
    check_pose,
    occluded,
    pixel_rays,
    points_along_rays,
    ray_box_depths,
    voxel_downsample,
)
from perception.segmentation import cluster_euclidean, plane_distances, segment_plane
from perception.tracking import TrackingResult, track_blob

__all__ = [
    "Cluster",
    "PegDetection",
    "Perceiver",
    "Perception",
    "PerceptionConfig",
    "RingDetection",
]

logger = logging.getLogger(__name__)

STAGES = ("color", "cloud", "plane", "voxels", "pegs", "clusters", "rings", "tracking")
"""Keys of ``Perception.timings_ms`` and ``cpu_ms`` besides ``"total"``, in pipeline order."""


@dataclasses.dataclass(frozen=True)
class PerceptionConfig:
    """Parameters of the pipeline; the defaults suit the scene's D415-class camera
    rendered at 320x240.

    Lengths are metres in the base frame unless they say pixels.
    """

    colors: ColorTable = dataclasses.field(default_factory=ColorTable)
    pixel_stride: int = 1
    """Every n-th row and column of the depth image. The scene's 320x240 frame has 2.8 mm
    per pixel at 0.9 m, what a 3 mm voxel grid keeps; for a full 640x480 frame (1.4 mm per
    pixel) 2 gives the same cloud."""
    depth_range: tuple[float, float] = (0.10, 3.0)
    workspace_lower: tuple[float, float, float] = (0.25, -0.38, -0.05)
    workspace_upper: tuple[float, float, float] = (0.80, 0.38, 0.45)
    """The crop box: the scene's workspace (x 0.35..0.65, y -0.25..0.25) with a ring's
    reach around it and room above for the hand and the carried ring."""
    voxel_size: float = 0.003
    plane_distance_threshold: float = 0.004
    plane_iterations: int = 1000
    min_plane_fraction: float = 0.2
    """The board must hold at least this fraction of the cropped cloud."""
    seed: int = 0
    """Seeds RANSAC afresh for every frame, so one frame always gives one answer."""
    cluster_tolerance: float = 0.008
    min_cluster_points: int = 10
    min_ring_points: int = 20
    max_ring_radius: float = 0.06
    """A colored cluster reaching farther than this from its centroid is not a ring."""
    fragment_distance: float = 0.08
    """Clusters of one color this close (centroids) are pieces of one ring cut by the hand."""
    peg_min_height: float = 0.04
    start_peg_colors: tuple[str, ...] = ()
    """Colors that mark start pegs, several of them and never a ring (ring_transfer's grey).
    Their pegs are located together in the first frame that shows any, with the ids
    ``<color>1``, ``<color>2``, ... in order of x, then y; the other colors' pegs have their
    color as id."""
    start_peg_min_height: float = 0.02
    """Start-peg evidence: points this high above the board (no ring shares their color, so
    only the thinness of the column tells a peg; a short peg shows little above the ring
    lying around it)."""
    """Peg evidence: points this high above the board (a lying ring reaches 16 mm)."""
    peg_max_diameter: float = 0.04
    peg_clearance: float = 0.005
    """Points within the peg's radius plus this of a cached peg's axis belong to the peg."""
    robot_clearance: float = 0.15
    """Uncolored clusters this close to the end-effector are the hand, not a diagnostic."""
    tracking_radius_px: float = 70.0
    """The paper's threshold, in pixels of a frame with focal length ``tracking_focal_px``;
    a frame with another focal length scales it (35 px in the scene's 320x240 frame)."""
    tracking_focal_px: float = 659.4
    """fx of the D415's 640x480 mode, the frame the paper's 70 px are pixels of."""
    tracking_gate: float = 0.08
    """The carried ring's blob: its color pixels within this of the end-effector in 3-D."""
    tracking_lying_height: float | None = None
    """When set, a blob no higher than this above the board, with the end-effector more
    than this above the blob, is a ring that fell and lies below the hand, not one in it (a
    ring in the hand has its rim between the fingers). A gate wide enough for a large ring
    also holds such a ring; None: not checked."""
    tracking_min_pixels: int = 10
    occlusion_margin: float = 0.01
    """A ring not seen is hidden where the depth image holds a surface this much nearer."""
    carried_hidden_reach: float | None = None
    """When set, the carried ring, seen nowhere, is hidden in the hand (kept where it was
    last seen, and tracked) while the hand is within this of that centre and something
    nearer covers it. In ring_transfer the receiving hand comes from the camera's side and
    covers the ring it closes on (seed 2153: 0 of its pixels seen for 3 s). A ring that
    falls shows on the board, so it is not kept. None: a carried ring not seen is not kept."""
    settled_tolerance: float = 0.005
    """A ring settled on its peg and seen farther than this from there is a mis-fit."""
    settled_height: float = 0.02
    """A ring on its peg has settled once its centre is this close to the board: higher, it
    may still hang from the hand that let it go (ring_transfer seed 1884, move: wedged
    between the fingers and the hand at the peg's top, it went up with the retreat while
    it was kept on its peg)."""

    def __post_init__(self) -> None:
        positive = (
            "voxel_size",
            "plane_distance_threshold",
            "cluster_tolerance",
            "max_ring_radius",
            "fragment_distance",
            "peg_min_height",
            "start_peg_min_height",
            "peg_max_diameter",
            "tracking_radius_px",
            "tracking_focal_px",
            "tracking_gate",
            "occlusion_margin",
            "settled_tolerance",
            "settled_height",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if int(self.pixel_stride) != self.pixel_stride or self.pixel_stride < 1:
            raise ValueError(f"pixel_stride must be a positive int, got {self.pixel_stride!r}")
        unknown = [c for c in self.start_peg_colors if c not in self.colors.names]
        if unknown:
            raise ValueError(f"start_peg_colors {unknown} are not in colors {self.colors.names}")
        if not 0 < self.min_plane_fraction <= 1:
            raise ValueError(f"min_plane_fraction must be in (0, 1], got {self.min_plane_fraction}")
        for name in ("tracking_lying_height", "carried_hidden_reach"):
            if getattr(self, name) is not None and not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0 or None, got {getattr(self, name)}")

    @property
    def ring_colors(self) -> tuple[str, ...]:
        """The colors a ring can have: all but the start pegs' colors."""
        return tuple(c for c in self.colors.names if c not in self.start_peg_colors)


@dataclasses.dataclass(frozen=True)
class Cluster:
    """A segmented cluster, for drawing and diagnostics.

    Attributes
    ----------
    kind : str
        ``"ring"``, ``"peg"``, ``"robot"`` (uncolored, above the board or at the hand),
        ``"unknown"`` (uncolored, on the board: reported) or ``"rejected"`` (colored but not
        taken as a ring: too large, or a second cluster of a color).
    color : str or None
    points : ndarray, shape (n, 3)
    pixels : ndarray, shape (n, 2), int
        ``(row, column)`` of each point in the image.
    """

    kind: str
    color: str | None
    points: np.ndarray
    pixels: np.ndarray


@dataclasses.dataclass(frozen=True)
class RingDetection:
    """A ring seen in this frame.

    Attributes
    ----------
    color : str
    pose : RingPose
        Centre, axis, centreline and tube radii from the torus fit.
    grasp_point : ndarray, shape (3,)
        The rim point nearest to the base's x-axis.
    on_peg : bool
        Around the peg of its own color.
    around_peg : str or None
        The color of the peg it is around, if any.
    cluster : Cluster
        The cluster it was fitted to (of an earlier frame when ``hidden``).
    hidden : bool
        Not seen in this frame but hidden behind something nearer to the camera (the arm)
        where it was last seen: reported there, with a diagnostic.
    """

    color: str
    pose: RingPose
    grasp_point: np.ndarray
    on_peg: bool
    around_peg: str | None
    cluster: Cluster
    hidden: bool = False


@dataclasses.dataclass(frozen=True)
class PegDetection:
    """A peg located (once) and cached: its pose, the cluster it was found in and its id (its
    color, or ``<color><k>`` for a start peg)."""

    color: str
    pose: PegPose
    cluster: Cluster
    id: str


@dataclasses.dataclass(frozen=True)
class Perception:
    """What one frame showed.

    Attributes
    ----------
    observation : dict
        DESIGN.md's Observation, JSON-ready; ``last_action`` None for the caller to fill.
    diagnostics : tuple of str
        What could not be seen or was ambiguous, one sentence each.
    perceived : bool
        False when the frame showed nothing usable (no depth, no board plane).
    plane : ndarray, shape (4,) or None
        The board, unit normal towards the camera.
    rings, pegs : tuple
        Detections; ``pegs`` are the cached ones.
    clusters : tuple of Cluster
        Every cluster segmented in this frame (pegs only in the frame that located them).
    tracking : TrackingResult or None
        None when nothing is carried.
    overridden : tuple of RingDetection
        Rings seen off the pose they settled at on their peg, reported at that pose instead.
    timings_ms : dict
        Wall-clock milliseconds per stage (``STAGES``) and ``"total"``.
    cpu_ms : dict
        The same in CPU time of the calling thread (what the stages cost when the machine is
        shared).
    """

    observation: dict
    diagnostics: tuple[str, ...]
    perceived: bool
    plane: np.ndarray | None
    rings: tuple[RingDetection, ...]
    pegs: tuple[PegDetection, ...]
    clusters: tuple[Cluster, ...]
    tracking: TrackingResult | None
    overridden: tuple[RingDetection, ...]
    timings_ms: dict[str, float]
    cpu_ms: dict[str, float]


@dataclasses.dataclass(frozen=True)
class _Points:
    """Points with the image pixel and colorID each came from."""

    points: np.ndarray  # (n, 3) base frame
    pixels: np.ndarray  # (n, 2) (row, column)
    labels: np.ndarray  # (n,) colorIDs

    def subset(self, index: np.ndarray) -> _Points:
        return _Points(self.points[index], self.pixels[index], self.labels[index])


def _round(vector: np.ndarray) -> list[float]:
    return [round(float(v), 4) for v in vector]


def _check_robot(robot: Mapping, needs_ee: bool) -> tuple[dict, np.ndarray | None]:
    if not isinstance(robot, Mapping):
        raise ValueError(f"robot must be a mapping, got {type(robot).__name__}")
    ee_at_start = robot.get("ee_at_start")
    if not isinstance(ee_at_start, (bool, np.bool_)):
        raise ValueError(f"robot['ee_at_start'] must be a bool, got {ee_at_start!r}")
    gripper = robot.get("gripper")
    if gripper not in ("open", "closed"):
        raise ValueError(f"robot['gripper'] must be 'open' or 'closed', got {gripper!r}")
    ee_position = robot.get("ee_position")
    if ee_position is not None:
        ee_position = np.asarray(ee_position, dtype=float)
        if ee_position.shape != (3,) or not np.all(np.isfinite(ee_position)):
            raise ValueError(
                f"robot['ee_position'] must be a finite (3,) vector, got {ee_position}"
            )
    elif needs_ee:
        raise ValueError("robot['ee_position'] is needed to track a carried ring")
    return {"ee_at_start": bool(ee_at_start), "gripper": gripper}, ee_position


class Perceiver:
    """Turns RGB-D frames into Observations; locates the pegs and the board once.

    Parameters
    ----------
    config : PerceptionConfig, optional

    Use ``perceive(frame, robot, carried=...)`` once per frame and ``reset()`` for a new scene.
    """

    def __init__(self, config: PerceptionConfig | None = None) -> None:
        self.config = config or PerceptionConfig()
        self.reset()

    def reset(self) -> None:
        """Forget what was cached for one scene: pegs, board, rings last seen, settled and
        fitted, and the camera's rays."""
        self._pegs: dict[str, PegDetection] = {}
        self._last_seen: dict[str, RingDetection] = {}
        self._settled: dict[str, RingDetection] = {}
        self._board: np.ndarray | None = None
        self._ring_fits: dict[str, tuple[np.ndarray, RingPose, np.ndarray]] = {}
        self._camera_rays: tuple[tuple, np.ndarray] | None = None

    @property
    def pegs(self) -> tuple[PegDetection, ...]:
        """The cached pegs, in the color table's order (start pegs by their number)."""
        order = {color: i for i, color in enumerate(self.config.colors.names)}
        return tuple(
            sorted(
                self._pegs.values(),
                key=lambda p: (order[p.color], int(p.id[len(p.color) :] or 0)),
            )
        )

    def _start_peg_ids(self) -> set[str]:
        return {p.id for p in self._pegs.values() if p.color in self.config.start_peg_colors}

    def _pegs_missing(self) -> bool:
        """Whether a ring color has no peg cached yet, or no start peg was located yet."""
        located = {peg.color for peg in self._pegs.values()}
        return any(c not in located for c in self.config.colors.names)

    def perceive(self, frame: object, robot: Mapping, carried: str | None = None) -> Perception:
        """Perceive one frame.

        Parameters
        ----------
        frame : object with ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) metres (NaN: nothing
            seen), ``K`` (3, 3), ``T_base_camera`` (4, 4)
        robot : mapping
            ``{"ee_at_start": bool, "gripper": "open" | "closed", "ee_position": (3,)}``;
            ``ee_position`` is optional unless ``carried`` is given.
        carried : str, optional
            Color of the ring the robot is carrying (the worker knows it from the action it
            runs); then ``tracking`` is checked, else it is None.

        Returns
        -------
        Perception
        """
        watch = _Stopwatch()
        config = self.config
        rgb = np.asarray(frame.rgb)
        depth = np.asarray(frame.depth, dtype=float)
        K = check_intrinsics(frame.K, "frame.K")
        T = check_pose(frame.T_base_camera, "frame.T_base_camera")
        if depth.ndim != 2 or rgb.shape != (*depth.shape, 3):
            raise ValueError(
                f"frame.rgb (H, W, 3) and frame.depth (H, W) must agree, got "
                f"{rgb.shape} and {depth.shape}"
            )
        if carried is not None and carried not in config.ring_colors:
            raise ValueError(f"carried must be one of {config.ring_colors}, got {carried!r}")
        robot_fact, ee_position = _check_robot(robot, needs_ee=carried is not None)

        diagnostics: list[str] = []
        result = _Result(self, robot_fact, carried, diagnostics, watch)
        if depth.size == 0:
            diagnostics.append("depth: no valid pixel (the depth image is empty)")
            return result.finish(perceived=False)

        stride = config.pixel_stride
        labels = config.colors.labels(np.ascontiguousarray(rgb[::stride, ::stride]))
        watch.lap("color")

        scan = self._scan(depth, K, T, labels, diagnostics)
        watch.lap("cloud")
        if scan is None:
            return result.finish(perceived=False)

        plane = self._plane(scan.points, T, diagnostics)
        watch.lap("plane")
        if plane is None:
            return result.finish(perceived=False)
        result.plane = plane

        objects = self._objects(scan, plane)
        watch.lap("voxels")

        if self._pegs_missing():
            result.clusters += self._locate_pegs(objects, plane, diagnostics)
        watch.lap("pegs")

        free = objects.subset(~self._inside_pegs(objects.points))
        clusters = self._color_clusters(free)
        watch.lap("clusters")

        rings, others = self._rings(clusters, plane, ee_position, diagnostics)
        rings = self._with_hidden(rings, (depth, K, T), carried, ee_position, diagnostics)
        result.rings, result.overridden = self._with_settled(rings, carried, plane, diagnostics)
        result.clusters += others + tuple(r.cluster for r in rings if not r.hidden)
        watch.lap("rings")

        if carried is not None:
            result.tracking = self._track(scan, carried, ee_position, K, T, plane)
            in_hand = any(r.color == carried and r.hidden for r in rings)
            if result.tracking.centroid is None and in_hand:
                result.tracking = dataclasses.replace(result.tracking, tracked=True, hidden=True)
                diagnostics.append(
                    f"tracking: the carried {carried} ring is hidden in the hand "
                    "(something is in front of it)"
                )
            elif result.tracking.centroid is None:
                diagnostics.append(
                    f"tracking: the carried {carried} ring is not seen near the hand"
                )
        watch.lap("tracking")
        return result.finish(perceived=True)

    # -- stages ------------------------------------------------------------------------

    def _scan(
        self,
        depth: np.ndarray,
        K: np.ndarray,
        T: np.ndarray,
        labels: np.ndarray,
        diagnostics: list[str],
    ) -> _Points | None:
        """The strided, cropped cloud with each point's pixel and colorID (``labels`` strided)."""
        config = self.config
        with np.errstate(invalid="ignore"):
            if not np.any(depth > 0):
                diagnostics.append("depth: no valid pixel (the depth image is empty or all NaN)")
                return None
        rays, near, far = self._rays(K, T, depth.shape)
        points, pixels = points_along_rays(depth, rays, T[:3, 3], near, far, config.pixel_stride)
        if len(points) < 3:
            diagnostics.append(
                f"depth: {len(points)} valid points inside the workspace box "
                f"{list(config.workspace_lower)}..{list(config.workspace_upper)}"
            )
            return None
        strided = pixels // config.pixel_stride
        return _Points(points, pixels, labels[strided[:, 0], strided[:, 1]])

    def _rays(
        self, K: np.ndarray, T: np.ndarray, shape: tuple[int, int]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The camera's pixel rays and the depths between which each is inside the depth
        range and the workspace box; computed again only when the camera changes."""
        key = (K.tobytes(), T.tobytes(), shape)
        if self._camera_rays is None or self._camera_rays[0] != key:
            config = self.config
            rays = pixel_rays(K, T, shape, config.pixel_stride)
            near, far = ray_box_depths(
                rays, T[:3, 3], config.workspace_lower, config.workspace_upper
            )
            near = np.maximum(near, config.depth_range[0])
            far = np.minimum(far, config.depth_range[1])
            self._camera_rays = (key, (rays, near, far))
        return self._camera_rays[1]

    def _objects(self, scan: _Points, plane: np.ndarray) -> _Points:
        """What stands on the board, on a voxel grid.

        Points above the board's inlier band, except uncolored ones higher than
        ``peg_min_height``: nothing uncolored but the arm reaches up there.
        """
        config = self.config
        heights = plane_distances(scan.points, plane)
        keep = (heights > config.plane_distance_threshold) & (
            (scan.labels != UNKNOWN) | (heights <= config.peg_min_height)
        )
        candidates = scan.subset(keep)
        voxels, representative = voxel_downsample(candidates.points, config.voxel_size)
        chosen = candidates.subset(representative)
        return _Points(voxels, chosen.pixels, chosen.labels)

    def _plane(self, cloud: np.ndarray, T: np.ndarray, diagnostics: list[str]) -> np.ndarray | None:
        """The board: the plane of the last frame while it still holds enough of the cloud.

        The board and the camera do not move, so RANSAC (most of a frame's time) runs only
        for the first frame and whenever the kept plane no longer holds
        ``min_plane_fraction`` of the cloud within the threshold.
        """
        config = self.config
        needed = config.min_plane_fraction * len(cloud)
        if self._board is not None:
            support = np.abs(plane_distances(cloud, self._board)) <= config.plane_distance_threshold
            if np.count_nonzero(support) >= needed:
                return self._board
        plane, inliers = segment_plane(
            cloud,
            config.plane_distance_threshold,
            num_iterations=config.plane_iterations,
            rng=np.random.default_rng(config.seed),
        )
        if len(inliers) < needed:
            diagnostics.append(
                f"plane: no supporting plane found (the best holds {len(inliers)} of "
                f"{len(cloud)} points, {needed:.0f} needed)"
            )
            return None
        if plane_distances(camera_center(T), plane) < 0:
            plane = -plane  # heights are measured towards the camera
        self._board = plane
        return plane

    def _color_clusters(self, cloud: _Points, only: set[int] | None = None) -> list[Cluster]:
        """Euclidean clusters of ``cloud``, each colorID (and the uncolored) apart; with
        ``only``, of those colorIDs alone (each colorID is clustered by itself)."""
        config = self.config
        clusters = []
        for label in np.unique(cloud.labels):
            if only is not None and int(label) not in only:
                continue
            members = np.flatnonzero(cloud.labels == label)
            ids = cluster_euclidean(
                cloud.points[members], config.cluster_tolerance, config.min_cluster_points
            )
            color = config.colors.name(int(label))
            kind = "unknown" if label == UNKNOWN else "colored"
            for cluster_id in range(ids.max() + 1):
                chosen = members[ids == cluster_id]
                clusters.append(Cluster(kind, color, cloud.points[chosen], cloud.pixels[chosen]))
        return clusters

    def _locate_pegs(
        self, objects: _Points, plane: np.ndarray, diagnostics: list[str]
    ) -> tuple[Cluster, ...]:
        """Pegs not cached yet: colored clusters with a thin column above ``peg_min_height``
        (``start_peg_min_height`` for a start color, whose every such cluster is a peg)."""
        config = self.config
        basis = plane_basis(plane[:3])
        located = {peg.color for peg in self._pegs.values()}
        # a layout without some color leaves its peg missing in every frame: only the
        # colors still missing are clustered (a third of a frame's time otherwise)
        missing = {i for i, name in enumerate(config.colors.names) if name not in located}
        found: dict[str, list[tuple[int, Cluster, np.ndarray]]] = {}
        for cluster in self._color_clusters(objects, only=missing):
            evidence = (
                config.start_peg_min_height
                if cluster.color in config.start_peg_colors
                else config.peg_min_height
            )
            heights = plane_distances(cluster.points, plane)
            upper = cluster.points[heights >= evidence]
            if len(upper) < 5 or heights.min() > evidence:
                continue
            if np.ptp(upper @ basis.T, axis=0).max() > config.peg_max_diameter:
                continue
            found.setdefault(cluster.color, []).append((len(upper), cluster, upper))
        drawn = []
        for color, candidates in found.items():
            if color in config.start_peg_colors:
                drawn += self._keep_start_pegs(color, candidates, plane)
                continue
            candidates.sort(key=lambda c: -c[0])
            _, cluster, upper = candidates[0]
            pose = fit_peg(upper, plane, top_margin=2.0 * config.voxel_size)
            peg_cluster = dataclasses.replace(cluster, kind="peg")
            self._pegs[color] = PegDetection(color, pose, peg_cluster, color)
            drawn.append(peg_cluster)
            if len(candidates) > 1:
                diagnostics.append(
                    f"peg: {len(candidates)} peg-like {color} clusters; kept the tallest "
                    f"evidence at {_round(pose.position)}"
                )
            logger.debug("located the %s peg at %s", color, pose.position)
        return tuple(drawn)

    def _keep_start_pegs(
        self, color: str, candidates: list[tuple[int, Cluster, np.ndarray]], plane: np.ndarray
    ) -> list[Cluster]:
        """Every candidate of a start color is a peg; ids by position (x, then y, in mm)."""
        poses = [
            (fit_peg(upper, plane, top_margin=2.0 * self.config.voxel_size), cluster)
            for _, cluster, upper in candidates
        ]
        poses.sort(key=lambda item: tuple(np.round(item[0].position[:2] * 1000.0)))
        drawn = []
        for k, (pose, cluster) in enumerate(poses, start=1):
            peg_cluster = dataclasses.replace(cluster, kind="peg")
            self._pegs[f"{color}{k}"] = PegDetection(color, pose, peg_cluster, f"{color}{k}")
            drawn.append(peg_cluster)
            logger.debug("located start peg %s%d at %s", color, k, pose.position)
        return drawn

    def _inside_pegs(self, points: np.ndarray) -> np.ndarray:
        """Mask (n,) of the points inside a cached peg's cylinder (radius + clearance)."""
        inside = np.zeros(len(points), dtype=bool)
        config = self.config
        for peg in self._pegs.values():
            radius = peg.pose.radius
            if not np.isfinite(radius) or radius > config.peg_max_diameter / 2:
                radius = config.peg_max_diameter / 2
            offset = points - peg.pose.position
            along = offset @ peg.pose.axis
            across = np.linalg.norm(offset - along[:, None] * peg.pose.axis, axis=1)
            inside |= (across <= radius + config.peg_clearance) & (
                along <= peg.pose.height + config.peg_clearance
            )
        return inside

    def _rings(
        self,
        clusters: list[Cluster],
        plane: np.ndarray,
        ee_position: np.ndarray | None,
        diagnostics: list[str],
    ) -> tuple[tuple[RingDetection, ...], tuple[Cluster, ...]]:
        config = self.config
        others: list[Cluster] = []
        by_color: dict[str, list[Cluster]] = {}
        for cluster in clusters:
            if cluster.color is None:
                others.append(self._uncolored(cluster, plane, ee_position, diagnostics))
            elif len(cluster.points) >= config.min_ring_points:
                by_color.setdefault(cluster.color, []).append(cluster)
        rings = []
        for color in config.ring_colors:
            candidate = self._ring_candidate(color, by_color.get(color, []), others, diagnostics)
            if candidate is None:
                continue
            pose, grasp = self._fit_ring(color, candidate.points)
            around = [p.id for p in self.pegs if ring_around_peg(pose, p.pose)]
            around_peg = around[0] if around else None
            if around_peg not in (None, color) and around_peg not in self._start_peg_ids():
                diagnostics.append(f"ring: the {color} ring is around the {around_peg} peg")
            rings.append(
                RingDetection(color, pose, grasp, around_peg == color, around_peg, candidate)
            )
        for color in config.ring_colors:
            if color not in self._pegs:
                diagnostics.append(f"peg: no {color} peg located")
        return tuple(rings), tuple(others)

    def _fit_ring(self, color: str, points: np.ndarray) -> tuple[RingPose, np.ndarray]:
        """``fit_ring`` and the fit's ``rim_grasp_point`` (3,), or the last frame's when the
        ring's points are the same.

        A ring at rest that nothing passes in front of gives the very same points in every
        frame of the fixed camera; only a ring that moved, or whose view changed, is fitted.
        """
        last = self._ring_fits.get(color)
        if last is not None and np.array_equal(last[0], points):
            return last[1], last[2]
        pose = fit_ring(points)
        grasp = rim_grasp_point(pose.center, pose.axis, pose.radius)
        self._ring_fits[color] = (points, pose, grasp)
        return pose, grasp

    def _with_hidden(
        self,
        seen: tuple[RingDetection, ...],
        view: tuple[np.ndarray, np.ndarray, np.ndarray],
        carried: str | None,
        ee_position: np.ndarray | None,
        diagnostics: list[str],
    ) -> tuple[RingDetection, ...]:
        """The rings seen, and those hidden where they were last seen; remember the seen ones.

        A ring not seen is kept at its last pose only when most of its last cluster's points
        are now behind something nearer to the camera (the arm passing in front): that is
        evidence it is still there. Where the board shows through instead, it is gone. The
        carried ring moves with the hand, so its last pose is kept only while the hand is
        still there (``carried_hidden_reach``).
        """
        by_color = {ring.color: ring for ring in seen}
        self._last_seen.update(by_color)
        rings = []
        for color in self.config.ring_colors:
            if color in by_color:
                rings.append(by_color[color])
                continue
            last = self._last_seen.get(color)
            hidden = (
                last is not None
                and (color != carried or self._held_at(last, ee_position))
                and occluded(last.cluster.points, *view, margin=self.config.occlusion_margin).mean()
                >= 0.5
            )
            if hidden:
                rings.append(dataclasses.replace(last, hidden=True))
                diagnostics.append(
                    f"ring: the {color} ring is hidden (something is in front of it); "
                    f"kept where it was last seen, {_round(last.pose.center)}"
                )
            else:
                diagnostics.append(f"ring: no {color} ring seen")
        return tuple(rings)

    def _held_at(self, last: RingDetection, ee_position: np.ndarray | None) -> bool:
        """Whether the hand at ``ee_position`` may still hold the carried ring seen ``last``."""
        reach = self.config.carried_hidden_reach
        if reach is None or ee_position is None:
            return False
        return float(np.linalg.norm(ee_position - last.pose.center)) <= reach

    def _with_settled(
        self,
        rings: tuple[RingDetection, ...],
        carried: str | None,
        plane: np.ndarray,
        diagnostics: list[str],
    ) -> tuple[tuple[RingDetection, ...], tuple[RingDetection, ...]]:
        """The rings, except that a ring once seen settled on its own peg stays there until
        carried.

        A ring threaded on its peg down to the board cannot leave it unless the robot lifts
        it (a ring moved by someone else lies on the board), but a frame in which the arm
        hides part of it can mis-fit it: off the peg, or below the board. Such a ring is
        reported at the pose it had when first seen settled; the mis-fit detections are
        returned apart.
        """
        if carried is not None:
            self._settled.pop(carried, None)
        by_color = {ring.color: ring for ring in rings}
        kept, overridden = [], []
        for color in self.config.ring_colors:
            seen, settled = by_color.get(color), self._settled.get(color)
            if settled is None:
                if seen is not None and self._settles(seen, plane) and color != carried:
                    self._settled[color] = seen
                if seen is not None:
                    kept.append(seen)
                continue
            if seen is not None and not seen.hidden and self._moved(seen, settled):
                overridden.append(seen)
                diagnostics.append(
                    f"ring: the {color} ring, settled on its peg, is seen at "
                    f"{_round(seen.pose.center)} (on_peg {seen.on_peg}); kept on its peg"
                )
            kept.append(settled)
        return tuple(kept), tuple(overridden)

    def _settles(self, seen: RingDetection, plane: np.ndarray) -> bool:
        height = float(plane_distances(seen.pose.center, plane))
        return seen.on_peg and height < self.config.settled_height

    def _moved(self, seen: RingDetection, settled: RingDetection) -> bool:
        offset = float(np.linalg.norm(seen.pose.center - settled.pose.center))
        return not seen.on_peg or offset > self.config.settled_tolerance

    def _ring_candidate(
        self, color: str, clusters: list[Cluster], others: list[Cluster], diagnostics: list[str]
    ) -> Cluster | None:
        """One ring's cluster from the clusters of ``color``: fragments merged, the rest out."""
        config = self.config
        fitting = []
        for cluster in clusters:
            reach = np.linalg.norm(cluster.points - cluster.points.mean(axis=0), axis=1).max()
            if reach > config.max_ring_radius:
                others.append(dataclasses.replace(cluster, kind="rejected"))
                diagnostics.append(
                    f"ring: a {color} cluster of {len(cluster.points)} points at "
                    f"{_round(cluster.points.mean(axis=0))} is too large for a ring "
                    f"(reaches {reach:.3f} m from its centre)"
                )
            else:
                fitting.append(cluster)
        if not fitting:
            return None
        fitting.sort(key=lambda c: -len(c.points))
        anchor = fitting[0].points.mean(axis=0)
        near = [
            c
            for c in fitting
            if np.linalg.norm(c.points.mean(axis=0) - anchor) <= config.fragment_distance
        ]
        far = [c for c in fitting if not any(c is n for n in near)]
        for cluster in far:
            others.append(dataclasses.replace(cluster, kind="rejected"))
        if far:
            diagnostics.append(
                f"ring: {len(far) + 1} separate {color} clusters; kept the largest at "
                f"{_round(anchor)}, ignored the one(s) at "
                f"{[_round(c.points.mean(axis=0)) for c in far]}"
            )
        return Cluster(
            "ring",
            color,
            np.concatenate([c.points for c in near]),
            np.concatenate([c.pixels for c in near]),
        )

    def _uncolored(
        self,
        cluster: Cluster,
        plane: np.ndarray,
        ee_position: np.ndarray | None,
        diagnostics: list[str],
    ) -> Cluster:
        """An uncolored cluster is the arm when above the board or at the hand, else reported."""
        config = self.config
        center = cluster.points.mean(axis=0)
        above_board = plane_distances(cluster.points, plane).min() > config.peg_min_height
        at_hand = (
            ee_position is not None
            and np.linalg.norm(center - ee_position) < config.robot_clearance
        )
        if above_board or at_hand:
            return dataclasses.replace(cluster, kind="robot")
        diagnostics.append(
            f"cluster: {len(cluster.points)} points of unknown color at {_round(center)}"
        )
        return cluster

    def _track(
        self,
        scan: _Points,
        color: str,
        ee_position: np.ndarray,
        K: np.ndarray,
        T: np.ndarray,
        plane: np.ndarray,
    ) -> TrackingResult:
        config = self.config
        blob = np.flatnonzero(scan.labels == config.colors.names.index(color))
        gap = np.linalg.norm(scan.points[blob] - ee_position, axis=1)
        blob = blob[gap <= config.tracking_gate]
        blob = blob[~self._inside_pegs(scan.points[blob])]
        lying = config.tracking_lying_height
        if lying is not None and len(blob):
            top = plane_distances(scan.points[blob], plane).max()
            if top <= lying < plane_distances(ee_position, plane) - top:
                blob = blob[:0]  # on the board below the hand: not seen near the hand
        return track_blob(
            color,
            scan.pixels[blob],
            ee_position,
            K,
            T,
            radius_px=config.tracking_radius_px * K[0, 0] / config.tracking_focal_px,
            min_pixels=config.tracking_min_pixels,
        )


class _Stopwatch:
    """Wall-clock and CPU (this thread's) milliseconds per stage, lap by lap."""

    def __init__(self) -> None:
        self.wall_ms: dict[str, float] = {}
        self.cpu_ms: dict[str, float] = {}
        self._start = self._last = (time.perf_counter(), time.thread_time())

    def lap(self, stage: str) -> None:
        now = (time.perf_counter(), time.thread_time())
        self.wall_ms[stage] = (now[0] - self._last[0]) * 1000.0
        self.cpu_ms[stage] = (now[1] - self._last[1]) * 1000.0
        self._last = now

    def stop(self) -> None:
        for stage in STAGES:
            self.wall_ms.setdefault(stage, 0.0)
            self.cpu_ms.setdefault(stage, 0.0)
        now = (time.perf_counter(), time.thread_time())
        self.wall_ms["total"] = (now[0] - self._start[0]) * 1000.0
        self.cpu_ms["total"] = (now[1] - self._start[1]) * 1000.0


@dataclasses.dataclass
class _Result:
    """Accumulates one frame's outcome; ``finish`` builds the ``Perception``."""

    perceiver: Perceiver
    robot: dict
    carried: str | None
    diagnostics: list[str]
    watch: _Stopwatch
    plane: np.ndarray | None = None
    rings: tuple[RingDetection, ...] = ()
    clusters: tuple[Cluster, ...] = ()
    tracking: TrackingResult | None = None
    overridden: tuple[RingDetection, ...] = ()

    def finish(self, perceived: bool) -> Perception:
        pegs = self.perceiver.pegs
        if self.carried is None:
            tracking = None
        else:
            tracking = bool(self.tracking is not None and self.tracking.tracked)
        observation = {
            "robot": dict(self.robot),
            "rings": [
                {
                    "color": r.color,
                    "position": _round(r.pose.center),
                    "grasp_point": _round(r.grasp_point),
                    "on_peg": r.on_peg,
                }
                for r in self.rings
            ],
            "pegs": [
                {
                    "color": p.color,
                    "position": _round(p.pose.position),
                    "height": round(p.pose.height, 4),
                }
                for p in pegs
            ],
            "tracking": tracking,
            "last_action": None,
        }
        self.watch.stop()
        for message in self.diagnostics:
            logger.info("perception: %s", message)
        return Perception(
            observation=observation,
            diagnostics=tuple(self.diagnostics),
            perceived=perceived,
            plane=self.plane,
            rings=self.rings,
            pegs=pegs,
            clusters=self.clusters,
            tracking=self.tracking,
            overridden=self.overridden,
            timings_ms=self.watch.wall_ms,
            cpu_ms=self.watch.cpu_ms,
        )
