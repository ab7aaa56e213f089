"""``surgkb run``, ``surgkb eval`` and ``surgkb demo``: episodes in the simulated scene.

``run`` executes one seeded episode (perception -> HTTP service -> DMP motion) of a task
(``--task peg_and_ring``, the default, or ``ring_transfer``: two arms) and writes
``result.json`` and ``report.html``; ``eval`` runs many in parallel and writes a summary
table and plot; ``summarize`` joins evaluation folders (seed ranges run apart, runs
stopped early) into one summary; ``demo`` runs a peg-and-ring episode with a ring dropped mid-carry, then a
ring_transfer episode with a ring dropped during a hand-over, on each ``--backend``.
Without ``--service URL`` each command starts its own ``surgkb serve`` on a free loopback
port and stops it at the end.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

from surgkb.commands._args import (
    UsageError,
    choice_list,
    nonnegative_int,
    output_folder,
    positive_float,
    positive_int,
    ray_address,
    service_settings,
    service_url,
)

INJECTIONS = ("none", "drop", "move")
BACKENDS = ("asp", "owl")
TASKS = ("peg_and_ring", "ring_transfer")
DROP_DURING = ("carry_and_leave", "handover")
MAX_TIME = {"peg_and_ring": 90.0, "ring_transfer": 180.0}
"""Default simulated time budgets [s]: ring_transfer's hand-overs take 11 s each."""
DEMO_SEEDS = {"peg_and_ring": 0, "ring_transfer": 14}
"""The demo's seeds. ring_transfer seed 14 (2 rings, 1 hand-over) drops its yellow ring
while the left arm brings it to the hand-over point, and the right arm re-grasps it. A
drop fault fires at a seeded occurrence of its action, so a seed with fewer hand-overs
than that occurrence (seed 3: 4 rings, 2 hand-overs) never drops during one."""


def _add_timing(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--control-period",
        type=positive_float,
        default=0.1,
        help="simulated seconds between observations while an action runs (default 0.1)",
    )
    parser.add_argument(
        "--max-time",
        type=positive_float,
        help="simulated time budget per episode [s] (default 90, ring_transfer 180)",
    )
    parser.add_argument(
        "--service",
        type=service_url,
        metavar="URL",
        help="use this running surgkb serve instead of a private one",
    )


def _add_task(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--task", choices=TASKS, default="peg_and_ring", help="the task (default peg_and_ring)"
    )
    parser.add_argument(
        "--drop-during",
        choices=DROP_DURING,
        help="ring_transfer: a drop fault hits only this action (default: either)",
    )


def _config(
    args: argparse.Namespace,
    backend: str,
    seed: int,
    inject: str,
    task: str = "peg_and_ring",
    drop_during: str | None = None,
):
    from sim.episode import EpisodeConfig

    return EpisodeConfig(
        backend=backend,
        seed=seed,
        inject=inject,
        control_period=args.control_period,
        max_time=_max_time(args, task),
        task=task,
        drop_during=drop_during,
    )


def _max_time(args: argparse.Namespace, task: str) -> float:
    if args.max_time is not None:
        return args.max_time
    return MAX_TIME[task]


def _check_task(args: argparse.Namespace) -> None:
    """UsageError for task options that do not fit together."""
    if args.drop_during is not None and args.task != "ring_transfer":
        raise UsageError("--drop-during applies to --task ring_transfer only")


def _one_line(summary: dict, paths: dict) -> str:
    config = summary["config"]
    handovers = f"{summary['handovers']} hand-overs, " if "handovers" in summary else ""
    return (
        f"{config['task']} {config['backend']} seed {config['seed']} fault {config['inject']}: "
        f"{'SUCCESS' if summary['success'] else 'FAILURE'} "
        f"({summary['rings_on_peg']}/{len(summary['rings'])} rings on their peg, {handovers}"
        f"{summary['recoveries']} recoveries, {summary['retargets']} goal changes, "
        f"{summary['decisions']} decisions, {summary['sim_time']:.1f} s simulated in "
        f"{summary['wall_time']:.1f} s)\n  report: {paths['report']}\n  result: {paths['result']}"
    )


def _private_service(
    args: argparse.Namespace,
    backends: list[str],
    log_dir: Path,
    tasks: list[str],
    reachable: bool = False,
):
    """A ``surgkb serve`` of its own for the command, unless ``--service URL`` was given.

    It is started without waiting: the simulation's modules load and the gestures' DMPs
    are fitted while the service boots (both take seconds); ``wait_ready`` follows. Its
    ``SURGKB_*`` settings are checked here first, so a bad one ends the command at once.
    ``reachable``: for the workers of a Ray cluster on other machines it listens on this
    node's address (Ray's own idea of it) and requires a fresh bearer token, which the
    episodes carry; else on loopback, without one.
    """
    from surgkb.launcher import ServiceProcess

    for task in tasks:
        if args.control_period > _max_time(args, task):
            raise UsageError(
                f"--control-period {args.control_period} is longer than --max-time "
                f"{_max_time(args, task)}"
            )
    if args.service:
        return None
    service_settings(backends)
    log_dir.mkdir(parents=True, exist_ok=True)
    print("starting a private surgkb serve ...", file=sys.stderr)
    if not reachable:
        return ServiceProcess(backends=backends, log_path=log_dir / "service.log").start(wait=False)
    import secrets

    from ray.util import get_node_ip_address

    service = ServiceProcess(
        backends=backends,
        log_path=log_dir / "service.log",
        host=get_node_ip_address(),
        env={"SURGKB_TOKEN": secrets.token_urlsafe(24)},
    )
    return service.start(wait=False)


def _episode_with_report(config, url: str, out: Path, video: bool) -> tuple[dict, dict]:
    """One episode and its report (in a pool process for the demo): summary and paths."""
    from sim.episode import run_episode
    from sim.report import write_report

    result = run_episode(config, url, keep_frames=video)
    return result.summary(), write_report(result, out, video=video)


def _episodes(args: argparse.Namespace, runs: list[tuple], workers: int = 1) -> list[dict]:
    """Run episodes (backend, seed, inject, out, task, drop_during) on one service, in
    ``workers`` processes; write reports; print one line each, in the order of ``runs``."""
    service = _private_service(
        args,
        sorted({run[0] for run in runs}),
        runs[0][3].parent,
        sorted({run[4] for run in runs}),
    )
    summaries = []
    video = getattr(args, "video", False)
    try:
        from sim.executor import load_gestures

        load_gestures()
        if service is not None:
            service.wait_ready()
        url = args.service or service.url
        jobs = [
            (_config(args, backend, seed, inject, task, drop_during), url, out, video)
            for backend, seed, inject, out, task, drop_during in runs
        ]
        if workers > 1 and len(jobs) > 1:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            context = multiprocessing.get_context("spawn")  # a fresh pybullet per process
            with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=context) as pool:
                # the long ring_transfer episodes first, so that no process idles at the end
                longest_first = sorted(jobs, key=lambda job: job[0].task != "ring_transfer")
                futures = {
                    id(job): pool.submit(_episode_with_report, *job) for job in longest_first
                }
                for job in jobs:
                    summary, paths = futures[id(job)].result()
                    print(_one_line(summary, paths), flush=True)
                    summaries.append(summary)
        else:
            for job in jobs:
                summary, paths = _episode_with_report(*job)
                print(_one_line(summary, paths), flush=True)
                summaries.append(summary)
    finally:
        if service is not None:
            service.close()
    return summaries


def _run(args: argparse.Namespace) -> int:
    _check_task(args)
    run = (args.backend, args.seed, args.inject, Path(args.out), args.task, args.drop_during)
    summaries = _episodes(args, [run])
    return 0 if summaries[0]["success"] else 1


def _demo(args: argparse.Namespace) -> int:
    out = Path(args.out)
    runs = []
    for backend in args.backend:
        runs.append((backend, args.seed, "drop", out / backend, "peg_and_ring", None))
        seed = DEMO_SEEDS["ring_transfer"] if args.transfer_seed is None else args.transfer_seed
        runs.append(
            (backend, seed, "drop", out / f"{backend}_ring_transfer", "ring_transfer", "handover")
        )
    summaries = _episodes(args, runs, workers=args.workers)
    print(
        "\n| task | backend | success | rings on peg | hand-overs | recoveries | decisions | sim s | wall s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for s in summaries:
        print(
            f"| {s['config']['task']} | {s['backend']} | {s['success']} | "
            f"{s['rings_on_peg']}/{len(s['rings'])} | {s.get('handovers', '—')} | "
            f"{s['recoveries']} | {s['decisions']} | {s['sim_time']:.1f} | {s['wall_time']:.1f} |"
        )
    return 0 if all(s["success"] for s in summaries) else 1


def _eval(args: argparse.Namespace) -> int:
    from sim.episode import EpisodeConfig
    from sim.evaluate import evaluate, markdown_table

    _check_task(args)
    out = Path(args.out)
    remote_workers = args.ray not in (None, "local")
    if remote_workers and importlib.util.find_spec("ray") is None:
        raise UsageError("--ray needs Ray: pip install 'surgkb[ray]'")
    service = _private_service(args, args.backend, out, [args.task], reachable=remote_workers)
    try:
        if service is not None:
            service.wait_ready()
        summary = evaluate(
            backends=args.backend,
            injects=args.inject,
            episodes=args.episodes,
            seed=args.seed,
            out=out,
            service_url=args.service or service.url,
            service_token=None if service is None else service.env.get("SURGKB_TOKEN"),
            workers=args.workers,
            ray_address=args.ray,
            base=EpisodeConfig(
                control_period=args.control_period,
                max_time=_max_time(args, args.task),
                task=args.task,
                drop_during=args.drop_during,
            ),
        )
    except RuntimeError as exc:
        print(f"surgkb eval: {exc}", file=sys.stderr)
        return 2
    finally:
        if service is not None:
            service.close()
    print(markdown_table(summary["rows"]))
    print(f"wrote {out / 'summary.json'}, {out / 'summary.md'}, {out / 'summary.png'}")
    failed = [r for r in summary["rows"] if r["success"] < r["episodes"]]
    if failed:
        print(json.dumps({"groups_with_failures": [(r["backend"], r["inject"]) for r in failed]}))
    return 0


def _summarize(args: argparse.Namespace) -> int:
    from sim.evaluate import describe_code, markdown_table, merge_runs, write_summary

    if Path(args.out).resolve() in {Path(folder).resolve() for folder in args.runs}:
        raise UsageError(f"--out {args.out} is one of the runs: it would overwrite their episodes")
    try:
        header, results = merge_runs([Path(folder) for folder in args.runs], args.mixed_code)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = write_summary(out, header, results)
    for run in header["runs"]:
        print(f"{run['folder']}: {run['episodes']} episodes at {describe_code(run['code'])}")
    print(markdown_table(summary["rows"]))
    for inject, row in summary["same_across_backends"].items():
        print(
            f"same episode on every backend, {inject}: {row['identical']} of {row['seeds']} seeds"
        )
    print(f"wrote {out / 'summary.json'}, {out / 'summary.md'}, {out / 'episodes.csv'}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    run = subparsers.add_parser(
        "run", help="one seeded episode in simulation; exit 0 only if every ring ends on its peg"
    )
    run.add_argument("--backend", choices=BACKENDS, default="asp")
    run.add_argument("--seed", type=nonnegative_int, default=0)
    run.add_argument("--inject", choices=INJECTIONS, default="none", help="fault to inject")
    run.add_argument(
        "--out",
        type=output_folder,
        default="out/run",
        help="folder for result.json and report.html",
    )
    run.add_argument("--video", action="store_true", help="also write camera.gif")
    _add_task(run)
    _add_timing(run)
    run.set_defaults(handler=_run)

    ev = subparsers.add_parser("eval", help="many seeded episodes in parallel; summary table")
    ev.add_argument(
        "--backend", type=choice_list(BACKENDS), default=list(BACKENDS), help="e.g. asp,owl"
    )
    ev.add_argument(
        "--episodes", type=positive_int, default=10, help="episodes per backend and fault"
    )
    ev.add_argument("--seed", type=nonnegative_int, default=0, help="first seed")
    ev.add_argument(
        "--inject", type=choice_list(INJECTIONS), default=list(INJECTIONS), help="e.g. none,drop"
    )
    ev.add_argument("--workers", type=positive_int, default=2, help="parallel episode processes")
    ev.add_argument(
        "--ray",
        type=ray_address,
        metavar="ADDRESS",
        help="run on Ray: 'local' (a cluster of its own), 'auto' or HOST:PORT (a running one)",
    )
    ev.add_argument("--out", type=output_folder, default="out/eval")
    _add_task(ev)
    _add_timing(ev)
    ev.set_defaults(handler=_eval)

    summary = subparsers.add_parser(
        "summarize",
        help="one summary of several evaluation folders (seed ranges run apart, runs stopped "
        "early); refuses episodes that disagree and runs of different code",
    )
    summary.add_argument("runs", nargs="+", metavar="FOLDER", help="folders `surgkb eval` wrote")
    summary.add_argument("--out", type=output_folder, default="out/summary")
    summary.add_argument(
        "--mixed-code",
        action="store_true",
        help="join runs of different commits or with uncommitted changes (each is recorded)",
    )
    summary.set_defaults(handler=_summarize)

    demo = subparsers.add_parser(
        "demo",
        help="per backend: peg-and-ring with a ring dropped mid-carry, ring_transfer with a "
        "ring dropped during a hand-over (the README's demo)",
    )
    demo.add_argument(
        "--backend", type=choice_list(BACKENDS), default=list(BACKENDS), help="e.g. asp"
    )
    demo.add_argument("--seed", type=nonnegative_int, default=0, help="the peg-and-ring seed")
    demo.add_argument(
        "--transfer-seed",
        type=nonnegative_int,
        help=f"the ring_transfer seed (default {DEMO_SEEDS['ring_transfer']})",
    )
    demo.add_argument("--out", type=output_folder, default="out/demo")
    demo.add_argument("--video", action="store_true")
    demo.add_argument(
        "--workers", type=positive_int, default=2, help="episodes run side by side (default 2)"
    )
    _add_timing(demo)
    demo.set_defaults(handler=_demo)
