"""The one command-line entry point, ``surgkb``.

Each area of the project owns a module in ``surgkb.commands`` with a
``register(subparsers)`` function; those modules import their heavy
dependencies inside the command handlers, so ``surgkb --help`` stays fast and
a missing optional dependency only breaks the commands that need it.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import signal
import sys
from typing import NoReturn

# Order is the order of `surgkb --help`.
COMMAND_MODULES = (
    "surgkb.commands.knowledge",
    "surgkb.commands.service",
    "surgkb.commands.motion",
    "surgkb.commands.perception",
    "surgkb.commands.sim",
    "surgkb.commands.episode",
    "surgkb.commands.learning",
    "surgkb.commands.bench",
)


class _Parser(argparse.ArgumentParser):
    """argparse, with a bad argument answered in one line (no usage block) and exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="surgkb",
        description="Knowledge-based automation of the peg-and-ring surgical training task.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue  # that area has no commands yet
        module.register(subparsers)
    return parser


def _exit_on_terminate(signum: int, frame: object) -> NoReturn:
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    # A kill (SIGTERM, as a scheduler or `kill` sends it) unwinds like Ctrl-C: the finally
    # blocks stop an evaluation's worker processes and a private service, which would
    # otherwise run on. `surgkb serve` hands SIGTERM back to uvicorn's graceful shutdown.
    signal.signal(signal.SIGTERM, _exit_on_terminate)
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    from surgkb.commands._args import UsageError

    try:
        return int(args.handler(args) or 0)
    except UsageError as exc:
        print(f"surgkb {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
