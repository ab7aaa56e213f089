"""``surgkb bench perception``: per-frame time of each pipeline stage, and Open3D alongside.

Frames come from the simulated scene (``sim.scene``, imported inside ``run``: the benchmark
needs a camera; the pipeline itself never imports sim or pybullet). Rendering is timed
apart from perception. When Open3D imports, its ``segment_plane`` and ``cluster_dbscan``
run on the same downsampled clouds in the same process, for time and agreement.
"""

from __future__ import annotations

import logging
import os
import time

import numpy as np

from perception.pipeline import STAGES, Perceiver
from perception.pointcloud import crop_box, depth_to_points, voxel_downsample
from perception.segmentation import cluster_euclidean, plane_distances, segment_plane

logger = logging.getLogger(__name__)


def _row(what: str, wall_ms: list[float], cpu_ms: list[float], note: str = "") -> dict:
    wall = np.asarray(wall_ms, dtype=float)
    return {
        "what": what,
        "wall_median_ms": float(np.median(wall)),
        "wall_p90_ms": float(np.percentile(wall, 90)),
        "cpu_median_ms": float(np.median(cpu_ms)),
        "frames": len(wall),
        "note": note,
    }


def _timed(function, *args, **kwargs) -> tuple[object, float, float]:
    """Call ``function``; returns its result, wall-clock ms and CPU ms of the whole process."""
    wall, cpu = time.perf_counter(), time.process_time()
    result = function(*args, **kwargs)
    return result, (time.perf_counter() - wall) * 1000.0, (time.process_time() - cpu) * 1000.0


def _cloud(frame, config) -> np.ndarray:
    """The pipeline's cloud of a frame as RANSAC sees it: strided and cropped."""
    points, _ = depth_to_points(
        frame.depth, frame.K, frame.T_base_camera, config.pixel_stride, config.depth_range
    )
    return points[crop_box(points, config.workspace_lower, config.workspace_upper)]


def _same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two labelings (-1 = noise in both) split the points identically."""
    if not np.array_equal(a < 0, b < 0):
        return False
    pairs = set(zip(a[a >= 0].tolist(), b[b >= 0].tolist(), strict=True))
    return len(pairs) == len(set(a[a >= 0].tolist())) == len(set(b[b >= 0].tolist()))


def _open3d_rows(clouds: list[np.ndarray], config) -> tuple[list[dict], list[str]]:
    try:
        import open3d
    except (ImportError, OSError) as exc:  # Open3D's wheel needs Debian's libusb-1.0-0
        return [], [
            f"Open3D not compared: `import open3d` failed here ({exc}). It needs "
            "`pip install open3d==0.20.0` and Debian's `libusb-1.0-0`."
        ]
    threshold, tolerance = config.plane_distance_threshold, config.cluster_tolerance
    times: dict[str, tuple[list[float], list[float]]] = {
        key: ([], []) for key in ("ours plane", "o3d plane", "ours clusters", "o3d clusters")
    }

    def timed(key, function, *args):
        result, wall, cpu = _timed(function, *args)
        times[key][0].append(wall)
        times[key][1].append(cpu)
        return result

    angles, overlaps, same, cluster_counts = [], [], [], []
    for cloud in clouds:
        plane, inliers = timed(
            "ours plane",
            segment_plane,
            cloud,
            threshold,
            3,
            config.plane_iterations,
            np.random.default_rng(0),
        )
        o3d_cloud = open3d.geometry.PointCloud(open3d.utility.Vector3dVector(cloud))
        o3d_model, o3d_inliers = timed(
            "o3d plane", o3d_cloud.segment_plane, threshold, 3, config.plane_iterations
        )
        o3d_model = np.asarray(o3d_model) / np.linalg.norm(np.asarray(o3d_model)[:3])
        angles.append(np.degrees(np.arccos(min(1.0, abs(float(o3d_model[:3] @ plane[:3]))))))
        ours, theirs = set(inliers.tolist()), set(o3d_inliers)
        overlaps.append(len(ours & theirs) / len(ours | theirs))

        # what clustering sees: the points off the plane on the voxel grid (all colors at once)
        above = cloud[np.abs(plane_distances(cloud, plane)) > threshold]
        above = voxel_downsample(above, config.voxel_size)[0]
        labels = timed(
            "ours clusters", cluster_euclidean, above, tolerance, config.min_cluster_points
        )
        o3d_above = open3d.geometry.PointCloud(open3d.utility.Vector3dVector(above))
        o3d_labels = np.asarray(timed("o3d clusters", o3d_above.cluster_dbscan, tolerance, 1))
        # DBSCAN with min_points=1 is Euclidean clustering; drop the small clusters as ours does
        sizes = np.bincount(o3d_labels)
        o3d_labels = np.where(sizes[o3d_labels] >= config.min_cluster_points, o3d_labels, -1)
        same.append(_same_partition(labels, o3d_labels))
        cluster_counts.append((int(labels.max()) + 1, len(set(o3d_labels.tolist()) - {-1})))
    rows = [
        _row(
            "plane: perception.segment_plane",
            *times["ours plane"],
            f"{config.plane_distance_threshold * 1000:.0f} mm, up to "
            f"{config.plane_iterations} hypotheses (adaptive stop)",
        ),
        _row(
            "plane: Open3D segment_plane",
            *times["o3d plane"],
            f"normal within {max(angles):.3f} deg of ours; inlier sets overlap "
            f"{min(overlaps):.4f} (IoU, worst frame)",
        ),
        _row(
            "clusters: perception.cluster_euclidean",
            *times["ours clusters"],
            f"{tolerance * 1000:.0f} mm; clusters per frame {sorted({c[0] for c in cluster_counts})}",
        ),
        _row(
            "clusters: Open3D cluster_dbscan(min_points=1)",
            *times["o3d clusters"],
            f"same partition as ours on {sum(same)}/{len(same)} clouds; clusters per frame "
            f"{sorted({c[1] for c in cluster_counts})}",
        ),
    ]
    return rows, [
        f"Open3D {open3d.__version__} imported here (with Debian's libusb-1.0-0 installed) and "
        "ran in this process on the same clouds as ours, one per scene: the strided, cropped "
        "cloud for the plane; the points off that plane on the voxel grid, all colors at once, "
        "for the clusters (DBSCAN with min_points=1 is Euclidean clustering). cpu counts all "
        "threads, so a library that used both cores would show cpu > wall."
    ]


def run(quick: bool) -> dict:
    """Perceive rendered frames of seeded scenes; time each stage, rendering apart."""
    from sim.scene import START_EE_POSITION, PegRingScene

    load_before = os.getloadavg()[0]
    seeds = range(2) if quick else range(5)
    frames_per_seed = 4 if quick else 20
    config = Perceiver().config
    stages = (*STAGES, "total")
    wall = {stage: [] for stage in stages}
    cpu = {stage: [] for stage in stages}
    render_wall, render_cpu, first_wall, first_cpu = [], [], [], []
    clouds, sizes, seen = [], [], []
    robot = {"ee_at_start": True, "gripper": "open", "ee_position": START_EE_POSITION}
    for seed in seeds:
        with PegRingScene(seed) as scene:
            perceiver = Perceiver(config)
            for index in range(frames_per_seed + 1):
                frame, wall_ms, cpu_ms = _timed(scene.render)
                render_wall.append(wall_ms)
                render_cpu.append(cpu_ms)
                # tracking runs as if the red ring were carried (it is not: same cost)
                perception = perceiver.perceive(frame, robot, carried="red")
                if index == 0:  # this frame also located the pegs
                    first_wall.append(perception.timings_ms["total"])
                    first_cpu.append(perception.cpu_ms["total"])
                    clouds.append(_cloud(frame, config))
                    sizes.append(len(clouds[-1]))
                    seen.append(len(perception.rings) + len(perception.pegs))
                    continue
                for stage in stages:
                    wall[stage].append(perception.timings_ms[stage])
                    cpu[stage].append(perception.cpu_ms[stage])
    height, width = frame.depth.shape
    rows = [_row(f"stage: {s}", wall[s], cpu[s]) for s in STAGES if s != "pegs"]
    rows.append(
        _row(
            "pipeline per frame (pegs cached)",
            wall["total"],
            cpu["total"],
            f"{width}x{height}, target < 50 ms",
        )
    )
    rows.append(_row("first frame (also locates the pegs)", first_wall, first_cpu))
    rows.append(_row("render (sim, TinyRenderer; not perception)", render_wall, render_cpu))
    load_after = os.getloadavg()[0]
    open3d_rows, open3d_notes = _open3d_rows(clouds, config)
    notes = [
        f"Frames: {len(seeds)} seeds x {frames_per_seed} frames of the scene at its start pose, "
        f"{width}x{height}; a pixel stride of {config.pixel_stride} and the workspace crop leave "
        f"{min(sizes)}..{max(sizes)} points for RANSAC; the points above the board go on a "
        f"{config.voxel_size * 1000:.0f} mm voxel grid; {min(seen)}..{max(seen)} of 6 objects "
        "found per scene.",
        "Stages: color = HSV colorIDs (at the stride); cloud = back-projection and crop; "
        "plane = RANSAC; voxels = points above the board to the voxel grid; clusters = peg "
        "removal and Euclidean clustering per colorID; rings = torus fits, grasp points, "
        "on_peg; tracking = the red ring's blob against the projected hand (checked as if it "
        "were carried: the same work). Pegs are located in the first frame only. "
        "wall = elapsed time; cpu = CPU time of this process: on a shared machine wall "
        "exceeds cpu by the time other processes held the cores (1-minute load average "
        f"{load_before:.1f} before and {load_after:.1f} after the frames, on "
        f"{os.cpu_count()} cores).",
        *open3d_notes,
    ]
    return {
        "title": "Perception: per-frame time by stage (ms)",
        "rows": rows + open3d_rows,
        "notes": notes,
    }
