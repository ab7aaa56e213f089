"""``surgkb run``, ``surgkb eval`` and ``surgkb demo``: episodes in the simulated scene.

``run`` executes one seeded episode (perception -> HTTP service -> DMP motion)
and writes ``result.json`` and ``report.html``; ``eval`` runs many in parallel
and writes a summary table and plot; ``demo`` runs one episode per backend
with a ring dropped mid-carry. Without ``--service URL`` each command starts
its own ``surgkb serve`` on a free loopback port and stops it at the end.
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
        default=90.0,
        help="simulated time budget per episode [s]",
    )
    parser.add_argument(
        "--service",
        type=service_url,
        metavar="URL",
        help="use this running surgkb serve instead of a private one",
    )


def _config(args: argparse.Namespace, backend: str, seed: int, inject: str):
    from sim.episode import EpisodeConfig

    return EpisodeConfig(
        backend=backend,
        seed=seed,
        inject=inject,
        control_period=args.control_period,
        max_time=args.max_time,
    )


def _one_line(summary: dict, paths: dict) -> str:
    config = summary["config"]
    return (
        f"{config['backend']} seed {config['seed']} fault {config['inject']}: "
        f"{'SUCCESS' if summary['success'] else 'FAILURE'} "
        f"({summary['rings_on_peg']}/{len(summary['rings'])} rings on their peg, "
        f"{summary['recoveries']} recoveries, {summary['retargets']} goal changes, "
        f"{summary['decisions']} decisions, {summary['sim_time']:.1f} s simulated in "
        f"{summary['wall_time']:.1f} s)\n  report: {paths['report']}\n  result: {paths['result']}"
    )


def _private_service(
    args: argparse.Namespace, backends: list[str], log_dir: Path, reachable: bool = False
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

    if args.control_period > args.max_time:
        raise UsageError(
            f"--control-period {args.control_period} is longer than --max-time {args.max_time}"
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


def _episodes(args: argparse.Namespace, runs: list[tuple[str, int, str, Path]]) -> list[dict]:
    """Run episodes (backend, seed, inject, out) on one service; write reports; print lines."""
    service = _private_service(
        args, sorted({backend for backend, _, _, _ in runs}), runs[0][3].parent
    )
    summaries = []
    try:
        from sim.episode import run_episode
        from sim.executor import load_gestures
        from sim.report import write_report

        load_gestures()
        if service is not None:
            service.wait_ready()
        url = args.service or service.url
        for backend, seed, inject, out in runs:
            result = run_episode(
                _config(args, backend, seed, inject), url, keep_frames=getattr(args, "video", False)
            )
            paths = write_report(result, out, video=getattr(args, "video", False))
            summary = result.summary()
            print(_one_line(summary, paths))
            summaries.append(summary)
    finally:
        if service is not None:
            service.close()
    return summaries


def _run(args: argparse.Namespace) -> int:
    summaries = _episodes(args, [(args.backend, args.seed, args.inject, Path(args.out))])
    return 0 if summaries[0]["success"] else 1


def _demo(args: argparse.Namespace) -> int:
    out = Path(args.out)
    runs = [(backend, args.seed, "drop", out / backend) for backend in BACKENDS]
    summaries = _episodes(args, runs)
    print("\n| backend | success | rings on peg | recoveries | decisions | sim s | wall s |")
    print("|---|---|---|---|---|---|---|")
    for s in summaries:
        print(
            f"| {s['backend']} | {s['success']} | {s['rings_on_peg']}/{len(s['rings'])} | "
            f"{s['recoveries']} | {s['decisions']} | {s['sim_time']:.1f} | {s['wall_time']:.1f} |"
        )
    return 0 if all(s["success"] for s in summaries) else 1


def _eval(args: argparse.Namespace) -> int:
    from sim.episode import EpisodeConfig
    from sim.evaluate import evaluate, markdown_table

    out = Path(args.out)
    remote_workers = args.ray not in (None, "local")
    if remote_workers and importlib.util.find_spec("ray") is None:
        raise UsageError("--ray needs Ray: pip install 'surgkb[ray]'")
    service = _private_service(args, args.backend, out, reachable=remote_workers)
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
            base=EpisodeConfig(control_period=args.control_period, max_time=args.max_time),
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
    _add_timing(ev)
    ev.set_defaults(handler=_eval)

    demo = subparsers.add_parser(
        "demo", help="one episode per backend with a ring dropped mid-carry (the README's demo)"
    )
    demo.add_argument("--seed", type=nonnegative_int, default=0)
    demo.add_argument("--out", type=output_folder, default="out/demo")
    demo.add_argument("--video", action="store_true")
    _add_timing(demo)
    demo.set_defaults(handler=_demo)
