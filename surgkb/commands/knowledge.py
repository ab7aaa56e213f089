"""``surgkb decide`` and ``surgkb compare``: next actions for observations, from a file or standard input.

Input is one Observation JSON document, or JSON Lines (one observation per line).
Output is one JSON object per line: the Decision, or a problem object (``type``,
``title``, ``detail``, ``line``, plus ``errors`` or ``conflicts``) for an observation
that was rejected. Exit status 0 when every observation was decided, 2 when any was
rejected, 1 when the backend cannot be built. ``surgkb compare`` runs
:func:`knowledge.compare.run` (exit 1 when the backends disagree anywhere).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from pathlib import Path

from knowledge.backends import BACKENDS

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


def decide_document(backend, number: int, document) -> tuple[dict, bool]:
    """(output object, decided?) for one parsed document."""
    from knowledge.types import (
        DecisionTimeout,
        InconsistentObservation,
        InvalidObservation,
        Observation,
    )

    if isinstance(document, dict) and "__problem__" in document:
        return document["__problem__"], False
    try:
        observation = Observation.from_json(document)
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
    except DecisionTimeout as exc:
        problem = _problem("decision-timeout", "Decision timed out", str(exc), number)
    return problem, False


def _decide(args: argparse.Namespace) -> int:
    from knowledge.backends import create_backend
    from knowledge.types import BackendUnavailable

    try:
        text = sys.stdin.read() if args.file in (None, "-") else Path(args.file).read_text("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        print(f"surgkb decide: cannot read {args.file}: {exc}", file=sys.stderr)
        return 1
    options = {} if args.mode is None else {"mode": args.mode}
    try:
        backend = create_backend(args.backend, **options)
    except (BackendUnavailable, ValueError) as exc:
        print(f"surgkb decide: {exc}", file=sys.stderr)
        return 1
    all_decided = True
    try:
        for number, document in read_documents(text):
            output, decided = decide_document(backend, number, document)
            all_decided &= decided
            print(json.dumps(output), flush=True)
    finally:
        backend.close()
    return 0 if all_decided else 2


def _compare(args: argparse.Namespace) -> int:
    from knowledge.compare import run

    try:
        rings = [int(n) for n in args.rings.split(",") if n.strip()]
        report = run(rings=rings, out=args.out, traces=args.traces, quick=args.quick)
    except ValueError as exc:
        print(f"surgkb compare: {exc}", file=sys.stderr)
        return 2
    print(Path(args.out, "compare.md").read_text())
    print(f"wrote {Path(args.out) / 'compare.json'}, compare.md, latency.svg, disagreements.jsonl")
    return 0 if report["disagreements"] == 0 else 1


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
    parser.set_defaults(handler=_decide)

    compare = subparsers.add_parser(
        "compare", help="compare the owl and asp planners: agreement, latency, scaling"
    )
    compare.add_argument("--rings", default="3,5,10,20,50", help="task sizes N, comma-separated")
    compare.add_argument("--out", default="out/compare", help="folder for compare.json/.md/.svg")
    compare.add_argument("--traces", default=None, help="folder of *.jsonl observation traces")
    compare.add_argument("--quick", action="store_true", help="subsampled, for a smoke run")
    compare.set_defaults(handler=_compare)
