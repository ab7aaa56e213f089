"""``result.json`` and a self-contained ``report.html`` for one episode.

The report holds the numbers (success from final ground truth, per-ring
outcome, recoveries, simulated and wall time, decision latency), the decision
timeline, 3D plots of the executed ``move_and_grasp`` and ``carry_and_leave``
grasp-frame paths with their goal points, the pegs and their inflated
obstacles (the paper's Fig. 5, lower row), and a camera snapshot with what
perception found at each change of decision. ``--video`` adds an animated GIF
of the camera. A ring_transfer episode's report also has the hand-overs, the
arm of every decision, and one 3D plot per arm with all of its paths.
"""

from __future__ import annotations

import base64
import html
import io
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from knowledge.tasks import get_task

logger = logging.getLogger(__name__)

MAX_SNAPSHOTS = 24
"""Snapshots shown in the report (the first ones; the rest are counted)."""

PEG_RING_GESTURES = ("move_and_grasp", "carry_and_leave")
ARMS = ("left", "right")
_COLOR = {
    "red": "tab:red",
    "green": "tab:green",
    "blue": "tab:blue",
    "yellow": "gold",
    "grey": "0.35",
}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig: Any) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)  # laid out at creation: one draw, not two
    _pyplot().close(fig)
    return base64.b64encode(buffer.getvalue()).decode()


def timeline_figure(summary: dict) -> str:
    """The decisions over simulated time, one row per action, colored by ring (PNG base64)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 2.8), layout="constrained")
    timeline = summary["timeline"]
    end = summary["sim_time"]
    task = summary.get("task", "peg_and_ring")  # peg-and-ring's result.json names no task
    rows = list(get_task(task).vocabulary.decision_actions())
    starts = [item["time"] for item in timeline]
    ends = [*starts[1:], end]
    # one bar per decision, all in one call (a call per bar: 0.47 s of seed 7's report, profiled)
    ax.barh(
        [rows.index(item["decision"]["action"]) for item in timeline],
        np.subtract(ends, starts),
        left=starts,
        height=0.6,
        # a rejected frame names no ring
        color=[_COLOR.get(item["decision"].get("ring") or "", "0.4") for item in timeline],
    )
    for item in timeline:
        decision = item["decision"]
        row = rows.index(decision["action"])
        if decision.get("arm") and item["event"] == "start":
            arms = decision["arm"][0].upper() + (
                f">{decision['to_arm'][0].upper()}" if decision.get("to_arm") else ""
            )
            ax.text(item["time"], row + 0.45, arms, fontsize=6)
    fault = summary.get("fault") or {}
    if "time" in fault:
        ax.axvline(fault["time"], color="k", ls="--", lw=1)
        ax.text(fault["time"], len(rows) - 0.4, f" {fault['kind']} injected", fontsize=8)
    ax.set_yticks(range(len(rows)), rows)
    ax.set_xlabel("simulated time [s]")
    ax.set_xlim(0, max(end, 1e-3))
    ax.invert_yaxis()
    ax.grid(axis="x", alpha=0.3)
    return _png(fig)


def _draw_peg(ax: Any, peg: dict, obstacle: dict | None) -> None:
    x, y, z = peg["position"]
    height = peg.get("height") or 0.10
    ax.plot([x, x], [y, y], [z, z + height], color=_COLOR.get(peg["color"], "k"), lw=4)
    if obstacle is not None:
        (cx, cy, cz), (a, b, c) = obstacle["center"], obstacle["axes"]
        theta = np.linspace(0, 2 * np.pi, 40)
        for level in np.linspace(0.0, c * 0.95, 4):
            # The peg superquadric's section (n = 1 laterally) is an ellipse shrinking with z^8.
            scale = max(0.0, 1.0 - (level / c) ** 8) ** 0.5
            ax.plot(
                cx + a * scale * np.cos(theta),
                cy + b * scale * np.sin(theta),
                np.full_like(theta, cz + level),
                color="0.6",
                lw=0.5,
            )


def trajectories_figure(
    trajectories: list[dict], gesture: str | None = None, arm: str | None = None
) -> str | None:
    """Executed paths of one gesture (or every path of one arm) with goals, pegs and
    obstacles in 3D (PNG base64)."""
    paths = [
        t
        for t in trajectories
        if t["executed"]
        and (gesture is None or t["gesture"] == gesture)
        and (arm is None or t.get("arm") == arm)
    ]
    if not paths:
        return None
    plt = _pyplot()
    fig = plt.figure(figsize=(6, 5), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    first = paths[0]
    obstacles_by_xy = {tuple(np.round(o["center"][:2], 4)): o for o in first["obstacles"]}
    for peg in first["pegs"]:
        _draw_peg(ax, peg, obstacles_by_xy.get(tuple(np.round(peg["position"][:2], 4))))
    for path in paths:
        points = np.asarray(path["executed"])
        color = _COLOR.get(path["ring"] or "", "k")
        label = f"{path['ring']} at {path['start_time']:.1f} s"
        if gesture is None:
            label = f"{path['gesture']} {label}"
        finished = path["outcome"] == "done"
        if not finished:
            label += f" ({path['outcome']})"
        ax.plot(*points.T, "-" if finished else ":", color=color, lw=1.5, label=label)
        goals = np.asarray(path["goals"]).reshape(-1, 3)  # none: a line-only motion
        if len(goals):
            ax.scatter(*goals.T, color=color, marker="x", s=40)
        if len(goals) > 1:
            ax.scatter(*goals[0], color=color, marker="o", facecolors="none", s=50)
    every = np.concatenate([np.asarray(p["executed"]) for p in paths])
    every = np.vstack([every, [p["position"] for p in first["pegs"]]])
    span = np.maximum(every.max(axis=0) - every.min(axis=0), 0.05)
    ax.set_box_aspect(span)  # metres look like metres
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    what = gesture if arm is None else f"{arm} arm"
    ax.set_title(f"{what}: executed grasp-frame paths, goals (x), pegs")
    ax.legend(fontsize=7, loc="upper left")
    ax.view_init(elev=25, azim=-120)
    return _png(fig)


def snapshot_figure(snapshot: dict) -> str:
    """An annotated camera frame (perception's segmentation, colorIDs, grasp points) as HTML:
    the image perception's drawing made during the episode, PNG-encoded as it is (no figure
    is drawn around it), and its decision as the caption."""
    import cv2

    ok, png = cv2.imencode(".png", cv2.cvtColor(snapshot["image"], cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("the snapshot image could not be encoded as PNG")
    decision = snapshot["decision"]
    arms = decision.get("arm") or ""
    if decision.get("to_arm"):
        arms += f" -> {decision['to_arm']}"
    parameters = ", ".join(p for p in (arms, decision.get("ring") or "") if p)
    caption = (
        f"t = {snapshot['time']:.1f} s: {decision['action']}({parameters})"
        f"  [{decision['rule'] or ''}]"
    )
    return (
        f'<figure><img src="data:image/png;base64,{base64.b64encode(png.tobytes()).decode()}">'
        f"<figcaption>{html.escape(caption)}</figcaption></figure>"
    )


def write_video(frames: list[np.ndarray], path: Path, fps: int = 10) -> Path:
    """An animated GIF of camera frames (every control period) with Pillow."""
    from PIL import Image

    if not frames:
        raise ValueError("frames must not be empty")
    images = [Image.fromarray(frame) for frame in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=1000 // fps, loop=0)
    return path


def _numbers_table(summary: dict) -> str:
    latencies = summary["latency_ms"]
    reasoner = summary["reasoner_ms"]
    rows = [
        ("success (final ground truth)", summary["success"]),
        ("outcome of the loop", summary["outcome"]),
        ("rings on their peg", f"{summary['rings_on_peg']} / {len(summary['rings'])}"),
        ("fault", json.dumps(summary["fault"])),
        ("recoveries (re-grasp after a drop)", summary["recoveries"]),
        ("DMP goal changes online", summary["retargets"]),
        ("decisions", summary["decisions"]),
        ("observations the service rejected", summary["rejected_observations"]),
        ("simulated time [s]", f"{summary['sim_time']:.2f}"),
        ("wall time [s]", f"{summary['wall_time']:.2f}"),
        ("simulated / wall", f"{summary['real_time_factor']:.2f}"),
        (
            "decision round trip p50 / max [ms]",
            f"{np.median(latencies):.1f} / {max(latencies):.1f}",
        ),
        ("reasoner p50 [ms]", f"{np.median(reasoner):.2f}"),
        ("service retries", summary["service_retries"]),
    ]
    if summary.get("failure"):
        rows.insert(2, ("why it failed", summary["failure"]))
    if "handovers" in summary:
        rows[3:3] = [
            ("hand-overs started / done", f"{summary['handovers']} / {summary['handovers_done']}"),
            ("arm-arm contacts in the physics (control periods)", summary["arm_contacts"]),
            (
                "collision checks failed on commanded paths",
                json.dumps(summary["predicted_contacts"]),
            ),
        ]
    body = "".join(
        f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>" for k, v in rows
    )
    rings = "".join(
        f"<tr><td>{r['color']}</td><td>{r['on_its_peg']}</td><td>{r['around_peg']}</td>"
        f"<td>{r['distance_to_peg_axis'] * 1000:.1f}</td><td>{r['position']}</td></tr>"
        for r in summary["rings"]
    )
    return (
        f"<table>{body}</table><h3>Rings (final ground truth)</h3><table><tr><th>ring</th>"
        f"<th>on its peg</th><th>around peg</th><th>to peg axis [mm]</th><th>position [m]</th></tr>"
        f"{rings}</table>"
    )


def _changes_table(summary: dict) -> str:
    rows = []
    for item in summary["timeline"]:
        if item["event"] not in ("start", "retarget"):
            continue
        d = item["decision"]
        target = "" if d["target"] is None else ", ".join(f"{v:.3f}" for v in d["target"])
        because = "; ".join(d["because"])
        arms = d.get("arm") or ""
        if d.get("to_arm"):
            arms += f" &rarr; {d['to_arm']}"
        rows.append(
            f"<tr><td>{item['time']:.2f}</td><td>{item['event']}</td><td>{d['action']}</td>"
            f"<td>{arms}</td><td>{d['ring'] or ''}</td><td>{d.get('peg') or ''}</td>"
            f"<td>{d['rule'] or ''}</td><td>{target}</td><td>{html.escape(because)}</td></tr>"
        )
    return (
        "<table><tr><th>t [s]</th><th>event</th><th>action</th><th>arm</th><th>ring</th>"
        "<th>peg</th><th>rule</th><th>target [m]</th><th>because</th></tr>"
        + "".join(rows)
        + "</table>"
    )


def write_report(result: Any, out: Path, video: bool = False) -> dict:
    """Write ``result.json``, ``report.html`` (and ``camera.gif``) for an EpisodeResult.

    Returns
    -------
    dict
        ``{"result": path, "report": path, "video": path or None}``.
    """
    out.mkdir(parents=True, exist_ok=True)
    summary = result.summary()
    record = {**summary, "trajectories": result.trajectories}
    result_path = out / "result.json"
    result_path.write_text(json.dumps(record, indent=1))
    images = []
    if "handovers" in summary:  # ring_transfer: every path of each arm
        figures = [(name, trajectories_figure(result.trajectories, arm=name)) for name in ARMS]
    else:
        figures = [(g, trajectories_figure(result.trajectories, g)) for g in PEG_RING_GESTURES]
    for name, png in figures:
        if png:
            images.append(f'<img src="data:image/png;base64,{png}" alt="{name}">')
    snapshots = [snapshot_figure(s) for s in result.snapshots[:MAX_SNAPSHOTS]]
    more = len(result.snapshots) - len(snapshots)
    video_path = None
    if video and result.frames:
        video_path = write_video(result.frames, out / "camera.gif")
    config = summary["config"]
    title = (
        f"surgkb {config.get('task', 'peg_and_ring')} episode: backend {config['backend']}, "
        f"seed {config['seed']}, "
        f"fault {config['inject']} — {'SUCCESS' if summary['success'] else 'FAILURE'}"
    )
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;margin:2em;max-width:1200px}}
table{{border-collapse:collapse;margin:0.5em 0}}td,th{{border:1px solid #ccc;padding:2px 6px;
font-size:0.85em;text-align:left}}img{{max-width:100%}}.snap figure{{display:inline-block;width:49%;margin:0}}
.snap img{{width:100%;image-rendering:pixelated}}</style></head>
<body><h1>{html.escape(title)}</h1>
<h2>Numbers</h2>{_numbers_table(summary)}
<h2>Decision timeline</h2>
<img src="data:image/png;base64,{timeline_figure(summary)}" alt="timeline">
{_changes_table(summary)}
<h2>Executed trajectories (grasp frame)</h2>{"".join(images)}
<h2>Camera at each change of decision</h2>
<p>Perception's view of the frame the decision was taken on: segmented clusters tinted in
their colorID, ring centres and rim grasp points, and (right) the clusters from above.</p>
<div class="snap">{"".join(snapshots)}</div>
{f"<p>{more} more changes not shown.</p>" if more > 0 else ""}
{'<h2>Camera video</h2><img src="camera.gif">' if video_path else ""}
</body></html>
"""
    report_path = out / "report.html"
    report_path.write_text(page)
    return {"result": result_path, "report": report_path, "video": video_path}
