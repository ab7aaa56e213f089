"""``surgkb bench episode``: wall time per episode, simulated-to-wall ratio, and where it goes.

Runs whole seeded episodes through a private ``surgkb serve`` (both backends) as
``surgkb run`` does (trajectories and snapshots kept, the report written), and reports,
per backend and fault, the wall time of an episode, how many simulated seconds pass per
wall second, and the seconds of each stage (:mod:`sim.timing`): the camera, physics,
perception, IK, the decision round trips over HTTP and the report. The success-rate
evaluation is ``surgkb eval``.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from sim.episode import EpisodeConfig, run_episode
from sim.report import write_report
from surgkb.launcher import ServiceProcess

STAGES = ("render", "physics", "perception", "ik", "http")


def run(quick: bool) -> dict:
    """Episodes per backend (``quick``: one asp and one owl, no fault)."""
    cases = [("asp", "none"), ("owl", "none")]
    if not quick:
        cases += [("asp", "drop"), ("owl", "drop"), ("asp", "move")]
    seeds = [0] if quick else [0, 1]
    rows = []
    with ServiceProcess(backends=("asp", "owl")) as service, tempfile.TemporaryDirectory() as tmp:
        for backend, inject in cases:
            results, report_s = [], 0.0
            for seed in seeds:
                result = run_episode(
                    EpisodeConfig(backend=backend, seed=seed, inject=inject), service.url
                )
                started = time.perf_counter()
                write_report(result, Path(tmp) / f"{backend}-{inject}-{seed}")
                report_s += time.perf_counter() - started
                results.append(result)
            wall = sum(r.wall_time for r in results)
            sim = sum(r.sim_time for r in results)
            stages = {
                s: sum(r.stages.get(s, {}).get("seconds", 0.0) for r in results) for s in STAGES
            }
            latencies = sorted(rec.latency_ms for r in results for rec in r.log.records)
            n = len(results)
            rows.append(
                {
                    "backend": backend,
                    "fault": inject,
                    "episodes": n,
                    "success": sum(r.success for r in results),
                    "sim_s": sim / n,
                    "wall_s": wall / n,
                    "sim_per_wall": sim / wall,
                    **{f"{s}_s": stages[s] / n for s in STAGES},
                    "other_s": (wall - sum(stages.values())) / n,
                    "report_s": report_s / n,
                    "decision_p50_ms": latencies[len(latencies) // 2],
                    "decisions": statistics.fmean(len(r.log.records) for r in results),
                }
            )
    return {
        "title": "Episodes: wall time, simulated-to-wall ratio and where the time goes",
        "rows": rows,
        "notes": [
            "Per episode (mean over seeds "
            f"{', '.join(map(str, seeds))}), control period 0.1 s simulated. sim_per_wall < 1 "
            "means slower than real time; the simulation pauses while the worker waits for the "
            "service, so the trajectory does not depend on it.",
            "Stages, in wall seconds per episode: render = the 320x240 RGB-D camera "
            "(TinyRenderer), physics = stepSimulation at 240 Hz, perception = the pipeline on "
            "every frame, ik = the executor's joint targets (pinocchio, one per physics step), "
            "http = decision round trips to the service, other = the rest of the loop (DMP "
            "steps, bookkeeping); wall_s is their sum. report_s = writing result.json and "
            "report.html afterwards.",
        ],
    }
