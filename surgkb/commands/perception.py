"""``surgkb perceive``: perceive the simulated scene of a seed and print the Observation.

``surgkb perceive --seed N`` builds the scene of seed N (as ``surgkb scene`` does), renders
its camera, runs the perception pipeline and prints the Observation JSON (DESIGN.md) on
stdout; what perception could not see goes to stderr, one ``diagnostic:`` line each.
``--image FILE.png`` also writes the annotated camera view (clusters, colorIDs, grasp points:
the paper's Fig. 5, upper row). The exit code is 1 when the frame could not be perceived at
all (no depth, no board plane).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from surgkb.commands._args import file_with_suffix, nonnegative_int

# the worker's tolerance for "the end-effector is at the start pose" (sim.episode)
_AT_START_TOLERANCE = 0.01


def _perceive(args: argparse.Namespace) -> int:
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
    parser.set_defaults(handler=_perceive)
