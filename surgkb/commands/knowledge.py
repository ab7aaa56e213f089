"""``surgkb decide``, ``surgkb compare`` and ``surgkb task``: the knowledge layer's commands.

``decide``: input is one Observation JSON document, or JSON Lines (one observation per
line); output is one JSON object per line: the Decision, or a problem object (``type``,
``title``, ``detail``, ``line``, plus ``errors`` or ``conflicts``) for an observation
that was rejected. Exit status 0 when every observation was decided, 2 when any was
rejected or an argument is wrong, 1 when the backend cannot be built. ``compare`` runs
:func:`knowledge.compare.run` (exit 1 when the backends disagree anywhere). ``task list``
shows the installed tasks, ``task compile DIR`` writes a package's ``task.lp`` and
``task.owl`` (``--check``: exit 1 when they are stale), ``task check DIR`` compiles,
loads and tests a package on both backends (see :mod:`knowledge.harness`).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from pathlib import Path

from knowledge.backends import BACKENDS
from surgkb.commands._args import nonnegative_int, positive_int

PROBLEM = "urn:surgkb:problem:"


def _problem(kind: str, title: str, detail: str, line: int, **extra) -> dict:
    return {"type": PROBLEM + kind, "title": title, "detail": detail, "line": line, **extra}


def read_documents(text: str) -> Iterator[tuple[int, object | dict]]:
    """(line number, parsed JSON) per document; a malformed line yields a problem dict.

    The whole text is tried as one JSON document first (it may span lines), then as
    JSON Lines. A problem is marked by the key ``"__problem__"``.
    """
    try:
        yield 1, json.loads(text)
        return
    except json.JSONDecodeError:
        pass
    lines = [(n, line) for n, line in enumerate(text.splitlines(), start=1) if line.strip()]
    if not lines:
        yield 1, {"__problem__": _problem("malformed-json", "Malformed JSON", "no observation", 1)}
    for number, line in lines:
        try:
            yield number, json.loads(line)
        except json.JSONDecodeError as exc:
            yield (
                number,
                {
                    "__problem__": _problem(
                        "malformed-json",
                        "Malformed JSON",
                        f"line {number}: {exc.msg} at column {exc.colno}",
                        number,
                    )
                },
            )


def decide_document(backend, number: int, document, task: str | None = None) -> tuple[dict, bool]:
    """(output object, decided?) for one parsed document (of ``task``, else the one its
    ``"task"`` names, else peg-and-ring)."""
    from knowledge.types import (
        DecisionTimeout,
        InconsistentObservation,
        InvalidObservation,
        Observation,
        UnknownTask,
    )

    if isinstance(document, dict) and "__problem__" in document:
        return document["__problem__"], False
    try:
        observation = Observation.from_json(document, task=task)
        return backend.decide(observation).to_json(), True
    except InvalidObservation as exc:
        problem = _problem(
            "invalid-observation",
            "Invalid observation",
            "the observation does not match the schema",
            number,
            errors=exc.errors,
        )
    except InconsistentObservation as exc:
        problem = _problem(
            "inconsistent-observation",
            "Inconsistent observation",
            "the observation states facts that cannot all hold",
            number,
            conflicts=list(exc.conflicts),
        )
    except UnknownTask as exc:
        problem = _problem("unknown-task", "Unknown task", str(exc), number)
    except DecisionTimeout as exc:
        problem = _problem("decision-timeout", "Decision timed out", str(exc), number)
    return problem, False


def _add_task_dirs(args: argparse.Namespace, command: str) -> bool:
    """Register ``--task-dir`` folders; False (after one line on stderr) for a bad one."""
    from knowledge.tasks import add_task_dir

    for folder in getattr(args, "task_dir", None) or ():
        if not Path(folder).is_dir():
            print(f"surgkb {command}: --task-dir {folder}: not a folder", file=sys.stderr)
            return False
        add_task_dir(folder)
    return True


def _known_task(name: str | None, command: str) -> bool:
    from knowledge.tasks import get_task
    from knowledge.types import UnknownTask

    if name is None:
        return True
    try:
        get_task(name)
    except UnknownTask as exc:
        print(f"surgkb {command}: --task: {exc}", file=sys.stderr)
        return False
    return True


def _decide(args: argparse.Namespace) -> int:
    from knowledge.backends import create_backend
    from knowledge.types import BackendUnavailable

    if not _add_task_dirs(args, "decide") or not _known_task(args.task, "decide"):
        return 2
    try:
        text = sys.stdin.read() if args.file in (None, "-") else Path(args.file).read_text("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        print(f"surgkb decide: cannot read {args.file}: {exc}", file=sys.stderr)
        return 2
    options = {} if args.mode is None else {"mode": args.mode}
    try:
        backend = create_backend(args.backend, **options)
    except (BackendUnavailable, ValueError) as exc:
        print(f"surgkb decide: {exc}", file=sys.stderr)
        return 1
    all_decided = True
    try:
        for number, document in read_documents(text):
            output, decided = decide_document(backend, number, document, args.task)
            all_decided &= decided
            print(json.dumps(output), flush=True)
    finally:
        backend.close()
    return 0 if all_decided else 2


def _compare(args: argparse.Namespace) -> int:
    from knowledge.compare import run

    if not _add_task_dirs(args, "compare") or not _known_task(args.task, "compare"):
        return 2
    try:
        rings = None if args.rings is None else [int(n) for n in args.rings.split(",") if n.strip()]
    except ValueError:
        print(
            f"surgkb compare: --rings must be comma-separated integers, got {args.rings!r}",
            file=sys.stderr,
        )
        return 2
    try:
        report = run(
            sizes=rings, out=args.out, traces=args.traces, quick=args.quick, task=args.task
        )
    except ValueError as exc:
        print(f"surgkb compare: {exc}", file=sys.stderr)
        return 2
    print(Path(args.out, "compare.md").read_text())
    print(f"wrote {Path(args.out) / 'compare.json'}, compare.md, latency.svg, disagreements.jsonl")
    return 0 if report["disagreements"] == 0 else 1


# -------------------------------------------------------------------------- surgkb task
def _task_list(args: argparse.Namespace) -> int:
    from knowledge.tasks import installed_tasks, task_errors

    if not _add_task_dirs(args, "task list"):
        return 2
    print("| task | version | rules | actions | folder |\n|---|---|---|---|---|")
    for task in installed_tasks().values():
        info = task.info()
        print(
            f"| {info['name']} | {info['version']} | {info['rules']} | {', '.join(info['actions'])} | {task.folder} |"
        )
    for folder, error in task_errors().items():
        print(f"not served: {folder}: {error}", file=sys.stderr)
    return 0


def _task_folder(args: argparse.Namespace, command: str) -> Path | None:
    folder = Path(args.folder)
    if not folder.is_dir():
        print(f"surgkb task {command}: {folder}: not a folder", file=sys.stderr)
        return None
    return folder


def _task_compile(args: argparse.Namespace) -> int:
    from knowledge.compiler import stale, write
    from knowledge.types import TaskFileError

    folder = _task_folder(args, "compile")
    if folder is None:
        return 2
    try:
        if args.check:
            old = stale(folder)
            for path in old:
                print(
                    f"{path}: differs from what the sources generate (run surgkb task compile {folder})"
                )
            if not old:
                print(f"{folder}: task.lp and task.owl are up to date")
            return 1 if old else 0
        for path in write(folder):
            print(f"wrote {path}")
    except TaskFileError as exc:
        print(f"surgkb task compile: {exc}", file=sys.stderr)
        return 1
    return 0


def _task_check(args: argparse.Namespace) -> int:
    from knowledge import harness
    from knowledge.compiler import stale
    from knowledge.compiler.model import load_model
    from knowledge.tasks import add_task_dir, installed_tasks
    from knowledge.types import BackendUnavailable, TaskFileError

    folder = _task_folder(args, "check")
    if folder is None:
        return 2
    try:
        name = load_model(folder).name
        old = stale(folder)
    except TaskFileError as exc:
        print(f"surgkb task check: {exc}", file=sys.stderr)
        return 1
    if old:
        for path in old:
            print(
                f"surgkb task check: {path} is stale (run surgkb task compile {folder})",
                file=sys.stderr,
            )
        return 1
    add_task_dir(folder)
    task = installed_tasks().get(name)
    if task is None or task.folder != folder.resolve():
        print(
            f"surgkb task check: task {name!r} is already installed from another folder",
            file=sys.stderr,
        )
        return 1
    sizes = harness.space_sizes(task)
    unknown = sorted(set(args.size or ()) - set(sizes))
    if unknown:
        print(
            f"surgkb task check: --size {unknown[0]}: task {name}'s state space has sizes {list(sizes)}",
            file=sys.stderr,
        )
        return 2
    print(f"task {name} ({task.folder})")
    print(json.dumps(harness.model_sizes(task), indent=2))
    try:
        backends = harness.backends_for(owl=not args.no_owl)
    except BackendUnavailable as exc:
        print(f"surgkb task check: {exc}", file=sys.stderr)
        return 1
    failed = False
    for backend_name, backend in backends.items():
        failures = list(harness.scenario_failures(task, backend))
        print(f"scenarios on {backend_name}: {len(failures)} steps decided otherwise")
        for failure in failures[:5]:
            print("  " + failure)
        failed |= bool(failures)
    for size in args.size or sizes:
        failed |= _check_space(args, task, size, backends)
    for backend in backends.values():
        backend.close()
    print("FAILED" if failed else "OK")
    return 1 if failed else 0


def _check_space(args: argparse.Namespace, task, size: int | None, backends: dict) -> bool:
    """Sweep one size of the task's state space; True when anything disagreed."""
    from knowledge import harness

    objects = "" if size is None else f" ({size} objects)"
    result = harness.sweep(
        task,
        size,
        every=args.every,
        owl_sample=args.owl_sample if "owl" in backends else 0,
        seed=args.seed,
        workers=args.workers,
        backends=backends if args.workers == 1 else None,
    )
    print(f"state space{objects}: {result.count} observations")
    checked = result.checked
    stride = "all states" if args.every == 1 else f"every {args.every}th state"
    print(f"asp vs checker ({stride}): {json.dumps(checked.as_dict())}")
    for entry in [c for c in checked.checker if c][:3]:
        print("  " + json.dumps(entry))
    failed = bool(checked.checker)
    compared = result.compared
    if compared is not None:
        which = "all" if compared.states == checked.states else f"{compared.states} sampled"
        print(f"asp vs owl ({which} states): {json.dumps(compared.as_dict())}")
        for entry in [d for d in compared.disagreements if d][:3]:
            print("  " + json.dumps(entry))
        failed |= bool(compared.disagreements)
    return failed


def _task_dir_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--task-dir",
        action="append",
        metavar="DIR",
        help="serve the task package(s) in DIR too (repeatable; also SURGKB_TASK_DIRS)",
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "decide",
        help="decide the next action for observations (JSON or JSON Lines)",
        description=__doc__.splitlines()[0],
    )
    parser.add_argument("file", nargs="?", metavar="FILE", help="observations; default stdin")
    parser.add_argument(
        "--backend", choices=sorted(BACKENDS), default="asp", help="reasoner (default asp)"
    )
    parser.add_argument(
        "--mode", choices=("warm", "cold"), default=None, help="warm (default) or cold reasoning"
    )
    parser.add_argument(
        "--task",
        default=None,
        help="the observations' task (default: each observation's \"task\", else peg_and_ring)",
    )
    _task_dir_option(parser)
    parser.set_defaults(handler=_decide)

    compare = subparsers.add_parser(
        "compare", help="compare the owl and asp planners: agreement, latency, scaling"
    )
    compare.add_argument(
        "--task", default="peg_and_ring", help="task to compare on (default peg_and_ring)"
    )
    compare.add_argument(
        "--rings",
        default=None,
        help="task sizes N, comma-separated (default: the task's, 3,5,10,20,50 for peg_and_ring)",
    )
    compare.add_argument("--out", default="out/compare", help="folder for compare.json/.md/.svg")
    compare.add_argument("--traces", default=None, help="folder of *.jsonl observation traces")
    compare.add_argument("--quick", action="store_true", help="subsampled, for a smoke run")
    _task_dir_option(compare)
    compare.set_defaults(handler=_compare)

    task = subparsers.add_parser("task", help="task packages: list, compile, check")
    commands = task.add_subparsers(dest="task_command", required=True, metavar="SUBCOMMAND")
    listing = commands.add_parser(
        "list", help="the installed tasks (and packages that failed to load)"
    )
    _task_dir_option(listing)
    listing.set_defaults(handler=_task_list)
    compile_ = commands.add_parser(
        "compile", help="generate a package's task.lp and task.owl from its sources"
    )
    compile_.add_argument("folder", metavar="DIR", help="the task package")
    compile_.add_argument(
        "--check", action="store_true", help="exit 1 when the generated files are stale"
    )
    compile_.set_defaults(handler=_task_compile)
    check = commands.add_parser("check", help="compile, load and test a package on both backends")
    check.add_argument("folder", metavar="DIR", help="the task package")
    check.add_argument("--no-owl", action="store_true", help="asp and the checker only")
    check.add_argument(
        "--owl-sample",
        type=nonnegative_int,
        default=None,
        metavar="N",
        help="compare owl on N seeded states of the space only (default: all)",
    )
    check.add_argument(
        "--size",
        type=positive_int,
        action="append",
        metavar="N",
        help="sweep the N-object space only (repeatable; default: every size the task has)",
    )
    check.add_argument(
        "--every",
        type=positive_int,
        default=1,
        metavar="K",
        help="decide every K-th state of the space, from a seeded offset (default: all)",
    )
    check.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        help="processes sharing the sweep, each with its own backends (default 1)",
    )
    check.add_argument("--seed", type=int, default=0, help="seed of --owl-sample and --every")
    check.set_defaults(handler=_task_check)
