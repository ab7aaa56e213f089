"""``surgkb perceive``: perceive the simulated scene of a seed and print the Observation.

``surgkb perceive --seed N`` builds the scene of seed N (as ``surgkb scene`` does), renders
its camera, runs the perception pipeline and prints the Observation JSON (DESIGN.md) on
stdout; what perception could not see goes to stderr, one ``diagnostic:`` line each.
``--image FILE.png`` also writes the annotated camera view (clusters, colorIDs, grasp points:
the paper's Fig. 5, upper row). The exit code is 1 when the frame could not be perceived at
all (no depth, no board plane). ``--task ring_transfer`` perceives the two-arm scene and
prints its observation (with each arm's reach); ``--accuracy N`` instead measures the
centre errors against ground truth over seeds ``seed .. seed + N - 1``.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from surgkb.commands._args import UsageError, file_with_suffix, nonnegative_int, positive_int

# the worker's tolerance for "the end-effector is at the start pose" (sim.episode)
_AT_START_TOLERANCE = 0.01


def _perceive_transfer(args: argparse.Namespace) -> int:
    from perception.drawing import annotate, write_png
    from perception.pipeline import Perceiver
    from sim.transfer_episode import TransferPlant, shared_reach
    from sim.transfer_executor import TransferExecutor
    from sim.transfer_perception import accuracy, perception_config, top_view
    from sim.transfer_scene import RingTransferScene

    if args.accuracy is not None:
        print(json.dumps(accuracy(range(args.seed, args.seed + args.accuracy)), indent=2))
        return 0
    with RingTransferScene(seed=args.seed) as scene:
        executor = TransferExecutor(scene)
        plant = TransferPlant(scene, Perceiver(perception_config()), executor, shared_reach())
        observation = plant.observe(None)
        frame, perception = plant.last_frame, plant.last_perception
    for message in perception.diagnostics:
        print(f"diagnostic: {message}", file=sys.stderr)
    if args.image:
        image = annotate(frame, perception, view=top_view())
        print(f"wrote {write_png(args.image, image)}", file=sys.stderr)
    if not perception.perceived:
        print(
            f"surgkb perceive: the scene of seed {args.seed} could not be perceived",
            file=sys.stderr,
        )
        return 1
    print(json.dumps(observation, indent=2))
    return 0


def _perceive(args: argparse.Namespace) -> int:
    if args.task == "ring_transfer":
        return _perceive_transfer(args)
    if args.accuracy is not None:
        raise UsageError("--accuracy applies to --task ring_transfer only")
    from perception.drawing import annotate, write_png
    from perception.pipeline import Perceiver
    from sim.scene import START_EE_POSITION, PegRingScene

    with PegRingScene(seed=args.seed) as scene:
        frame = scene.render()
        position, _ = scene.ee_pose()
        robot = {
            "ee_at_start": bool(np.linalg.norm(position - START_EE_POSITION) < _AT_START_TOLERANCE),
            "gripper": scene.gripper_state(),
            "ee_position": position,
        }
    perception = Perceiver().perceive(frame, robot)
    for message in perception.diagnostics:
        print(f"diagnostic: {message}", file=sys.stderr)
    if args.image:
        path = write_png(args.image, annotate(frame, perception))
        print(f"wrote {path}", file=sys.stderr)
    if not perception.perceived:
        print(
            f"surgkb perceive: the scene of seed {args.seed} could not be perceived: "
            + "; ".join(perception.diagnostics),
            file=sys.stderr,
        )
        return 1
    print(json.dumps(perception.observation, indent=2))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "perceive",
        help="perceive the simulated scene of a seed from its camera and print the Observation",
    )
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="layout seed (default 0)")
    parser.add_argument(
        "--image",
        type=file_with_suffix(".png"),
        metavar="FILE.png",
        help="also write the annotated camera view (clusters, colorIDs, grasp points)",
    )
    parser.add_argument("--task", choices=("peg_and_ring", "ring_transfer"), default="peg_and_ring")
    parser.add_argument(
        "--accuracy",
        type=positive_int,
        metavar="N",
        help="ring_transfer: centre errors against ground truth over N seeds from --seed",
    )
    parser.set_defaults(handler=_perceive)
