"""``surgkb scene``: the simulated scenes from the command line.

``surgkb scene --seed N [--task ring_transfer]`` builds the scene of seed N and prints its
ground truth (rings and pegs with color, position; pegs with height and radius) as JSON. The worker's commands
(``run``, ``eval``) will join this module; each sub-command registers itself in ``register``.
"""

from __future__ import annotations

import argparse
import json

from surgkb.commands._args import nonnegative_int


def _scene(args: argparse.Namespace) -> int:
    if args.task == "ring_transfer":
        from sim.transfer_scene import RingTransferScene as Scene
    else:
        from sim.scene import PegRingScene as Scene

    with Scene(seed=args.seed) as scene:
        scene.step(args.settle)
        truth = scene.ground_truth()
    print(json.dumps({"seed": args.seed, "task": args.task, **truth}, indent=2))
    return 0


def _register_scene(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "scene", help="build the simulated scene of a seed and print its ground truth as JSON"
    )
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="layout seed (default 0)")
    parser.add_argument("--task", choices=("peg_and_ring", "ring_transfer"), default="peg_and_ring")
    parser.add_argument(
        "--settle",
        type=nonnegative_int,
        default=0,
        metavar="STEPS",
        help="physics steps to simulate before reading the ground truth (default 0)",
    )
    parser.set_defaults(handler=_scene)


def register(subparsers: argparse._SubParsersAction) -> None:
    _register_scene(subparsers)
